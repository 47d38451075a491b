"""`ebt-jax evolve`: genetic programming over execution-tree structures.

A population of trees over the Fig. 3 leaf table (`execute.structure_table()`) is bred on
device (`ebt_jax.evolve.operators`); each generation is one compiled call that assembles every
genome into a program (`bt.assemble`), executes all individuals x episodes x goals with a
trained agent's learned leaves (`execute_tree` with a stacked program: the mixed-shape
`bt.tick_batch`), scores them and breeds the next population.

Fitness = success - lambda * violations - mu * nodes - nu * steps / episode length, with success
the fraction of episodes that end within the success radius, violations the mean safety
violations per episode and steps the mean env steps of an episode over the goals; every
individual runs the same episode starts (common random numbers), and Fig. 3 is scored by the
same call.

State written to `out_dir` after every generation (resumable; numpy .npz and JSON, no pickle):
`population.npz` (genomes, fitness, breeding key, generation), `history.json` (per-generation
statistics), `best.json` (the best genome's encoding, fitness, node names, complexity),
`best.xml` (BehaviorTree.CPP v4), `best.txt` (rendered).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np

from ebt_jax import bt
from ebt_jax.agents.ebt import execute
from ebt_jax.agents.ebt.evaluate import LANDMARK_STREAM, check_tree_agent, seed_components
from ebt_jax.agents.ebt.tree import ExecConfig
from ebt_jax.envs.point_maze import PointMaze
from ebt_jax.evaluate import PAPER_GOALS
from ebt_jax.evolve import operators as op
from ebt_jax.results.experiments import device_kind, load_source, run_config

STATE_FORMAT = "ebt-jax-evolve/1"


@dataclasses.dataclass(frozen=True)
class EvolveConfig:
    """Genetic programming of execution-tree structures over the Fig. 3 leaves."""

    # trained agent whose learned leaves execute the trees: a higl_safe/ebt run directory or
    # shipped:higl_safe / shipped:ebt
    run: str = "shipped:higl_safe"
    # physics backend the episodes run on (the kinematic twin is fast on a CPU)
    backend: Literal["kinematic", "mjx"] = "kinematic"
    # individuals per generation
    population: int = 256
    # generations in all (a resumed run continues up to this many)
    generations: int = 20
    # node budget of every tree (Fig. 3 has 15 nodes)
    max_nodes: int = 20
    # episodes per goal and individual (the same starts for every individual)
    episodes: int = 2
    # execution goals (paper Fig. 4)
    goals: tuple[tuple[float, float], ...] = PAPER_GOALS
    # lambda: fitness cost of one safety violation per episode
    violation_weight: float = 1.0
    # mu: fitness cost of one node
    size_weight: float = 0.01
    # nu: fitness cost of an episode's env steps as a fraction of the search's episode length
    # (0: time is not scored, and a tree that never ends its episodes, staying at the goal, is
    # worth one that ends them there; > 0 prefers trees that finish, Table I's timesteps)
    steps_weight: float = 0.0
    # bound on ticks per env step (a slot without an action after this many is a stall;
    # Fig. 3 needs at most 2)
    max_ticks_per_step: int = 2
    # env steps per episode during the search (None: the run's, 500); the final comparison
    # with Fig. 3 uses the run's
    episode_length: int | None = 250
    # key of the initial population and of breeding
    seed: int = 0
    # key of the episode starts (fixed over generations) and of the landmarks
    eval_seed: int = 1234
    # where population, history and the best tree are written after every generation
    out_dir: str = "runs/evolve"
    # continue from out_dir/population.npz (its genomes and breeding key) up to `generations`
    resume: bool = False
    # the summary JSON written at the end (fitness-over-generations PNG and the best tree's
    # text and BehaviorTree.CPP XML beside it); None: not written
    results: str | None = "experiments/results/evolve.json"
    # episodes per goal of the final comparison of the best tree with Fig. 3 on fresh starts
    final_episodes: int = 20
    # breeding: elites, tournament, crossover / mutation rates
    breeding: op.Breeding = op.Breeding()
    # composites' most children in random trees
    max_children: int = 4

    def __post_init__(self):
        if self.population < 2:
            raise ValueError(f"population must be >= 2, got {self.population}")
        if self.generations < 1:
            raise ValueError(f"generations must be >= 1, got {self.generations}")
        fig3 = bt.complexity(execute.fig3_structure())["nodes"]
        if self.max_nodes < fig3:
            raise ValueError(f"max_nodes must be >= {fig3} (Fig. 3's size), got {self.max_nodes}")
        if self.episode_length is not None and self.episode_length < 1:
            raise ValueError(f"episode_length must be >= 1, got {self.episode_length}")
        if self.episodes < 1 or self.final_episodes < 1:
            raise ValueError("episodes and final_episodes must be >= 1")
        if self.breeding.elites >= self.population:
            raise ValueError(
                f"breeding.elites ({self.breeding.elites}) must be < population ({self.population})"
            )
        if min(self.violation_weight, self.size_weight, self.steps_weight) < 0:
            raise ValueError("violation_weight, size_weight and steps_weight must be >= 0")
        if not self.goals:
            raise ValueError("goals: need at least one goal")


def fig3_genome(max_nodes: int) -> op.Genome:
    """Fig. 3's genome over the structure table with budget `max_nodes`."""

    return op.from_program(execute.fig3_structure(max_nodes))


