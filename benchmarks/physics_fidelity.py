"""Physics fidelity and cost of the HIGL wall model's variants against MuJoCo C on HIGL's model.

    python -m benchmarks.physics_fidelity [--push-steps 10000] [--policy-steps 10000]

Reference: MuJoCo C (``mujoco.mj_step``, float64) on the ``"exact"`` variant of
``ebt_jax.envs.maze.PHYSICS`` (HIGL's ``point.xml`` + ``maze_env.py`` as they are: a box per wall
cell, the floor at z = 0, RK4, MuJoCo's default Newton solver) stepped by HIGL's control law
(``ebt_jax.envs.reference.CPointMaze``: qpos set to the target keeping qvel, one step, the centre
reverted out of walls). Two workloads, each at least the asked number of steps:

- **wall pushing**: episodes from random free starts (clearance ≥ 0.6), forward-biased actions
  (a0 = |N(0.8, 0.4)| clipped to 1, a1 ~ N(0, 0.3)): the point runs into walls and presses on;
- **trained policies**: the shipped HIGL and HIGL Safe agents (numpy twins of their networks,
  ``benchmarks.reference_pytrees.NumpyComponents``) executed as HIGL evaluates (subgoal towards
  the goal every k steps) towards the paper's five goals, C physics throughout.

Every recorded C step (pre-step qpos, qvel, the action; post-step qpos, qvel) is replayed by each
variant from the same pre-step state in one batched call of the env's own ``step`` (MJX in float32;
the kinematic twin as the variant ``twin``), and compared with C's post-step state:
``xy_err_{p50,p99,max}`` (|xy − xy_C|), ``heading_err_{p50,p99}``, ``revert_rate`` (the variant's;
``revert_rate_c`` is C's), ``near_wall_speed_ratio`` (mean |v_xy| over steps that start within 1.1
of a wall, variant / C; ``near_wall_speed_p90_ratio`` for the 90th percentile) and
``violation_agreement`` (fraction of steps whose post-step safety violation, ``PointMaze.violation``,
equals C's). ``exact`` replayed in C itself (``c_exact_replay``) shows the reference's own
reproducibility: MuJoCo warm-starts its solver from the previous step, and the floor contact at
distance 0 is on or off depending on the rounding of the heading's rotation.

Cost: ``ops_per_step``: top-level ops of the optimised ``jit(vmap(env.step))`` at batch 4
(``benchmarks.train_ops.Counter``; the solver's data-dependent loop counted at its cap and, as
``ops_per_step_measured``, at the trip count measured as the largest iteration count of the
batch in each replayed step); ``steps_per_s`` of that call at batch 1,024 on this device.

``"chosen"``: the cheapest variant (by ``ops_per_step_measured``) meeting every threshold on
both workloads: ``xy_err_p50 ≤ 1e-3``, ``xy_err_p99 ≤ 0.05``, ``near_wall_speed_ratio`` in
[0.75, 1.25], ``violation_agreement ≥ 0.995``; it must be the ``paper`` preset's
(``PointMazeConfig.physics``, checked by the tests). Writes
``benchmarks/results/physics_fidelity.json``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import tyro

from benchmarks._common import row, write_results
from ebt_jax.agents.registry import executor_of, shipped_agents
from ebt_jax.envs import PointMaze
from ebt_jax.envs.maze import HIGL_WALLS, PHYSICS
from ebt_jax.envs.reference import CPointMaze

THRESHOLDS = {
    "xy_err_p50": ("<=", 1e-3),
    "xy_err_p99": ("<=", 0.05),
    "near_wall_speed_ratio": ("in", (0.75, 1.25)),
    "violation_agreement": (">=", 0.995),
}
# distance from a wall within which a step counts as near-wall (paper: 1.1, the arrow's reach)
NEAR_WALL = 1.1
PAPER_GOALS = ((-1.0, 7.0), (0.0, 8.0), (3.0, 6.5), (9.5, 9.5), (8.0, 4.0))


@dataclasses.dataclass(frozen=True)
class Args:
    """Fidelity and cost of the HIGL-wall physics variants against MuJoCo C on HIGL's model."""

    # recorded C steps of the wall-pushing workload (at least)
    push_steps: int = 10_000
    # recorded C steps of the trained-policy workload (at least)
    policy_steps: int = 10_000
    # episode length of both workloads
    episode_length: int = 500
    # variants of envs.maze.PHYSICS to score (plus the kinematic twin); "exact" itself is
    # scored in MuJoCo C (c_exact_replay)
    variants: tuple[str, ...] = ("merged", "newton1", "euler_newton1", "rk4_shared_contacts")
    # shipped agents whose policies drive the second workload
    policy_agents: tuple[str, ...] = tuple(
        a for a in shipped_agents() if executor_of(a) == "policy"
    )
    # batch of the speed measurement
    speed_batch: int = 1024
    # seed of the workloads
    seed: int = 0
    # where the JSON goes (default benchmarks/results)
    results_dir: str | None = None


