"""Every docs/design.md#benchmarks throughput number in ONE process, one table, `benchmarks/results/<device>.json`.

    python benchmarks/run_all.py                      # defaults: the full workloads
    python benchmarks/run_all.py --goals 5 --episodes-per-goal 100 --episode-length 500 \\
        --env-batches 1,1024 --train-preset paper --train-chunk-steps 1000   # a 2-core CPU
    ebt-jax bench run_all --args "--episodes-per-goal 10 ..."

Parts (each shrinkable by its flags, each reusing its own benchmark's functions):

1. **env**: environment steps/s by batch, MJX and the kinematic twin (`env_sps.env_rate`),
   and MuJoCo C single-thread (`env_sps.mujoco_c_rate`). Rows `env/<backend>` by batch.
2. **tree overhead**: the Fig. 3 tree vs the same logic in plain `lax` (`bt_tick.make_runs`),
   rows `bt_tick/{tree,lax,tree_packed}` by batch (`tree_packed`: the tree's state carried as
   a `bt.PackedTreeState`), ratios `tree_vs_lax` and `tree_packed_vs_lax` at the largest batch.
3. **Table I workload**: `--goals` of the paper's five execution goals × `--episodes-per-goal`
   (paper 5 × 500 = 2,500 episodes of 500 steps), executed by the Fig. 3 tree (`ebt.run`'s
   jitted executor, every goal's episodes in one batch as Table I runs a seed; one compile,
   then the whole batch timed) on MJX and on the kinematic twin.
   Components: HIGL-sized (300-300) higl_safe networks, freshly initialised, with 20 coverage
   landmarks (`benchmarks.ebt.components_for`: no checkpoint needed; the networks do not reach
   the goal, so every episode runs its full length, the most work per episode). Rows
   `table1_agent_steps_per_s` (MJX; agent steps = env steps actually taken, summed over the
   episodes, per wall second after compilation) and `table1_agent_steps_per_s/kinematic`.
4. **reference** (`benchmarks.reference_pytrees`): py_trees + MuJoCo C + numpy policies, one
   episode at a time, on the first `--ref-episodes` episodes of the first `--ref-goals` goals of
   the MJX Table I run (same components, same start states). Rows `reference_agent_steps_per_s`
   and the agreement with the MJX run on those episodes (`reference_agree/success`, `.../steps`:
   fractions of episodes with equal success / equal step count). Ratio `table1_vs_reference` =
   MJX Table-I agent steps/s over the reference's, same run; beside it
   `table1_vs_reference_matmul_bound`: this CPU's measured f32 matmul rate
   (`train_ops.matmul_gflops`) over the FLOPs of the two 300-300 forward passes per agent step
   (low-level and subgoal actor) gives a max agent steps/s; over the reference's steps/s that is
   the largest ratio a FLOP-bound CPU run could show; and `table1_vs_reference_env_bound`: the
   MJX env alone at the Table I batch with zero actions (row `table1/mjx/env_only_steps_per_s`,
   `--env-only-steps` steps: the physics without tree or networks, the agents standing still)
   over the reference's steps/s, the largest ratio this device's MJX physics allows.
5. **training**: one steady chunk of `--train-preset` (`_common.time_steady_chunk`, planner on),
   `--train-seeds` vmapped seeds on `--train-backend`; rows `train/env_steps_per_s` and
   `train_paper_<seeds>seeds_seconds`: an ESTIMATE, the paper preset's total steps × seeds /
   the measured steps/s (no full run is timed).
6. **train ops**: operations per env step of the compiled training chunk (`train_ops.count_config`,
   ours only, no baseline), rows `train_ops/<backend>` and `train_ops/<backend>/<part>`.
   Runs last: its GPU-style RNG lowering clears JAX's compilation caches.

Skip any part with `--skip env,bt_tick,table1,reference,train,train_ops`.
"""

from __future__ import annotations

import dataclasses
import os
import re
import sys
import time
from typing import Literal

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402
import numpy as np  # noqa: E402
import tyro  # noqa: E402