def exec_config(cfg: EvolveConfig) -> ExecConfig:
    """The executor settings every evaluation of the search runs under."""
    return ExecConfig(max_ticks_per_step=cfg.max_ticks_per_step, end_on_stall=True)


def make_evaluator(components: Any, env: Any, goals: np.ndarray, cfg: EvolveConfig):
    """`evaluate(genomes [P, N], key) -> stats {success, violations, steps, stalls} [G, P, E]`,
    pure: every individual runs the same E starts per goal (one lax.map over goals)."""

    table = execute.structure_table()
    exec_cfg = exec_config(cfg)
    goals = jnp.asarray(goals, jnp.float32)

    def evaluate(genomes: op.Genome, key: jax.Array, episodes: int) -> dict:
        num = genomes.kind.shape[0]
        programs = op.to_program(genomes, table)  # traced: [P, N]
        per_episode = jax.tree.map(lambda x: jnp.repeat(x, episodes, axis=0), programs)
        starts = jnp.tile(jax.random.split(key, episodes), (num, 1))  # same starts for all

        def one_goal(goal):
            ex = execute.execute_tree(
                components, env, goal, starts, num * episodes, exec_cfg, program=per_episode
            )
            return {k: ex.stats[k] for k in ("success", "violations", "steps", "stalls")}

        stats = jax.lax.map(one_goal, goals)
        return {k: v.reshape(goals.shape[0], num, episodes) for k, v in stats.items()}

    return evaluate


def fitness_of(stats: dict, genomes: op.Genome, cfg: EvolveConfig, episode_length: int) -> dict:
    """{fitness, success, violations, steps, nodes} per individual [P] from stats [G, P, E] of
    episodes of `episode_length` env steps; steps is the mean episode's."""
    success = jnp.mean(stats["success"], axis=(0, 2))
    violations = jnp.mean(stats["violations"], axis=(0, 2))
    steps = jnp.mean(stats["steps"], axis=(0, 2))
    nodes = op.num_nodes(genomes).astype(jnp.float32)
    fit = (
        success
        - cfg.violation_weight * violations
        - cfg.size_weight * nodes
        - cfg.steps_weight * steps / episode_length
    )
    return {"fitness": fit, "success": success, "violations": violations, "steps": steps,
            "nodes": nodes}  # fmt: skip


