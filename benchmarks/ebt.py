"""Cost of the EBT's trees (docs/design.md#benchmarks), two sections:

- execution: tree-executed env steps/s over policy-executed env steps/s (the Fig. 3 tree), same
  components, goals, keys and batch, same env;
- training: training env steps/s of `ebt` (higl_safe's learning as the training EBT) over
  `higl_safe` (the plain loop), same preset, one steady chunk each (`time_steady_chunk`), both
  trainers built in this run and timed alternately, each at its fastest of `train-repeats`.

    python -m benchmarks.ebt [--sections execution,training] [--batch 2500]
                             [--components shipped:ebt,fresh] [--backends kinematic,mjx]
                             [--episode-length 500] [--hidden 300,300] [--repeats 3]
                             [--landmarks 20] [--train-preset paper]
                             [--train-seeds 1] [--train-chunk-steps N] [--train-repeats 3]
                             [--results-dir DIR] [--profile-dir DIR]

A section not run this time keeps its rows, ratios and workload from the existing ebt.json
(marked `"carried_from_previous_file": true` in its workload entry): each ratio is computed from
rows of the run that measured it.

Execution workloads (`--components`, each measured in this run):
- a trained run (`shipped:<agent>`, a run directory, `RUN_DIR@best`; default `shipped:ebt`, the
  EBT row of `ebt-jax table1 --shipped`): Table I's execution of it (`ebt.evaluate_tree`'s): per
  seed the components `ebt.seed_components` builds from Table I's landmark key and evaluation
  key (`ebt.execution_keys`, `Table1Config.eval_seed`), each of Table I's five goals executed by
  `ebt.run` as its own batch of `batch / 5` episodes (2500: the paper's 500 per goal) of the
  run's episode length, which end on success. Rows `execution_{tree,policy}_{backend}`, ratios
  `tree_vs_policy_execution_{backend}` and `tree_vs_policy_execution` (the smallest over the
  backends run).
- `fresh`: the untrained stress test: `batch` episodes in lockstep to goal (0, 8) of
  `episode_length` steps, freshly initialised higl_safe networks of width `hidden` and
  `landmarks` coverage landmarks (FPS picks among free-space points with delta clearance, a
  stand-in for replay states); no episode reaches the goal, so every one runs its full length,
  the most steps a batch can take. Rows `execution_{tree,policy}_{backend}_fresh`, ratios
  `tree_vs_policy_execution_fresh_{backend}` and `tree_vs_policy_execution_fresh`.
`--landmarks 0`: the path is the goal alone, so the tree's cost without CompLkGraph's first pick.
Steps/s counts the env steps the episodes actually took; the executors are timed alternately,
each at its fastest of `repeats` runs (the machine may be shared).
`training_{agent}_{preset}` rows are env steps/s (all seeds), ratio `ebt_vs_higl_safe_training`.
`--profile-dir DIR`: each executor also traced once on each workload's first batch, its kernels
per env-step slot written there slowest first with the JAX operation each came from (where the
tree's execution spends what the policy's does not).
Writes benchmarks/results/ebt.json.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import re
import tempfile
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import tyro

from benchmarks._common import RESULTS_DIR, device_name, time_fn, time_steady_chunk, write_results
from ebt_jax.agents import agent_config, ebt
from ebt_jax.agents.ebt.evaluate import num_seeds_of
from ebt_jax.agents.higl import make_higl
from ebt_jax.agents.registry import AGENTS
from ebt_jax.envs import PointMaze
from ebt_jax.results.experiments import PresetName, Table1Config
from ebt_jax.runs import SHIPPED_PREFIX, load_source, run_labels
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


@dataclasses.dataclass(frozen=True)
class Workload:
    """What both executors execute: each batch is (components, goal [2], key) of `episodes`
    episodes in `env`; `describe` goes into ebt.json's workload entry."""

    env: Any
    batches: tuple[tuple[ebt.Components, jax.Array, jax.Array], ...]
    episodes: int
    describe: dict


def fresh_workload(
    backend: str, batch: int, episode_length: int, hidden, landmarks: int | None
) -> Workload:
    """The untrained stress test: `batch` episodes in lockstep to GOAL by `components_for`'s
    networks, none of which reaches it (every episode runs `episode_length` steps)."""
    env = PointMaze(backend=backend, sensors=True, episode_length=episode_length)
    comp = components_for(env, hidden, landmarks=landmarks)
    goal, key = jnp.asarray(GOAL, jnp.float32), jax.random.PRNGKey(1)
    describe = {
        "components": FRESH,
        "networks": "freshly initialised (no goal reached: every episode runs its full length)",
        "hidden": list(hidden),
        "landmarks": landmarks,
        "goals": [list(GOAL)],
        "episodes_per_goal": batch,
        "episode_length": episode_length,
    }
    return Workload(env, ((comp, goal, key),), batch, describe)