from benchmarks import bt_tick, env_sps, reference_pytrees, train_ops  # noqa: E402
from benchmarks._common import (  # noqa: E402
    device_name,
    print_table,
    row,
    time_fn,
    time_steady_chunk,
    write_results,  # noqa: E402
)
from benchmarks.ebt import components_for  # noqa: E402
from ebt_jax.agents import ebt  # noqa: E402
from ebt_jax.agents.ebt import execute  # noqa: E402
from ebt_jax.envs import PointMaze  # noqa: E402
from ebt_jax.results.experiments import PresetName  # noqa: E402

PARTS = ("env", "bt_tick", "table1", "reference", "train", "train_ops")
# The paper's five execution goals (Fig. 4; ebt_jax.evaluate.PAPER_GOALS).
PAPER_GOALS = ((-1.0, 7.0), (0.0, 8.0), (3.0, 6.5), (9.5, 9.5), (8.0, 4.0))


def result_name(device: str) -> str:
    """File stem of a device name: "cpu", or e.g. "NVIDIA_H100_80GB_HBM3"."""
    return re.sub(r"[^A-Za-z0-9.-]+", "_", device).strip("_") or "device"


def _ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x]


def part_env(args) -> list[dict]:
    rows = []
    for backend in args.env_backends.split(","):
        env = PointMaze(backend=backend, sensors=True)
        for b in _ints(args.env_batches):
            rate = env_sps.env_rate(env, b, args.env_steps, args.repeats)
            print(f"env {backend:9s} batch {b:6d}: {rate:,.0f} env steps/s", flush=True)
            rows.append(row(f"env/{backend}", b, rate, "env steps/s"))
    c_rate = env_sps.mujoco_c_rate(PointMaze(backend="kinematic", sensors=True), args.c_steps)
    rows.append(row("env/mujoco_c", 1, c_rate, "env steps/s (single thread, Python loop)"))
    return rows


def part_bt_tick(args) -> tuple[list[dict], dict]:
    rows, secs = [], {}
    for b in _ints(args.tick_batches):
        tree_fn, _, lax_fn = bt_tick.make_runs(b, args.ticks)
        packed_fn = bt_tick.make_runs(b, args.ticks, packed=True)[0]
        for name, fn in (("tree", tree_fn), ("lax", lax_fn), ("tree_packed", packed_fn)):
            t = time_fn(fn, repeats=args.repeats)
            secs[(name, b)] = t
            rows.append(row(f"bt_tick/{name}", b, b * args.ticks / t, "env ticks/s (stub leaves)"))
    big = max(_ints(args.tick_batches))
    ratios = {f"{n}_vs_lax": secs[(n, big)] / secs[("lax", big)] for n in ("tree", "tree_packed")}
    return rows, ratios


def table1_runner(env: PointMaze, episodes: int):
    """The tree executor's jitted run (`ebt.run` without its host checks, done once up front)
    of ``episodes`` episodes, each to its own goal (goal [episodes, 2], keys [episodes, 2])."""

    def fn(comp, goal, key):
        return execute._run_jit(
            comp,
            goal,
            key,
            executor="tree",
            env=env,
            num_episodes=episodes,
            config=ebt.ExecConfig(),
            record=False,
        )

    return fn


