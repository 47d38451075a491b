"""Operations per env step of `ebt-jax evolve`'s evaluation program, beside the Fig. 3 tree's.

A generation of `ebt-jax evolve` runs its whole population through `execute_tree` with one
structure per individual (`bt.tick_batch` over stacked programs: a walk of 2N schedule steps per
tick, each leaf under one `lax.cond` per step), one goal after another (`lax.map`), so on a GPU a
generation costs about its number of sequential kernels, as a training chunk does. This script
counts them on the CPU with `benchmarks.train_ops.Counter` (the same method: top-level ops of the
optimised program, loops by their trip counts, the ticks-per-step loop at its cap
`--max-ticks-per-step`, a conditional by its largest branch: an upper bound):

- the evaluation of a random population (`op.initial_population`, the search's first
  generation) of `--population` individuals, `--episodes` episodes per goal each, and
- the same evaluation of the Fig. 3 tree as one structure for the batch (the program Table I's
  EBT row executes),

each per sequential env step (the episodes' steps run in lockstep: goals × episode length of them
per generation), and the MLP passes in it (ops named `Dense_1/dot_general`, an MLP's second
layer: one per network evaluation, whatever its rows). Ratio ``evolve_vs_fig3_ops``: random
population / Fig. 3.

    python -m benchmarks.evolve_ops                       # population 4,096, the search's defaults
    python -m benchmarks.evolve_ops --population 64 --results-dir /tmp

Writes ``benchmarks/results/evolve_ops.json`` (docs/design.md#benchmarks format).
"""

from __future__ import annotations

import dataclasses
import os
import sys
from collections.abc import Mapping

import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks._common import row, write_results  # noqa: E402
from benchmarks.train_ops import Counter, gpu_threefry_lowering  # noqa: E402
from ebt_jax.evolve.search import EvolveConfig  # noqa: E402

# The op_name tail of an MLP's second layer (every network here has at least two): one per
# network pass. (The first layer's matmul can lose its op_name to a fusion.)
NETWORK_PASS = "Dense_1/dot_general"
# The executor's ticks-per-step loop (data-dependent: it stops when no episode is pending).
TICK_LOOP = "closed_call/while"


@dataclasses.dataclass(frozen=True)
class EvolveOpsConfig:
    """Count the ops per env step of evolve's evaluation program."""

    # individuals of the counted population (the GPU run's: 4,096)
    population: int = 4096
    # episodes per goal and individual (default: the search's)
    episodes: int = EvolveConfig.episodes
    # ticks per env step at most (default: the search's; the loop's cap in the count)
    max_ticks_per_step: int = EvolveConfig.max_ticks_per_step
    # results file NAME.json
    name: str = "evolve_ops"
    # where the results file goes (None: benchmarks/results)
    results_dir: str | None = None

    def validate(self) -> None:
        if self.population < 2 or self.episodes < 1 or self.max_ticks_per_step < 1:
            raise ValueError(
                "population must be >= 2, episodes and max_ticks_per_step >= 1, got "
                f"{self.population}, {self.episodes}, {self.max_ticks_per_step}"
            )


def network_passes(detailed: Mapping[tuple[str, str, str], float]) -> float:
    """MLP passes in a `Counter.detailed()` count: its ops whose op_name ends in NETWORK_PASS."""
    return sum(v for (_, _, name), v in detailed.items() if name.endswith(NETWORK_PASS))


def count(cfg: EvolveOpsConfig) -> dict:
    """{"random"|"fig3": {"ops", "network_passes"} per sequential env step, "steps": ...}."""
    import jax
    import numpy as np

    from ebt_jax.agents.ebt import execute
    from ebt_jax.evolve import operators as op
    from ebt_jax.evolve import search

    scfg = EvolveConfig(
        population=cfg.population,
        episodes=cfg.episodes,
        max_ticks_per_step=cfg.max_ticks_per_step,
    )
    components, env, _ = search.load_components(scfg)
    goals = np.asarray(scfg.goals, np.float32)
    env = search.search_env(env, scfg)
    evaluate = search.make_evaluator(components, env, goals, scfg)
    alphabet = op.Alphabet.of(execute.structure_table(), max_children=scfg.max_children)
    population = op.initial_population(
        jax.random.PRNGKey(scfg.seed), alphabet, scfg.max_nodes, cfg.population, scfg.breeding.p_inner
    )  # fmt: skip
    steps = len(goals) * env.episode_length
    key = jax.random.PRNGKey(scfg.eval_seed)
    bounds = {TICK_LOOP: cfg.max_ticks_per_step}
    exec_cfg = search.exec_config(scfg)

    def fig3():
        def one_goal(goal):
            ex = execute.execute_tree(
                components, env, goal, key, cfg.population * cfg.episodes, exec_cfg
            )
            return ex.stats["success"]

        return jax.lax.map(one_goal, jax.numpy.asarray(goals))

    out = {"steps": steps}
    programs = {"random": lambda: evaluate(population, key, cfg.episodes), "fig3": fig3}
    for name, fn in programs.items():
        with gpu_threefry_lowering():
            text = jax.jit(fn).lower().compile().as_text()
        counter = Counter(text, loop_bounds=bounds)
        ops = sum(counter.count().values())
        out[name] = {
            "ops": ops / steps,
            "network_passes": network_passes(counter.detailed()) / steps,
        }
    return out


def main(argv=None) -> dict:
    cfg = tyro.cli(EvolveOpsConfig, args=argv, description=__doc__)
    cfg.validate()
    res = count(cfg)
    batch = cfg.population * cfg.episodes
    rows = [
        row("evolve_ops/sequential_env_steps_per_generation", batch, res["steps"], "env steps"),
    ]
    for name in ("random", "fig3"):
        rows += [
            row(f"evolve_ops/{name}/ops_per_env_step", batch, res[name]["ops"], "ops per env step"),
            row(f"evolve_ops/{name}/network_passes_per_env_step", batch,
                res[name]["network_passes"], "MLP passes per env step"),
        ]  # fmt: skip
    ratios = {"evolve_vs_fig3_ops": res["random"]["ops"] / res["fig3"]["ops"]}
    write_results(cfg.name, rows, ratios, results_dir=cfg.results_dir, extra={"count": res})
    return res


if __name__ == "__main__":
    main()