# ----- recording C steps --------------------------------------------------------------------------
@dataclasses.dataclass
class Steps:
    """Recorded C steps: pre qpos/qvel [N, 3], action [N, 2], post qpos/qvel [N, 3], goal [N, 2]."""

    qpos: np.ndarray
    qvel: np.ndarray
    action: np.ndarray
    next_qpos: np.ndarray
    next_qvel: np.ndarray
    goal: np.ndarray

    @classmethod
    def stack(cls, rows: list[tuple]) -> Steps:
        cols = [np.asarray(c, np.float64) for c in zip(*rows, strict=True)]
        return cls(*cols)


def _record(sim: CPointMaze, action, goal, out: list) -> None:
    d = sim.data
    q, v = d.qpos.copy(), d.qvel.copy()
    sim.step(action)
    out.append((q, v, np.asarray(action, np.float64), d.qpos.copy(), d.qvel.copy(), goal))


def free_start(env: PointMaze, rng: np.random.Generator, clearance: float = 0.6) -> np.ndarray:
    """A uniform start in the maze's bounds whose centre keeps ``clearance`` from walls."""
    (x0, y0), (x1, y1) = env.maze.bounds
    while True:
        p = rng.uniform((x0, y0), (x1, y1))
        if float(env.clearance(jnp.asarray(p, jnp.float32))) >= clearance:
            return p


def wall_pushing(env: PointMaze, steps: int, length: int, seed: int) -> Steps:
    """C steps of forward-biased episodes from random free starts (HIGL's initial qvel)."""
    sim, rng, out = CPointMaze(env), np.random.default_rng(seed), []
    while len(out) < steps:
        xy = free_start(env, rng)
        sim.set_pose([*xy, rng.uniform(-np.pi, np.pi)], 0.1 * rng.normal(size=3))
        for _ in range(length):
            a = [min(abs(rng.normal(0.8, 0.4)), 1.0), rng.normal(0.0, 0.3)]
            _record(sim, a, np.zeros(2), out)
    return Steps.stack(out)