def part_table1(args, goals, hidden) -> tuple[list[dict], dict]:
    """Rows and, per backend, {"stats": [per-goal stats], "comp", "env"} (reused by the reference).

    The goals' episodes run as one batch, as Table I runs a seed (`agents.ebt.evaluate`): goal
    g's episodes start from `split(key, episodes_per_goal)`, the starts the reference replays."""
    rows, out = [], {}
    key = jax.random.PRNGKey(args.seed)
    E = args.episodes_per_goal
    n = len(goals) * E
    per_episode_goal, keys = execute.goal_batch(goals, key, E)
    for backend in args.table1_backends.split(","):
        env = PointMaze(backend=backend, sensors=True, episode_length=args.episode_length)
        env.check_goals(np.asarray(goals, np.float32))
        comp = components_for(env, hidden)
        fn = table1_runner(env, n)
        t0 = time.perf_counter()
        jax.block_until_ready(fn(comp, per_episode_goal, keys))
        compile_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        stats = jax.device_get(fn(comp, per_episode_goal, keys).stats)
        secs = time.perf_counter() - t0
        stats = [{k: np.asarray(v)[g * E : (g + 1) * E] for k, v in stats.items()}
                 for g in range(len(goals))]  # fmt: skip
        steps = float(sum(np.sum(s["steps"]) for s in stats))
        sps = steps / secs
        name = "table1_agent_steps_per_s" + ("" if backend == "mjx" else f"/{backend}")
        print(f"table1 {backend}: {n} episodes in one batch, {steps:.0f} agent steps in "
              f"{secs:.2f}s = {sps:,.0f} agent steps/s (first call {compile_s:.1f}s)",
              flush=True)  # fmt: skip
        rows += [
            row(name, n, sps, "agent steps/s (Fig. 3 tree + policies + env, all episodes)"),
            row(f"table1/{backend}/seconds", n, secs, "s for the whole workload (compiled)"),
            row(f"table1/{backend}/first_call_seconds", n, compile_s, "s (compile + one run)"),
            row(
                f"table1/{backend}/success",
                n,
                float(np.mean([s["success"] for s in stats])),
                "fraction (untrained networks)",
            ),
        ]
        out[backend] = {"stats": stats, "comp": comp, "env": env}
        if backend == "mjx":
            # The physics alone at the same batch, the agents standing still (the least contact
            # work a step can have): a ceiling on this workload's agent steps/s on this device.
            env_only = env_sps.env_rate(env, n, args.env_only_steps, repeats=2, zero_actions=True)
            print(f"table1 mjx: env alone (zero actions, batch {n}) {env_only:,.0f} env steps/s",
                  flush=True)  # fmt: skip
            rows.append(
                row(
                    "table1/mjx/env_only_steps_per_s",
                    n,
                    env_only,
                    "env steps/s, same env and batch, zero actions (physics alone: no tree, no nets)",
                )
            )
            out[backend]["env_only"] = env_only
    return rows, out


def actor_flops(comp: ebt.Components) -> float:
    """FLOPs of the two forward passes per agent step (low-level actor, subgoal actor)."""
    total = 0.0
    for level in (comp.params.low, comp.params.high):
        layers = reference_pytrees._dense_layers(level.actor_params["params"]["MLP_0"])
        total += sum(2.0 * w.shape[0] * w.shape[1] for w, _ in layers)
    return total


def part_reference(args, goals, table1) -> tuple[list[dict], dict]:
    if "mjx" not in table1:
        raise SystemExit("the reference compares with the MJX Table I run: keep table1 and mjx")
    env, comp, stats = table1["mjx"]["env"], table1["mjx"]["comp"], table1["mjx"]["stats"]
    key = jax.random.PRNGKey(args.seed)
    res, secs = [], 0.0
    agree_s, agree_n = [], []
    for gi, goal in enumerate(goals[: args.ref_goals]):
        out, dt = reference_pytrees.run_reference(
            comp, env, goal, key, args.episodes_per_goal, first=args.ref_episodes
        )
        secs += dt
        res += out
        for e, r in enumerate(out):
            agree_s.append(r["success"] == float(stats[gi]["success"][e]))
            agree_n.append(r["steps"] == int(stats[gi]["steps"][e]))
    steps = sum(r["steps"] for r in res)
    sps = steps / secs
    gflops = train_ops.matmul_gflops()
    flops = actor_flops(comp)
    bound_sps = gflops * 1e9 / flops
    n = len(res)
    print(f"reference: {n} episodes, {steps} agent steps in {secs:.2f}s = {sps:,.0f} agent steps/s",
          flush=True)  # fmt: skip
    rows = [
        row("reference_agent_steps_per_s", 1, sps, "agent steps/s (py_trees + MuJoCo C + numpy)"),
        row("reference/episodes", n, n, "episodes run by the reference"),
        row("reference_agree/success", n, float(np.mean(agree_s)), "fraction equal to MJX run"),
        row("reference_agree/steps", n, float(np.mean(agree_n)), "fraction equal to MJX run"),
        row("cpu_matmul_gflops", 1, gflops, "GFLOP/s (f32 512x512 matmul, this CPU, JAX)"),
        row("actor_flops_per_agent_step", 1, flops, "FLOP (two actor forward passes)"),
        row("matmul_bound_agent_steps_per_s", 1, bound_sps, "agent steps/s at the matmul rate"),
    ]
    return rows, {"sps": sps, "bound_sps": bound_sps}


