"""Cost of the EBT's trees (docs/design.md#benchmarks), two sections:

- execution: tree-executed env steps/s over policy-executed env steps/s (the Fig. 3 tree), same
  components, same batch, same env;
- training: training env steps/s of `ebt` (higl_safe's learning as the training EBT) over
  `higl_safe` (the plain loop), same preset, one steady chunk each (`time_steady_chunk`), both
  trainers built in this run and timed alternately, each at its fastest of `train-repeats`.

    python -m benchmarks.ebt [--sections execution,training] [--batch 2500]
                             [--episode-length 500] [--backends kinematic,mjx]
                             [--hidden 300,300] [--repeats 3] [--landmarks 20]
                             [--train-preset paper]
                             [--train-seeds 1] [--train-chunk-steps N] [--train-repeats 3]
                             [--results-dir DIR]

A section not run this time keeps its rows, ratios and workload from the existing ebt.json
(marked `"carried_from_previous_file": true` in its workload entry): each ratio is computed from
rows of the run that measured it.

The workload is Table I's: `batch` episodes of `episode_length` steps to goal (0, 8), HIGL-sized
networks (300-300) and 20 coverage landmarks (`--landmarks 0`: the path is the goal alone, so
the tree's cost without CompLkGraph's per-episode first pick). The networks are freshly initialised, not trained
(no checkpoint is needed): their episodes do not reach the goal, so every episode runs its full
length under both executors, the same work per step as a trained agent's failing episode, and
the most steps a batch can take. Landmarks are FPS picks among free-space points with delta
clearance (a stand-in for replay states). Steps/s counts the env steps actually taken; the executors are timed alternately, each at
its fastest of `repeats` runs (the machine may be shared).
Rows: `execution_{tree,policy}_{backend}` env steps/s; ratios `tree_vs_policy_execution_{backend}`
and `tree_vs_policy_execution` (the smallest over the backends run); `training_{agent}_{preset}`
env steps/s (all seeds), ratio `ebt_vs_higl_safe_training`. Writes benchmarks/results/ebt.json.
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import tyro

from benchmarks._common import RESULTS_DIR, device_name, time_fn, time_steady_chunk, write_results
from ebt_jax.agents import agent_config, ebt
from ebt_jax.agents.ebt import execute
from ebt_jax.agents.higl import make_higl
from ebt_jax.agents.registry import AGENTS
from ebt_jax.envs import PointMaze
from ebt_jax.results.experiments import PresetName
from ebt_jax.train import HostConfig, Trainer, preset

GOAL = (0.0, 8.0)


def components_for(
    env: PointMaze, hidden: tuple[int, ...], seed: int = 0, landmarks: int | None = None
) -> ebt.Components:
    """Fresh higl_safe networks of width `hidden` and `landmarks` coverage landmarks in `env`
    (None: the paper's 20; 0: every landmark path is the goal alone)."""
    train_cfg = preset("paper", PLAIN_AGENT)
    train_cfg = dataclasses.replace(train_cfg, agent=agent_config(PLAIN_AGENT, hidden=hidden))
    agent = make_higl(train_cfg, env)
    cfg = agent.config
    k_agent, k_pool, k_fps = jax.random.split(jax.random.PRNGKey(seed), 3)
    state = agent.init(k_agent)
    pool_xy = env.maze.sample_free(k_pool, (cfg.initial_sample,), 0.0)
    pool = jnp.zeros((cfg.initial_sample, env.observation_size)).at[:, :2].set(pool_xy)
    num = cfg.n_landmark_coverage if landmarks is None else landmarks
    return ebt.from_higl(agent, state, ebt.coverage_landmarks(pool, env.keeps_delta, k_fps, num))


def measure(
    backend: str,
    batch: int,
    episode_length: int,
    hidden,
    repeats: int,
    landmarks: int | None = None,
) -> dict:
    """{executor: env steps/s} for one backend: the two executors timed alternately (a busy
    machine slows both alike), each at its fastest of `repeats` runs."""
    env = PointMaze(backend=backend, sensors=True, episode_length=episode_length)
    comp = components_for(env, hidden, landmarks=landmarks)
    goal, key = jnp.asarray(GOAL, jnp.float32), jax.random.PRNGKey(1)

    def runner(executor):
        def fn(c, g, k):
            return execute._run_jit(
                c,
                g,
                k,
                executor=executor,
                env=env,
                num_episodes=batch,
                config=ebt.ExecConfig(),
                record=False,
            )

        return fn

    fns = {executor: runner(executor) for executor in ebt.EXECUTORS}
    steps = {
        e: float(np.sum(np.asarray(fn(comp, goal, key).stats["steps"]))) for e, fn in fns.items()
    }
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(repeats):
        for executor, fn in fns.items():
            seconds = time_fn(fn, comp, goal, key, repeats=1, warmup=0)
            best[executor] = min(best[executor], seconds)
    return {e: steps[e] / best[e] for e in fns}


# the training EBT (the registry's tree-executed agent) and the plain loop it is measured against
# (the agent whose run its Table I row executes when it has none of its own)
EBT_AGENT = next(n for n, e in AGENTS.items() if e.executor == "tree")
PLAIN_AGENT = AGENTS[EBT_AGENT].row_from
TRAINING_AGENTS = (PLAIN_AGENT, EBT_AGENT)
TRAINING_RATIO = f"{EBT_AGENT}_vs_{PLAIN_AGENT}_training"
SECTIONS = {"execution": "execution_", "training": "training_"}
SECTION_RATIOS = {"execution": "tree_vs_policy_execution", "training": TRAINING_RATIO}
# the results file: benchmarks/results/<this module's name>.json
BENCHMARK = Path(__file__).stem


def training_trainer(agent: str, preset_name: str, seeds: int, chunk_steps: int | None) -> Trainer:
    """A trainer of `agent` on preset `preset_name` (chunk of `chunk_steps` env steps per seed if
    given), host side silent and without checkpoints."""
    cfg = preset(preset_name, agent, num_seeds=seeds)
    if chunk_steps is not None:
        cfg = dataclasses.replace(
            cfg, eval_every_steps=chunk_steps, total_steps=max(cfg.total_steps, chunk_steps)
        )
    host = HostConfig(out_dir=tempfile.mkdtemp(prefix=f"bench_ebt_{agent}_"), checkpoint=False)
    return Trainer(cfg, host, log=lambda s: None)


def measure_training(
    preset_name: str, seeds: int, chunk_steps: int | None, repeats: int
) -> dict[str, float]:
    """{agent: training env steps/s (all seeds)} for higl_safe and ebt: one steady chunk each
    (`time_steady_chunk`), timed alternately, each at its fastest of `repeats`."""
    trainers = {a: training_trainer(a, preset_name, seeds, chunk_steps) for a in TRAINING_AGENTS}
    best = dict.fromkeys(trainers, float("inf"))
    for _ in range(repeats):
        for agent, trainer in trainers.items():
            seconds, _ = time_steady_chunk(trainer)
            best[agent] = min(best[agent], seconds)
    return {a: t.cfg.eval_every_steps * t.cfg.num_seeds / best[a] for a, t in trainers.items()}


def _previous(results_dir: str | None) -> dict:
    path = Path(results_dir) if results_dir is not None else RESULTS_DIR
    path = path / f"{BENCHMARK}.json"
    return json.loads(path.read_text()) if path.exists() else {}


def _carried(previous: dict, section: str) -> tuple[list, dict, dict | None]:
    """Rows, ratios and workload of `section` in a previous ebt.json (a file from before the
    training section has a flat execution workload)."""
    rows = [r for r in previous.get("rows", []) if r["name"].startswith(SECTIONS[section])]
    ratios = {
        k: v for k, v in previous.get("ratios", {}).items() if k.startswith(SECTION_RATIOS[section])
    }
    workload = previous.get("workload", {})
    if section == "execution" and "episode_length" in workload:
        workload = {"execution": workload}
    work = workload.get(section)
    return rows, ratios, (None if work is None else {**work, "carried_from_previous_file": True})


@dataclasses.dataclass(frozen=True)
class EbtBenchConfig:
    """Cost of the EBT's trees: execution by the tree vs the policy, training EBT vs plain loop."""

    # comma-separated sections to measure (the others are carried from the existing file)
    sections: str = "execution,training"
    # episodes executed in lockstep
    batch: int = 2500
    # steps per executed episode
    episode_length: int = 500
    # comma-separated physics backends of the execution section
    backends: str = "kinematic,mjx"
    # comma-separated network widths of the executed components
    hidden: str = "300,300"
    # timed repeats of the execution section (fastest)
    repeats: int = 3
    # coverage landmarks of the executed components (0: the goal alone)
    landmarks: int = 20
    # training preset of the training section
    train_preset: PresetName = "paper"
    # seeds of the training section
    train_seeds: int = 1
    # env steps per seed of the timed training chunk (None: the preset's)
    train_chunk_steps: int | None = None
    # timed repeats of the training section (fastest)
    train_repeats: int = 3
    # where the results file goes (None: benchmarks/results)
    results_dir: str | None = None


def main(argv=None) -> dict:
    args = tyro.cli(EbtBenchConfig, args=argv, description=__doc__.split("\n\n")[0])
    sections = args.sections.split(",")
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown or not sections:
        raise ValueError(f"--sections: unknown {unknown}; choose from {tuple(SECTIONS)}")
    hidden = tuple(int(h) for h in args.hidden.split(","))
    previous = _previous(args.results_dir)
    carry = [s for s in SECTIONS if s not in sections]
    if carry and previous and previous.get("device") != device_name():
        raise ValueError(
            f"ebt.json was measured on {previous.get('device')!r}, this run is on "
            f"{device_name()!r}: run every section (--sections execution,training) here"
        )
    rows, ratios, workload = [], {}, {}
    for section in SECTIONS:
        if section not in sections:
            carried_rows, carried_ratios, work = _carried(previous, section)
            rows += carried_rows
            ratios.update(carried_ratios)
            if work is not None:
                workload[section] = work
            continue
        if section == "execution":
            exec_ratios = {}
            for backend in args.backends.split(","):
                sps = measure(
                    backend, args.batch, args.episode_length, hidden, args.repeats, args.landmarks
                )
                for executor, value in sps.items():
                    rows.append(
                        {
                            "name": f"execution_{executor}_{backend}",
                            "batch": args.batch,
                            "value": value,
                            "unit": "env steps/s",
                        }
                    )
                exec_ratios[f"tree_vs_policy_execution_{backend}"] = sps["tree"] / sps["policy"]
            exec_ratios["tree_vs_policy_execution"] = min(exec_ratios.values())
            ratios.update(exec_ratios)
            workload["execution"] = {
                "episode_length": args.episode_length,
                "hidden": list(hidden),
                "landmarks": args.landmarks,
                "goal": list(GOAL),
                "networks": "freshly initialised (no goal reached: every episode runs its full length)",
                "repeats": args.repeats,
            }
        else:
            sps = measure_training(
                args.train_preset, args.train_seeds, args.train_chunk_steps, args.train_repeats
            )
            for agent, value in sps.items():
                rows.append(
                    {
                        "name": f"training_{agent}_{args.train_preset}",
                        "batch": args.train_seeds,
                        "value": value,
                        "unit": "env steps/s (all seeds)",
                    }
                )
            ratios[TRAINING_RATIO] = sps[EBT_AGENT] / sps[PLAIN_AGENT]
            cfg = preset(args.train_preset, EBT_AGENT)
            workload["training"] = {
                "preset": args.train_preset,
                "seeds": args.train_seeds,
                "chunk_steps": args.train_chunk_steps or cfg.eval_every_steps,
                "backend": cfg.env.backend,
                "timed": "one steady chunk per agent past planner_start_step (time_steady_chunk)",
                "repeats": args.train_repeats,
            }
    path = write_results(BENCHMARK, rows, ratios, results_dir=args.results_dir)
    # The workloads beside the docs/design.md#benchmarks keys (rows carry only the batch size).
    payload = json.loads(path.read_text())
    payload["sections_measured"] = sections
    payload["workload"] = workload
    path.write_text(json.dumps(payload, indent=2) + "\n")
    return ratios


if __name__ == "__main__":
    main()