def policy_rollouts(env: PointMaze, agents, steps: int, length: int, seed: int) -> Steps:
    """C steps of shipped agents executed as HIGL evaluates, towards the paper's five goals."""
    from benchmarks.reference_pytrees import NumpyComponents
    from ebt_jax.agents.ebt.evaluate import seed_components
    from ebt_jax.runs import load_shipped_run

    rng, out, per_agent = np.random.default_rng(seed), [], -(-steps // len(agents))
    for name in agents:
        run = load_shipped_run(name)
        comp = seed_components(run.trainer, run.state, 0, jax.random.PRNGKey(seed))
        agent_env = run.trainer.env
        nc = NumpyComponents.from_components(comp, agent_env)
        cfg = agent_env.config
        sim = CPointMaze(env)
        start = len(out)
        while len(out) - start < per_agent:
            for goal in PAPER_GOALS:
                g = np.asarray(goal, np.float64)
                j = cfg.start_jitter
                sim.set_pose(
                    [*(env.start + rng.uniform(-j, j, 2)), rng.uniform(-j, j)],
                    0.1 * rng.normal(size=3),
                )
                prev, sg = sim.data.qpos.copy(), np.zeros(2)
                for t in range(length):
                    q, v = sim.data.qpos.copy(), sim.data.qvel.copy()
                    disp = (q - prev) / cfg.dt
                    disp[2] = np.arctan2(np.sin(q[2] - prev[2]), np.cos(q[2] - prev[2])) / cfg.dt
                    vel = {"qvel": v, "displacement": disp, "zero": np.zeros(3)}[cfg.obs_velocity]
                    parts = [q, vel, [0.001 * t]] + ([sim.readings()] if cfg.sensors else [])
                    obs = np.concatenate(parts).astype(np.float32)[None]
                    if t % nc.k == 0:
                        sg = nc.subgoal(obs, g[None].astype(np.float32))[0]
                    a = nc.low_action(obs, sg[None].astype(np.float32))[0]
                    _record(sim, a, g, out)
                    prev = q
                    sg = q[:2] + sg - sim.data.qpos[:2]
                    if np.linalg.norm(sim.data.qpos[:2] - g) < cfg.success_radius:
                        break
    return Steps.stack(out)


# ----- replaying them -----------------------------------------------------------------------------
def replay_variant(env: PointMaze, s: Steps, batch: int = 2048) -> dict[str, np.ndarray]:
    """Each recorded step re-run by ``env.step`` from the same pre-step state (batched)."""

    def one(q, v, g, a):
        st = env.reset_to(q, g, qvel=v)
        nxt = env.step(st, a)
        return nxt.pipeline_state.qpos, nxt.pipeline_state.qvel, env.violation(nxt)

    fn = jax.jit(jax.vmap(one))
    n = len(s.qpos)
    outs = []
    for i in range(0, n, batch):
        sl = slice(i, min(i + batch, n))
        pad = batch - (sl.stop - sl.start)
        arrs = [np.pad(x[sl], ((0, pad), (0, 0)), mode="edge") for x in (s.qpos, s.qvel, s.goal)]
        acts = np.pad(s.action[sl], ((0, pad), (0, 0)), mode="edge")
        res = fn(*[jnp.asarray(x, jnp.float32) for x in arrs], jnp.asarray(acts, jnp.float32))
        outs.append([np.asarray(r)[: sl.stop - sl.start] for r in res])
    qpos, qvel, viol = (np.concatenate(c) for c in zip(*outs, strict=True))
    return {"qpos": qpos, "qvel": qvel, "violation": viol}


def replay_c(env: PointMaze, s: Steps) -> dict[str, np.ndarray]:
    """Each recorded step re-run by MuJoCo C from a fresh data at the same pre-step state."""
    sim = CPointMaze(env)
    qpos, qvel = [], []
    for q, v, a in zip(s.qpos, s.qvel, s.action, strict=True):
        mujoco.mj_resetData(sim.model, sim.data)
        sim.set_pose(q, v)
        sim.step(a)
        qpos.append(sim.data.qpos.copy())
        qvel.append(sim.data.qvel.copy())
    qpos, qvel = np.asarray(qpos), np.asarray(qvel)
    return {"qpos": qpos, "qvel": qvel, "violation": _violations(env, qpos)}


def _violations(env: PointMaze, qpos: np.ndarray) -> np.ndarray:
    xy = jnp.asarray(qpos[:, :2], jnp.float32)
    return np.asarray(jax.vmap(env._violation_at)(xy))


def _reverted(env: PointMaze, s: Steps, qpos: np.ndarray) -> np.ndarray:
    """Steps whose target centre fell in a wall (the xy put back to the pre-step xy)."""
    th = s.qpos[:, 2] + env.config.rot_scale * np.clip(s.action[:, 1], -1, 1)
    a0 = np.clip(s.action[:, 0], -1, 1)
    tgt = s.qpos[:, :2] + env.config.move_scale * a0[:, None] * np.stack(
        [np.cos(th), np.sin(th)], -1
    )
    # float32 variants put back the float32 rounding of the pre-step xy
    moved = np.linalg.norm(qpos[:, :2] - s.qpos[:, :2], axis=-1) > 1e-5
    in_wall = np.asarray(jax.vmap(env.maze.in_wall)(jnp.asarray(tgt, jnp.float32)))
    return in_wall & ~moved


def scores(env: PointMaze, s: Steps, out: dict[str, np.ndarray]) -> dict[str, float]:
    """The fidelity metrics of one variant's replay against C's recorded post-step states."""
    xy = np.linalg.norm(out["qpos"][:, :2] - s.next_qpos[:, :2], axis=-1)
    head = np.abs(out["qpos"][:, 2] - s.next_qpos[:, 2])
    near = np.asarray(jax.vmap(env.clearance)(jnp.asarray(s.qpos[:, :2], jnp.float32))) < NEAR_WALL
    v_var = np.linalg.norm(out["qvel"][near, :2], axis=-1)
    v_c = np.linalg.norm(s.next_qvel[near, :2], axis=-1)
    viol_c = _violations(env, s.next_qpos)

    def ratio(a, b):
        return float(a / b) if b > 0 else float("nan")

    return {
        "xy_err_p50": float(np.percentile(xy, 50)),
        "xy_err_p99": float(np.percentile(xy, 99)),
        "xy_err_max": float(xy.max()),
        "heading_err_p50": float(np.percentile(head, 50)),
        "heading_err_p99": float(np.percentile(head, 99)),
        "revert_rate": float(_reverted(env, s, out["qpos"]).mean()),
        "revert_rate_c": float(_reverted(env, s, s.next_qpos).mean()),
        "near_wall_steps": int(near.sum()),
        "near_wall_speed_ratio": ratio(v_var.mean(), v_c.mean()),
        "near_wall_speed_p90_ratio": ratio(np.percentile(v_var, 90), np.percentile(v_c, 90)),
        "violation_agreement": float(np.mean(out["violation"] == viol_c)),
        "violation_rate_c": float(viol_c.mean()),
    }


def passes(metrics: dict[str, float]) -> dict[str, bool]:
    """Each threshold of :data:`THRESHOLDS` met by ``metrics``."""
    out = {}
    for key, (op, bound) in THRESHOLDS.items():
        v = metrics[key]
        if op == "<=":
            out[key] = bool(v <= bound)
        elif op == ">=":
            out[key] = bool(v >= bound)
        else:
            out[key] = bool(bound[0] <= v <= bound[1])
    return out


# ----- cost ---------------------------------------------------------------------------------------
def step_fn(env: PointMaze):
    """jit(vmap(env.step)) from (qpos, qvel, goal, action) batches: the counted and timed call."""

    def one(q, v, g, a):
        return env.step(env.reset_to(q, g, qvel=v), a).pipeline_state

    return jax.jit(jax.vmap(one))


def ops_per_step(env: PointMaze, trips: int | None = None) -> float:
    """Top-level ops of the optimised batched step (batch 4); the solver loop at ``trips``
    (default its cap)."""
    from benchmarks.train_ops import Counter, loop_bounds

    f = step_fn(env)
    spec = jax.ShapeDtypeStruct
    args = [spec((4, n), jnp.float32) for n in (3, 3, 2, 2)]
    text = f.lower(*args).compile().as_text()
    bounds = loop_bounds(env)
    if trips is not None:
        bounds = {k: trips for k in bounds}
    return float(sum(Counter(text, {}, bounds).count().values()))


def ops_at_trips(env: PointMaze, trips: float) -> float:
    """:func:`ops_per_step` with the solver loop at a fractional mean trip count (linear between
    the counts at the two whole trip counts around it)."""
    lo = max(1, int(np.floor(trips)))
    n_lo, n_hi = ops_per_step(env, lo), ops_per_step(env, lo + 1)
    return n_lo + (trips - lo) * (n_hi - n_lo)


@contextlib.contextmanager
def solver_iterations(sink: list):
    """While the block traces, every MJX constraint solve reports its Newton iteration count
    (one value per world) to ``sink`` when it runs (a ``jax.debug.callback`` on the loop's
    result; the solver's own ``Data`` does not keep the count)."""
    orig = jax.lax.while_loop

    def while_loop(cond, body, init):
        out = orig(cond, body, init)
        if hasattr(out, "solver_niter"):
            jax.debug.callback(lambda n: sink.append(np.asarray(n)), out.solver_niter)
        return out

    jax.lax.while_loop = while_loop
    try:
        yield
    finally:
        jax.lax.while_loop = orig


def solver_trips(env: PointMaze, s: Steps, batch: int = 4, samples: int = 500) -> float:
    """Mean trip count of the batched solver loop: over ``samples`` random batches of ``batch``
    replayed steps and every solve of a step (RK4: 4), the largest iteration count in the batch
    (a vmapped while loop runs until its slowest world stops). 0 when the solver is not a loop."""
    solver = PHYSICS[env.config.physics].solver
    if env.backend != "mjx" or solver != "mjx" or env.mj_model.opt.iterations <= 1:
        return 0.0
    sink: list = []
    with solver_iterations(sink):
        fn = step_fn(env)
        rng = np.random.default_rng(0)
        trips = []
        for _ in range(samples):
            idx = rng.choice(len(s.qpos), batch, replace=False)
            arr = [jnp.asarray(x[idx], jnp.float32) for x in (s.qpos, s.qvel, s.goal, s.action)]
            sink.clear()
            jax.block_until_ready(fn(*arr))
            jax.effects_barrier()
            per_solve = [np.max(n) for n in sink]
            trips.extend(per_solve)
    return float(np.mean(trips))


def steps_per_s(env: PointMaze, batch: int) -> float:
    """Batched env steps per second of :func:`step_fn` at ``batch`` (after compiling)."""
    f = step_fn(env)
    rng = np.random.default_rng(1)
    q = np.stack([free_start(env, rng) for _ in range(8)])
    q = np.tile(q, (batch // 8 + 1, 1))[:batch]
    args = [
        jnp.asarray(np.concatenate([q, np.zeros((batch, 1))], -1), jnp.float32),
        jnp.zeros((batch, 3)),
        jnp.zeros((batch, 2)),
        jnp.tile(jnp.array([[1.0, 0.1]]), (batch, 1)),
    ]
    jax.block_until_ready(f(*args))
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        jax.block_until_ready(f(*args))
        best = min(best, time.perf_counter() - t)
    return batch / best


def make_env(variant: str) -> PointMaze:
    """The env of one variant (``"twin"``: the kinematic twin), HIGL's obs, sensors off."""
    if variant == "twin":
        return PointMaze(backend="kinematic", walls=HIGL_WALLS)
    return PointMaze(backend="mjx", walls=HIGL_WALLS, physics=variant)


def main(args: Args) -> dict:
    for v in args.variants:
        if v not in PHYSICS:
            raise SystemExit(f"--variants: unknown variant {v!r}; choose from {tuple(PHYSICS)}")
    if args.push_steps < 1 or args.policy_steps < 1 or args.episode_length < 1:
        raise SystemExit("--push-steps, --policy-steps and --episode-length must be >= 1")
    ref_env = make_env("exact")
    t0 = time.perf_counter()
    workloads = {
        "wall_pushing": wall_pushing(ref_env, args.push_steps, args.episode_length, args.seed),
        "policy": policy_rollouts(
            ref_env, args.policy_agents, args.policy_steps, args.episode_length, args.seed
        ),
    }
    print(
        f"recorded C steps: { {k: len(s.qpos) for k, s in workloads.items()} } "
        f"({time.perf_counter() - t0:.0f} s)",
        flush=True,
    )
    report: dict[str, Any] = {"variants": {}, "thresholds": THRESHOLDS}
    report["workloads"] = {k: {"steps": len(s.qpos)} for k, s in workloads.items()}
    report["c_exact_replay"] = {
        k: scores(ref_env, s, replay_c(ref_env, s)) for k, s in workloads.items()
    }
    rows = []
    for variant in (*args.variants, "twin"):
        env = make_env(variant)
        t = time.perf_counter()
        entry: dict[str, Any] = {"workloads": {}}
        for name, s in workloads.items():
            m = scores(env, s, replay_variant(env, s))
            m["passes"] = passes(m)
            entry["workloads"][name] = m
        trips = (
            max(solver_trips(env, s) for s in workloads.values()) if env.backend == "mjx" else 0.0
        )
        entry["ops_per_step"] = ops_per_step(env)
        entry["solver_trips_measured"] = trips
        entry["ops_per_step_measured"] = (
            ops_at_trips(env, trips) if trips else entry["ops_per_step"]
        )
        entry["steps_per_s"] = steps_per_s(env, args.speed_batch)
        entry["passes_all"] = all(all(w["passes"].values()) for w in entry["workloads"].values())
        if variant != "twin":
            entry["model"] = dataclasses.asdict(PHYSICS[variant])
        report["variants"][variant] = entry
        for name, m in entry["workloads"].items():
            for key in ("xy_err_p50", "xy_err_p99", "near_wall_speed_ratio", "violation_agreement"):
                rows.append(
                    row(
                        f"physics/{variant}/{name}/{key}",
                        1,
                        m[key],
                        "ratio" if "ratio" in key or "agreement" in key else "world units",
                    )
                )
        rows.append(
            row(
                f"physics/{variant}/ops_per_step",
                4,
                entry["ops_per_step_measured"],
                "ops per env step",
            )
        )
        rows.append(
            row(
                f"physics/{variant}/steps_per_s",
                args.speed_batch,
                entry["steps_per_s"],
                "env steps/s",
            )
        )
        print(
            f"{variant}: passes {entry['passes_all']}, ops {entry['ops_per_step_measured']:.0f} "
            f"({time.perf_counter() - t:.0f} s)",
            flush=True,
        )
    candidates = [v for v in args.variants if report["variants"][v]["passes_all"]]
    chosen = min(
        candidates, key=lambda v: report["variants"][v]["ops_per_step_measured"], default=None
    )
    report["chosen"] = chosen
    ratios = {}
    for base in ("exact", "merged"):
        if chosen is not None and base in report["variants"]:
            ratios[f"chosen_ops_vs_{base}"] = (
                report["variants"][chosen]["ops_per_step_measured"]
                / report["variants"][base]["ops_per_step_measured"]
            )
            ratios[f"chosen_speed_vs_{base}"] = (
                report["variants"][chosen]["steps_per_s"] / report["variants"][base]["steps_per_s"]
            )
    print(f"chosen: {chosen}")
    write_results(
        "physics_fidelity",
        rows,
        ratios,
        extra_versions=("mujoco", "mujoco-mjx"),
        results_dir=args.results_dir,
        extra=report,
    )
    return report


if __name__ == "__main__":
    main(tyro.cli(Args))