def part_train(args) -> list[dict]:
    import ebt_jax.train as train_mod

    seeds = args.train_seeds
    cfg = train_ops.paper_config(
        args.train_preset, args.train_backend, seeds, args.train_chunk_steps
    )
    dt, first = time_steady_chunk(train_mod.Trainer(cfg, log=lambda s: None))
    sps = seeds * cfg.eval_every_steps / dt
    paper_total = train_mod.preset("paper").total_steps
    est = paper_total * seeds / sps
    tag = f"preset {args.train_preset}, {args.train_backend}, {cfg.eval_every_steps}-step chunk"
    print(f"train: {seeds} seeds {sps:,.0f} env steps/s ({tag}); paper estimate {est:,.0f}s",
          flush=True)  # fmt: skip
    return [
        row("train/env_steps_per_s", seeds, sps, f"env steps/s, all seeds ({tag})"),
        row("train/chunk_seconds", seeds, dt, "s per steady chunk"),
        row("train/first_call_seconds", seeds, first, "s (compile + first chunk)"),
        row(
            f"train_paper_{seeds}seeds_seconds",
            seeds,
            est,
            f"s, ESTIMATE = {paper_total} steps x {seeds} seeds / measured steps/s ({tag})",
        ),
    ]


def part_train_ops(args) -> list[dict]:
    rows = []
    for backend in args.train_ops_backends.split(","):
        cfg = train_ops.paper_config(args.train_ops_preset, backend, args.train_ops_seeds)
        res = train_ops.count_config(cfg)
        ops = res["chunk_ops"]
        per = sum(ops.values()) / res["env_steps"]
        print(f"train_ops {backend}: {per:,.1f} ops per env step", flush=True)
        s = args.train_ops_seeds
        rows.append(
            row(f"train_ops/{backend}", s, per, f"HLO ops per env step ({args.train_ops_preset})")
        )
        rows += [
            row(f"train_ops/{backend}/{p}", s, v / res["env_steps"], "HLO ops per env step")
            for p, v in ops.items()
        ]
    return rows


@dataclasses.dataclass(frozen=True)
class RunAllConfig:
    """Every benchmark part in one run, one results file per device."""

    # comma-separated parts to skip, of PARTS
    skip: str = ""
    # timed repeats (median) of env and bt_tick
    repeats: int = 3
    # comma-separated env batch sizes
    env_batches: str = "1,1024,16384"
    # comma-separated env backends
    env_backends: str = "mjx,kinematic"
    # steps per timed env scan
    env_steps: int = 100
    # MuJoCo C steps timed
    c_steps: int = 5000
    # comma-separated tree batch sizes
    tick_batches: str = "1,1024,65536"
    # ticks per timed tree scan
    ticks: int = 100
    # first N of the paper's 5 execution goals
    goals: int = 5
    # Table I episodes per goal
    episodes_per_goal: int = 500
    # Table I episode length
    episode_length: int = 500
    # steps of the Table I env-alone timing
    env_only_steps: int = 100
    # comma-separated network widths of the executed components
    hidden: str = "300,300"
    # comma-separated backends of the Table I part
    table1_backends: str = "mjx,kinematic"
    # key of the executed episodes
    seed: int = 1
    # goals the reference runs
    ref_goals: int = 1
    # reference episodes per goal
    ref_episodes: int = 3
    # training preset of the train part
    train_preset: PresetName = "paper"
    # physics backend of the train part
    train_backend: Literal["mjx", "kinematic"] = "mjx"
    # seeds of the train part
    train_seeds: int = 4
    # env steps per timed training chunk (None: the preset's evaluation period)
    train_chunk_steps: int | None = None
    # preset of the train_ops part (the baseline tree's)
    train_ops_preset: Literal["paper", "quick", "tiny"] = "paper"
    # comma-separated backends of the train_ops part
    train_ops_backends: str = "kinematic,mjx"
    # seeds of the train_ops part
    train_ops_seeds: int = 4
    # where the results file goes (None: benchmarks/results)
    results_dir: str | None = None