def load_components(cfg: EvolveConfig):
    """(components, env) of the run's first seed with the paper's landmarks, as the Fig. 3
    evaluation draws them (`ebt_jax.agents.ebt.evaluate`)."""

    check_tree_agent(run_config(cfg.run).agent.name)
    run = load_source(cfg.run, backend=cfg.backend)
    base = jax.random.PRNGKey(cfg.eval_seed)
    state = run.state
    num_seeds = int(jax.tree.leaves(state.agent)[0].shape[0])
    landmark_key = jax.random.split(jax.random.fold_in(base, LANDMARK_STREAM), num_seeds)[0]
    components = seed_components(run.trainer, state, 0, landmark_key)
    return components, run.trainer.env, run


def search_env(env: Any, cfg: EvolveConfig) -> Any:
    """The env of the search: `env` with `cfg.episode_length` steps per episode."""
    if cfg.episode_length is None or cfg.episode_length == env.episode_length:
        return env

    return PointMaze.from_config(dataclasses.replace(env.config, episode_length=cfg.episode_length))


def genome_program(g: op.Genome) -> bt.Program:
    """One genome (host) as a named program over the structure table (for display and files)."""

    return op.to_program(op.host(g), execute.structure_table())


def genome_json(g: op.Genome, **extra: Any) -> dict:
    """A genome's encoding (real nodes only), its node names and complexity, plus `extra`."""
    program = genome_program(g)
    count = program.num_nodes
    h = op.host(g)
    return {
        "encoding": {k: [int(x) for x in v[:count]] for k, v in h.fields().items()},
        "max_nodes": int(h.kind.shape[-1]),
        "node_names": list(program.node_names),
        "leaf_table": [leaf.name for leaf in program.leaves.leaves],
        **bt.complexity(program),
        **extra,
    }


def genome_from_json(d: dict, max_nodes: int) -> op.Genome:
    """Inverse of `genome_json` (checked by `bt.assemble`)."""

    enc = d["encoding"]
    count = len(enc["kind"])
    if count > max_nodes:
        raise ValueError(f"genome of {count} nodes exceeds max_nodes={max_nodes}")
    pad = max_nodes - count
    arrays = {
        k: np.asarray(list(v) + [(-1 if k == "leaf" else 0)] * pad, np.int32)
        for k, v in enc.items()
    }
    program = bt.assemble(**arrays, leaves=execute.structure_table())
    return op.from_program(program)


def _save_state(path: str, genomes: op.Genome, fitness: np.ndarray, key: Any, generation: int):
    h = op.host(genomes)
    meta = json.dumps({"format": STATE_FORMAT, "generation": generation}).encode()
    tmp = path + ".tmp.npz"
    np.savez(
        tmp,
        meta=np.frombuffer(meta, np.uint8),
        key=np.asarray(jax.random.key_data(key) if _typed(key) else key),
        fitness=np.asarray(fitness),
        **h.fields(),
    )
    os.replace(tmp, path)


def _typed(key: Any) -> bool:
    return jnp.issubdtype(jnp.asarray(key).dtype, jax.dtypes.prng_key)


