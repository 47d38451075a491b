"""Point Maze environment steps/s (docs/design.md#benchmarks): MJX and the kinematic twin by batch, MuJoCo C.

    python -m benchmarks.env_sps [--batches 1,1024,16384] [--steps 200] [--c-steps 20000]

Each batch runs ``--steps`` control steps of random actions in one jit: ``lax.scan`` over
``vmap(env.step)`` (actions drawn inside the scan), timed after compilation (median of
``--repeats``). Every step includes the 8 proximity rays, clearance and metrics. ``mujoco_c`` is
the same control law on the same generated model stepped by ``mujoco.mj_step`` from Python, one
env, single thread, with the rangefinder readings (``reference.CPointMaze``). Ratios
``mjx_vs_mujoco_c`` and ``kinematic_vs_mujoco_c`` = best batch rate / C rate, same run.
Batches that run out of memory are reported and skipped. Writes benchmarks/results/env_sps.json.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
import tyro

from benchmarks._common import device_name, time_fn, write_results
from ebt_jax.envs import PointMaze
from ebt_jax.envs.reference import CPointMaze

CPU_BATCHES = "1,1024,16384"
ACCEL_BATCHES = "1,1024,16384,65536,262144"


def make_run(env: PointMaze, steps: int, zero_actions: bool = False):
    """jit((states [B], key) → states): ``steps`` random-action steps under lax.scan
    (``zero_actions``: every action 0, the agents stand still: the least physics per step)."""
    vstep = jax.vmap(env.step)

    def run(states, key):
        def body(carry, _):
            s, k = carry
            k, ka = jax.random.split(k)
            shape = s.obs.shape[:-1] + (2,)
            if zero_actions:
                a = jnp.zeros(shape, jnp.float32)
            else:
                a = jax.random.uniform(ka, shape, minval=-1.0, maxval=1.0)
            return (vstep(s, a), k), None

        (s, _), _ = jax.lax.scan(body, (states, key), None, length=steps)
        return s

    return jax.jit(run)


def env_rate(
    env: PointMaze, batch: int, steps: int, repeats: int, zero_actions: bool = False
) -> float:
    """Env steps/s of ``env`` at ``batch`` parallel envs (random actions, or zero ones)."""
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    states = jax.jit(jax.vmap(env.reset))(keys)
    run = make_run(env, steps, zero_actions)
    seconds = time_fn(run, states, jax.random.PRNGKey(1), repeats=repeats, warmup=1)
    return batch * steps / seconds


def mujoco_c_rate(env: PointMaze, n: int) -> float:
    """Single-thread MuJoCo C steps/s (Python loop, same control law and readings)."""
    c = CPointMaze(env)
    c.set_pose([0.0, 0.0, 0.0])
    acts = np.random.default_rng(0).uniform(-1, 1, (n, 2))
    for a in acts[:100]:  # warm up
        c.step(a)
        c.readings()
    start = time.perf_counter()
    for a in acts:
        c.step(a)
        c.readings()
    return n / (time.perf_counter() - start)


def _is_oom(err: Exception) -> bool:
    text = str(err).lower()
    return "resource_exhausted" in text or "out of memory" in text or "oom" in text


@dataclasses.dataclass(frozen=True)
class EnvSpsConfig:
    """Env steps per second of both backends over batch sizes, and MuJoCo C's."""

    # comma-separated batch sizes (None: the device's, CPU_BATCHES or ACCEL_BATCHES)
    batches: str | None = None
    # steps per timed rollout (None: 100 on CPU, 500 on an accelerator)
    steps: int | None = None
    # MuJoCo C steps timed
    c_steps: int = 20000
    # timed repeats (best)
    repeats: int = 3
    # comma-separated backends measured
    backends: str = "mjx,kinematic"
    # maze layout
    layout: str = "u_maze"
    # where the results file goes (None: benchmarks/results)
    results_dir: str | None = None


def main(argv=None) -> dict:
    args = tyro.cli(EnvSpsConfig, args=argv, description=__doc__)
    on_cpu = jax.devices()[0].platform == "cpu"
    batches = [
        int(b) for b in (args.batches or (CPU_BATCHES if on_cpu else ACCEL_BATCHES)).split(",") if b
    ]
    steps = args.steps if args.steps is not None else (100 if on_cpu else 500)
    args = dataclasses.replace(args, steps=steps)
    backends = [b for b in args.backends.split(",") if b]
    if not batches or min(batches) < 1 or args.steps < 1:
        raise SystemExit("--batches must be positive ints and --steps ≥ 1")

    rows, best = [], {}
    for backend in backends:
        env = PointMaze(layout=args.layout, backend=backend, sensors=True)
        for b in batches:
            try:
                rate = env_rate(env, b, args.steps, args.repeats)
            except Exception as err:  # noqa: BLE001 - only memory exhaustion is tolerated
                if not _is_oom(err):
                    raise
                print(f"{backend} batch {b}: out of memory, skipped")
                continue
            print(f"{backend:9s} batch {b:7d}: {rate:,.0f} env steps/s", flush=True)
            rows.append({"name": backend, "batch": b, "value": rate, "unit": "env_steps/s"})
            best[backend] = max(best.get(backend, 0.0), rate)
    c_env = PointMaze(layout=args.layout, backend="kinematic", sensors=True)
    c_rate = mujoco_c_rate(c_env, args.c_steps)
    print(f"mujoco_c  batch       1: {c_rate:,.0f} env steps/s")
    rows.append({"name": "mujoco_c", "batch": 1, "value": c_rate, "unit": "env_steps/s"})
    ratios = {f"{k}_vs_mujoco_c": v / c_rate for k, v in best.items()}
    write_results(
        "env_sps",
        rows,
        ratios,
        extra_versions=("mujoco", "mujoco-mjx"),
        results_dir=args.results_dir,
    )
    print(f"device: {device_name()}")
    return {"rows": rows, "ratios": ratios}


if __name__ == "__main__":
    main()