def parse(argv) -> tuple[RunAllConfig, set[str]]:
    """The options and the parts skipped; SystemExit naming a bad option before anything runs."""
    args = tyro.cli(RunAllConfig, args=argv, description=__doc__)
    skip = {s for s in args.skip.split(",") if s}
    unknown = skip - set(PARTS)

    def error(message: str):
        raise SystemExit(f"run_all: {message}")

    if unknown:
        error(f"--skip: unknown parts {sorted(unknown)}; choose from {PARTS}")
    if not 1 <= args.goals <= len(PAPER_GOALS):
        error(f"--goals must be in 1..{len(PAPER_GOALS)}")
    for name in ("episodes_per_goal", "episode_length", "ref_goals", "ref_episodes", "ticks"):
        if getattr(args, name) < 1:
            error(f"--{name.replace('_', '-')} must be >= 1")
    if args.ref_goals > args.goals or args.ref_episodes > args.episodes_per_goal:
        error("the reference runs a subset of the Table I episodes: need --ref-goals <= "
              "--goals and --ref-episodes <= --episodes-per-goal")  # fmt: skip
    if "reference" not in skip and ("table1" in skip or "mjx" not in args.table1_backends):
        error("the reference part needs the table1 part on mjx (its agreement and ratio)")
    return args, skip


def main(argv=None) -> dict:
    args, skip = parse(argv)
    goals = PAPER_GOALS[: args.goals]
    hidden = tuple(_ints(args.hidden))
    rows, ratios, t_start = [], {}, time.perf_counter()
    print(f"run_all on {device_name()}", flush=True)
    if "env" not in skip:
        rows += part_env(args)
    if "bt_tick" not in skip:
        r, q = part_bt_tick(args)
        rows, ratios = rows + r, {**ratios, **q}
    table1 = {}
    if "table1" not in skip:
        r, table1 = part_table1(args, goals, hidden)
        rows += r
        if "mjx" in table1:  # the Table I workload against the physics alone, same batch
            mjx_sps = next(x["value"] for x in r if x["name"] == "table1_agent_steps_per_s")
            ratios["table1_vs_env_only"] = mjx_sps / table1["mjx"]["env_only"]
    if "reference" not in skip:
        r, ref = part_reference(args, goals, table1)
        rows += r
        mjx_sps = next(x["value"] for x in rows if x["name"] == "table1_agent_steps_per_s")
        ratios["table1_vs_reference"] = mjx_sps / ref["sps"]
        ratios["table1_vs_reference_matmul_bound"] = ref["bound_sps"] / ref["sps"]
        ratios["table1_vs_reference_env_bound"] = table1["mjx"]["env_only"] / ref["sps"]
    if "train" not in skip:
        rows += part_train(args)
    if "train_ops" not in skip:
        rows += part_train_ops(args)
    rows.append(row("run_all/wall_seconds", 1, time.perf_counter() - t_start, "s"))
    name = result_name(device_name())
    path = write_results(
        name,
        rows,
        ratios,
        extra_versions=("mujoco", "mujoco-mjx", "py_trees", "optax"),
        results_dir=args.results_dir,
        print_it=False,
    )
    print_table(rows, ratios)
    print(f"wrote {path}")
    return {"rows": rows, "ratios": ratios, "path": str(path), "args": dataclasses.asdict(args)}


if __name__ == "__main__":
    main()