def trained_workload(source: str, backend: str, batch: int, landmarks: int | None) -> Workload:
    """Table I's execution of the trained run `source` on `backend`: per seed, the components
    and episode key of `ebt.evaluate_tree` (`ebt.execution_keys` of Table I's evaluation key),
    each of Table I's goals its own batch of `batch / len(goals)` episodes."""
    goals = np.asarray(TABLE1_GOALS, np.float32)
    loaded = load_source(source, backend)
    trainer, state = loaded.trainer, loaded.state
    ebt.check_tree_agent(trainer.cfg.agent.name)
    num_seeds = num_seeds_of(state)
    episode_keys, landmark_keys = ebt.execution_keys(TABLE1_SEED, num_seeds)
    batches = []
    for s in range(num_seeds):
        comp = ebt.seed_components(trainer, state, s, landmark_keys[s], landmarks)
        batches += [(comp, jnp.asarray(g), episode_keys[s]) for g in goals]
    describe = {
        "components": source,
        "networks": "trained (episodes end on success)",
        "run": run_labels(loaded),
        "hidden": list(trainer.cfg.agent.hidden),
        "landmarks": landmarks,
        "eval_seed": TABLE1_SEED,
        "goals": goals.tolist(),
        "episodes_per_goal": batch // len(goals),
        "episode_length": trainer.env.episode_length,
    }
    return Workload(trainer.env, tuple(batches), batch // len(goals), describe)


def profile_workload(workload: Workload, out_dir: str, name: str) -> None:
    """Each executor's program on the workload's first batch, run once under ``jax.profiler``
    (``bt_tick.profiled``): ``<out_dir>/ebt_<name>_<executor>_kernels.json`` (per env-step slot,
    the episode length per run: wall-clock, kernels, kernel time; the kernels slowest first, each
    with the JAX operation it came from) and the optimised HLO beside it."""
    from benchmarks.bt_tick import compile_run, profiled
    from ebt_jax.agents.ebt import execute

    comp, goal, key = workload.batches[0]
    slots = workload.env.episode_length
    for executor in ebt.EXECUTORS:
        fn = jax.jit(
            functools.partial(
                execute._run_jit,
                executor=executor,
                env=workload.env,
                num_episodes=workload.episodes,
                config=ebt.ExecConfig(),
                record=False,
            )
        )
        run = functools.partial(fn, comp, goal, key)
        compiled = compile_run(run)
        summary, kernels = profiled(run, slots, compiled, unit="slot")
        stem = Path(out_dir) / f"ebt_{name}_{executor}"
        stem.with_suffix(".hlo.txt").write_text(compiled.as_text())
        payload = {"episodes": workload.episodes, "slots": slots, "summary": summary}
        Path(f"{stem}_kernels.json").write_text(
            json.dumps({**payload, "kernels": kernels}, indent=1)
        )
        print(f"{name} {executor}: {summary['kernel_us']:.1f} kernel-µs per slot, "
              f"{summary['kernels']:.1f} kernels, busy {summary['busy_fraction']:.2f}", flush=True)  # fmt: skip


def measure(workload: Workload, repeats: int, label: str = "") -> dict[str, dict]:
    """{executor: {"steps_per_s", "seconds", "steps", "success"}} of one workload: the two
    executors timed alternately (a busy machine slows both alike), each at its fastest of
    `repeats` runs over all its batches; steps are the env steps its episodes took (ended on
    success or at the episode length), success the fraction of its episodes that reached the
    goal. Each run's time is printed as it ends (`label` first), so a run stopped part-way
    still shows what it measured."""
    config = ebt.ExecConfig()

    def runner(executor):
        def fn():
            return [
                ebt.run(executor, comp, workload.env, goal, key, workload.episodes, config).stats
                for comp, goal, key in workload.batches
            ]

        return fn

    fns = {executor: runner(executor) for executor in ebt.EXECUTORS}
    out = {}
    for executor, fn in fns.items():
        t0 = time.perf_counter()
        stats = jax.device_get(fn())
        out[executor] = {
            "steps": float(sum(np.sum(st["steps"]) for st in stats)),
            "success": float(np.mean([st["success"] for st in stats])),
        }
        print(f"{label}{executor}: first run {time.perf_counter() - t0:.1f}s (compile and run), "
              f"{out[executor]['steps']:.0f} env steps", flush=True)  # fmt: skip
    best = dict.fromkeys(fns, float("inf"))
    for r in range(repeats):
        for executor, fn in fns.items():
            seconds = time_fn(fn, repeats=1, warmup=0)
            best[executor] = min(best[executor], seconds)
            print(f"{label}{executor}: run {r + 1}/{repeats} {seconds:.2f}s", flush=True)
    for executor, o in out.items():
        o["seconds"] = best[executor]
        o["steps_per_s"] = o["steps"] / best[executor]
    return out


def parse_components(components: str, batch: int) -> tuple[str, ...]:
    """`--components` as a tuple: FRESH and at most one trained run (ValueError otherwise, and
    when `batch` does not split into Table I's goals)."""
    items = tuple(components.split(","))
    trained = [c for c in items if c != FRESH]
    if not all(items) or len(set(items)) != len(items) or len(trained) > 1:
        raise ValueError(
            f"--components: {FRESH} and/or one trained run (a run directory or "
            f"shipped:<agent>), comma-separated, each once; got {components!r}"
        )
    if trained and batch % len(TABLE1_GOALS):
        raise ValueError(
            f"--batch {batch}: a trained run executes Table I's {len(TABLE1_GOALS)} goals, "
            f"batch / {len(TABLE1_GOALS)} episodes each: give a multiple of {len(TABLE1_GOALS)}"
        )
    return items


# the training EBT (the registry's tree-executed agent) and the plain loop it is measured against
# (the agent whose run its Table I row executes when it has none of its own)
EBT_AGENT = next(n for n, e in AGENTS.items() if e.executor == "tree")
PLAIN_AGENT = AGENTS[EBT_AGENT].row_from
TRAINING_AGENTS = (PLAIN_AGENT, EBT_AGENT)
TRAINING_RATIO = f"{EBT_AGENT}_vs_{PLAIN_AGENT}_training"
SECTIONS = {"execution": "execution_", "training": "training_"}
SECTION_RATIOS = {"execution": "tree_vs_policy_execution", "training": TRAINING_RATIO}
# the execution workloads: the untrained stress test, and (default) Table I's EBT row from the
# shipped agents (`ebt-jax table1 --shipped`); the fresh one's rows and ratios carry a suffix
FRESH = "fresh"
DEFAULT_COMPONENTS = f"{SHIPPED_PREFIX}{EBT_AGENT},{FRESH}"
WORKLOAD_SUFFIX = {FRESH: "_fresh"}
# Table I's execution goals and evaluation key
TABLE1_GOALS = Table1Config.goals
TABLE1_SEED = Table1Config.eval_seed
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
    # episodes executed: a trained run's over Table I's goals (batch / 5 in lockstep per goal;
    # 2500: the paper's 500 per goal), the fresh workload's in lockstep to one goal
    batch: int = 2500
    # comma-separated execution workloads: a trained run (shipped:<agent>, RUN_DIR,
    # RUN_DIR@best; its rows and ratios carry no suffix) and/or "fresh" (untrained, "_fresh")
    components: str = DEFAULT_COMPONENTS
    # steps per episode of the fresh workload (a trained run executes its own)
    episode_length: int = 500
    # comma-separated physics backends of the execution section
    backends: str = "kinematic,mjx"
    # comma-separated network widths of the fresh workload (a trained run has its own)
    hidden: str = "300,300"
    # timed repeats of the execution section (fastest)
    repeats: int = 3
    # coverage landmarks of the executed components (0: the goal alone; at most a trained
    # run's n_landmark_coverage)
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
    # also trace each executor once on each execution workload's first batch and write its
    # kernels and HLO into this folder (ebt_<workload>_<backend>_<executor>_kernels.json)
    profile_dir: str | None = None


def main(argv=None) -> dict:
    args = tyro.cli(EbtBenchConfig, args=argv, description=__doc__.split("\n\n")[0])
    sections = args.sections.split(",")
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown or not sections:
        raise ValueError(f"--sections: unknown {unknown}; choose from {tuple(SECTIONS)}")
    hidden = tuple(int(h) for h in args.hidden.split(","))
    workloads = parse_components(args.components, args.batch)
    if args.profile_dir is not None:
        if "execution" not in sections:
            raise ValueError("--profile-dir traces the execution section: add it to --sections")
        Path(args.profile_dir).mkdir(parents=True, exist_ok=True)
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
            exec_ratios, works = {}, {}
            for item in workloads:
                suffix = WORKLOAD_SUFFIX.get(item, "")
                ratio = f"tree_vs_policy_execution{suffix}"
                per_backend = {}
                for backend in args.backends.split(","):
                    if item == FRESH:
                        work = fresh_workload(
                            backend, args.batch, args.episode_length, hidden, args.landmarks
                        )
                    else:
                        work = trained_workload(item, backend, args.batch, args.landmarks)
                    measured = measure(work, args.repeats, f"{item} on {backend}: ")
                    if args.profile_dir is not None:
                        name = re.sub(r"\W+", "_", f"{item}_{backend}").strip("_")
                        profile_workload(work, args.profile_dir, name)
                    for executor, m in measured.items():
                        rows.append(
                            {
                                "name": f"execution_{executor}_{backend}{suffix}",
                                "batch": args.batch,
                                "value": m["steps_per_s"],
                                "unit": "env steps/s",
                            }
                        )
                    sps = {e: m["steps_per_s"] for e, m in measured.items()}
                    exec_ratios[f"{ratio}_{backend}"] = sps["tree"] / sps["policy"]
                    per_backend[backend] = {
                        e: {k: m[k] for k in ("steps", "seconds", "success")}
                        for e, m in measured.items()
                    }
                exec_ratios[ratio] = min(
                    exec_ratios[f"{ratio}_{b}"] for b in args.backends.split(",")
                )
                works[ratio] = {**work.describe, "episodes": per_backend}
            ratios.update(exec_ratios)
            workload["execution"] = {"repeats": args.repeats, "workloads": works}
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