def load_state(path: str, cfg: EvolveConfig) -> tuple[op.Genome, np.ndarray, jax.Array, int]:
    """(genomes, fitness, breeding key, generations done) from `population.npz`."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"--resume: no saved population at {path}")
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(bytes(z["meta"]).decode())
        if meta.get("format") != STATE_FORMAT:
            raise ValueError(f"{path}: not an evolve state ({meta.get('format')!r})")
        g = op.Genome(**{k: np.asarray(z[k]) for k in ("kind", "param", "leaf", "arity")})
        fitness, key = np.asarray(z["fitness"]), jnp.asarray(z["key"])
    if g.kind.shape != (cfg.population, cfg.max_nodes):
        raise ValueError(
            f"{path}: population of shape {g.kind.shape}, this run wants "
            f"({cfg.population}, {cfg.max_nodes}) (population, max_nodes)"
        )

    table = execute.structure_table()
    for i in range(g.kind.shape[0]):  # a corrupt file fails here, naming the individual
        try:
            bt.check_structure(g.kind[i], g.param[i], g.leaf[i], g.arity[i], table)
        except ValueError as e:
            raise ValueError(f"{path}: individual {i}: {e}") from e
    return jax.tree.map(jnp.asarray, g), fitness, key, int(meta["generation"])


def _bar(done: int, total: int, width: int = 20) -> str:
    filled = int(round(width * done / total))
    return "[" + "#" * filled + "." * (width - filled) + "]"


def evolve(cfg: EvolveConfig, log: Callable[[str], None] = print) -> dict:
    """Run (or resume) the search; returns the summary written to `cfg.results`."""
    goals = np.asarray(cfg.goals, np.float32)
    if goals.ndim != 2 or goals.shape[1] != 2:
        raise ValueError(f"goals must be (x, y) pairs, got shape {goals.shape}")
    os.makedirs(cfg.out_dir, exist_ok=True)
    state_path = os.path.join(cfg.out_dir, "population.npz")
    history_path = os.path.join(cfg.out_dir, "history.json")
    if cfg.resume:
        genomes, fitness_prev, key, start = load_state(state_path, cfg)
        with open(history_path) as f:
            history = json.load(f)["generations"][:start]
    elif os.path.exists(state_path):
        raise FileExistsError(
            f"{state_path} exists: pass --resume to continue it or choose another --out-dir"
        )
    components, env, run = load_components(cfg)
    env.check_goals(goals)

    table = execute.structure_table()
    alphabet = op.Alphabet.of(table, max_children=cfg.max_children)
    eval_key = jax.random.PRNGKey(cfg.eval_seed)
    searched = search_env(env, cfg)
    evaluate = make_evaluator(components, searched, goals, cfg)

    def score(genomes):
        """(fitness_of's scores, the stats) of one evaluation of `genomes`."""
        stats = evaluate(genomes, eval_key, cfg.episodes)
        return fitness_of(stats, genomes, cfg, searched.episode_length), stats

    @jax.jit
    def generation(genomes, key):
        scores, stats = score(genomes)
        k_next, key = jax.random.split(key)
        children = op.next_generation(k_next, genomes, scores["fitness"], alphabet, cfg.breeding)
        steps = jnp.sum(stats["steps"])
        return scores, stats["stalls"].sum(), steps, children, key

    if not cfg.resume:
        k_init, key = jax.random.split(jax.random.PRNGKey(cfg.seed))
        genomes = jax.jit(
            lambda k: op.initial_population(
                k, alphabet, cfg.max_nodes, cfg.population, cfg.breeding.p_inner
            )
        )(k_init)
        history, start = [], 0

    # Fig. 3 under the same evaluation (the same call, a population of one)
    t0 = time.perf_counter()
    fig3 = jax.tree.map(lambda x: x[None], fig3_genome(cfg.max_nodes))
    fig3_scores = jax.device_get(jax.jit(lambda g: score(g)[0])(fig3))
    fig3_fit = {k: float(v[0]) for k, v in fig3_scores.items()}
    log(
        f"Fig. 3 under this evaluation: fitness {fig3_fit['fitness']:.4f} (success "
        f"{fig3_fit['success']:.3f}, violations {fig3_fit['violations']:.3f}, "
        f"{fig3_fit['nodes']:.0f} nodes) [{time.perf_counter() - t0:.0f}s with compile]"
    )

    # compiled before the first generation, so that a generation's time is its own (the
    # search's wall-clock includes the compile)
    wall0 = time.perf_counter()
    generation = generation.lower(genomes, key).compile()
    log(f"generation program compiled in {time.perf_counter() - wall0:.0f}s")
    loop0 = time.perf_counter()
    spent_before = history[-1]["wall_s"] if history else 0.0
    best_ever = max(history, key=lambda h: h["best_fitness"]) if history else None
    steps_total = 0.0
    for gen in range(start, cfg.generations):
        t = time.perf_counter()
        scores, stalls, steps, children, key_next = generation(genomes, key)
        scores = jax.device_get(scores)
        dt = time.perf_counter() - t
        steps_total += float(steps)
        fit = np.asarray(scores["fitness"])
        b = int(np.argmax(fit))
        best_g = jax.tree.map(lambda x, b=b: x[b], genomes)
        rec = {
            "generation": gen,
            "best_fitness": float(fit[b]),
            "mean_fitness": float(fit.mean()),
            "best_success": float(scores["success"][b]),
            "best_violations": float(scores["violations"][b]),
            "best_steps": float(scores["steps"][b]),
            "best_nodes": int(scores["nodes"][b]),
            "mean_nodes": float(np.mean(scores["nodes"])),
            "stalls": float(stalls),
            "env_steps": float(steps),
            "gen_s": dt,
            "wall_s": spent_before + time.perf_counter() - wall0,
        }
        history.append(rec)
        if best_ever is None or rec["best_fitness"] > best_ever["best_fitness"]:
            best_ever = rec
            best_doc = genome_json(
                best_g,
                generation=gen,
                fitness=rec["best_fitness"],
                success=rec["best_success"],
                violations=rec["best_violations"],
            )
            _write_best(cfg.out_dir, best_g, best_doc)
        # the population whose fitness was just measured, then the bred one: resume breeds on
        _save_state(state_path, children, fit, key_next, gen + 1)
        with open(history_path, "w") as f:
            json.dump({"generations": history, "fig3": fig3_fit}, f, indent=1)
        genomes, key = children, key_next
        done = gen + 1 - start
        eta = (time.perf_counter() - loop0) / done * (cfg.generations - gen - 1)
        log(
            f"{_bar(gen + 1, cfg.generations)} gen {gen + 1:3d}/{cfg.generations}  "
            f"best {rec['best_fitness']:.4f} (success {rec['best_success']:.2f}, "
            f"viol {rec['best_violations']:.2f}, {rec['best_steps']:.0f} steps, "
            f"{rec['best_nodes']} nodes)  "
            f"mean {rec['mean_fitness']:.3f}  fig3 {fig3_fit['fitness']:.4f}  "
            f"{float(steps) / dt:9.0f} env-steps/s  {dt:5.1f}s/gen  ETA {eta:5.0f}s"
        )
    wall = spent_before + time.perf_counter() - wall0
    with open(os.path.join(cfg.out_dir, "best.json")) as f:
        best_doc = json.load(f)
    best_g = genome_from_json(best_doc, cfg.max_nodes)
    final = _final_comparison(make_evaluator(components, env, goals, cfg), best_g, cfg)
    summary = _summary(cfg, history, fig3_fit, best_doc, final, wall, run)
    log(
        f"best tree (fitness {best_doc['fitness']:.4f}):\n{bt.unicode_tree(genome_program(best_g))}"
    )
    if cfg.results is not None:
        _write_results(cfg, summary, history, fig3_fit, best_g)
        log(f"wrote {cfg.results}")
    return summary


def _write_best(out_dir: str, g: op.Genome, doc: dict) -> None:
    program = genome_program(g)
    with open(os.path.join(out_dir, "best.json"), "w") as f:
        json.dump(doc, f, indent=1)
    with open(os.path.join(out_dir, "best.xml"), "w") as f:
        f.write(bt.to_btcpp_xml(program, tree_id="EvolvedTree"))
    with open(os.path.join(out_dir, "best.txt"), "w") as f:
        f.write(bt.unicode_tree(program))


def _final_comparison(evaluate, best: op.Genome, cfg: EvolveConfig) -> dict:
    """The best tree and Fig. 3 on fresh starts, `final_episodes` per goal, one call."""
    pair = jax.tree.map(lambda a, b: jnp.stack([a, b]), best, fig3_genome(cfg.max_nodes))
    key = jax.random.fold_in(jax.random.PRNGKey(cfg.eval_seed), 1)
    stats = jax.device_get(
        jax.jit(lambda g: evaluate(g, key, cfg.final_episodes))(jax.tree.map(jnp.asarray, pair))
    )
    out = {}
    for i, name in enumerate(("best", "fig3")):
        per_goal = [
            {
                "goal": [float(x) for x in cfg.goals[g]],
                "success_rate": float(np.mean(stats["success"][g, i])),
                "violations_mean": float(np.mean(stats["violations"][g, i])),
                "steps_mean": float(np.mean(stats["steps"][g, i])),
            }
            for g in range(len(cfg.goals))
        ]
        out[name] = {
            "success_rate": float(np.mean(stats["success"][:, i])),
            "violations_mean": float(np.mean(stats["violations"][:, i])),
            "stalls": float(np.sum(stats["stalls"][:, i])),
            "per_goal": per_goal,
        }
    return out


def _summary(cfg, history, fig3_fit, best_doc, final, wall, run) -> dict:

    fig3_program = execute.fig3_structure()
    return {
        "command": "ebt-jax evolve " + " ".join(_flags(cfg)),
        "run": cfg.run,
        "backend": cfg.backend,
        "device": device_kind(),
        "population": cfg.population,
        "generations": len(history),
        "max_nodes": cfg.max_nodes,
        "episodes_per_goal": cfg.episodes,
        "episode_length": cfg.episode_length or run.trainer.env.episode_length,
        "final_episode_length": run.trainer.env.episode_length,
        "goals": [list(g) for g in cfg.goals],
        "violation_weight": cfg.violation_weight,
        "size_weight": cfg.size_weight,
        "steps_weight": cfg.steps_weight,
        "wall_clock_s": wall,
        "env_steps": float(sum(h["env_steps"] for h in history)),
        "best": {
            "fitness": best_doc["fitness"],
            "success": best_doc["success"],
            "violations": best_doc["violations"],
            "generation": best_doc["generation"],
            "nodes": best_doc["nodes"],
            "depth": best_doc["depth"],
            "encoding": best_doc["encoding"],
            "node_names": best_doc["node_names"],
        },
        "fig3": {**fig3_fit, **bt.complexity(fig3_program)},
        "best_ge_fig3": bool(best_doc["fitness"] >= fig3_fit["fitness"]),
        "final_comparison": {"episodes_per_goal": cfg.final_episodes, **final},
        "history": history,
    }


def _flags(cfg: EvolveConfig) -> list[str]:
    default = EvolveConfig()
    out = []
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if v != getattr(default, f.name) and f.name not in ("resume", "breeding", "goals"):
            out.append(f"--{f.name.replace('_', '-')} {v}")
    return out


def _write_results(cfg, summary, history, fig3_fit, best_g) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base = os.path.splitext(cfg.results)[0]
    os.makedirs(os.path.dirname(cfg.results) or ".", exist_ok=True)
    gens = [h["generation"] + 1 for h in history]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.plot(gens, [h["best_fitness"] for h in history], label="best")
    ax.plot(gens, [h["mean_fitness"] for h in history], label="population mean")
    ax.axhline(fig3_fit["fitness"], color="k", ls="--", label="Fig. 3 (same evaluation)")
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness = success - λ·violations - μ·nodes - ν·steps/T")
    ax.set_title(f"evolve: population {cfg.population}, {cfg.run}")
    ax.legend(loc="lower right")
    fig.tight_layout()
    png = base + "_fitness.png"
    fig.savefig(png, dpi=120)
    plt.close(fig)
    text = base + "_best.txt"
    with open(text, "w") as f:
        f.write("Evolved tree:\n" + bt.unicode_tree(genome_program(best_g)))
        f.write("\nFig. 3:\n" + bt.unicode_tree(execute.fig3_structure()))
    xml = base + "_best.xml"
    with open(xml, "w") as f:
        f.write(bt.to_btcpp_xml(genome_program(best_g), tree_id="EvolvedTree"))
    summary = {**summary, "fitness_png": png, "best_tree_txt": text, "best_tree_xml": xml}
    with open(cfg.results, "w") as f:
        json.dump(summary, f, indent=1)
