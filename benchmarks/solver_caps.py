"""The HIGL-physics solver caps (``PointMazeConfig.solver_iterations`` / ``solver_ls_iterations``):
speed and trajectory difference against MuJoCo's defaults (100 / 50), side by side in one run.

    python -m benchmarks.solver_caps [--batch 256] [--steps 300] [--caps 10,10 6,10 4,4]

Each setting runs the same ``--batch`` MJX episodes (walls="higl", proximity readings on) of
``--steps`` forward-biased random actions (|a0|, so bodies reach and press walls) in one jit
(``lax.scan`` over ``vmap(env.step)``), timed after compilation (median of ``--repeats``). The
difference is |qpos − qpos of the 100 / 50 run| over every step and episode (max and mean) and
the violation count; nearby trajectories can separate where a contact push decides a revert.
Writes benchmarks/results/solver_caps.json; ratio ``caps_<it>_<ls>_vs_default`` = speed ratio.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import tyro

from benchmarks._common import time_fn, write_results
from ebt_jax.envs import PointMaze
from ebt_jax.envs.maze import HIGL_WALLS

DEFAULT = (100, 50)


def make_rollout(env: PointMaze, batch: int, steps: int):
    """jit(key → (qpos [steps, batch, 3], violations [steps, batch]))."""
    vstep = jax.vmap(env.step)

    def rollout(key):
        k0, k1 = jax.random.split(key)
        states = jax.vmap(env.reset)(jax.random.split(k0, batch))
        acts = jax.random.uniform(k1, (steps, batch, 2), minval=-1.0, maxval=1.0)
        acts = acts.at[..., 0].set(jnp.abs(acts[..., 0]))

        def body(s, a):
            s = vstep(s, a)
            return s, (s.pipeline_state.qpos, s.metrics["safety/violations"])

        return jax.lax.scan(body, states, acts)[1]

    return jax.jit(rollout)


@dataclasses.dataclass(frozen=True)
class SolverCapsConfig:
    """Speed and trajectory difference of solver caps against MuJoCo's defaults."""

    # MJX episodes in one batch
    batch: int = 256
    # steps per episode
    steps: int = 300
    # timed repeats (median)
    repeats: int = 2
    # solver caps compared, "iterations,ls_iterations" each
    caps: tuple[str, ...] = ("10,10", "6,10", "4,4")
    # where the results file goes (None: benchmarks/results)
    results_dir: str | None = None


def main(argv: list[str] | None = None) -> None:
    a = tyro.cli(SolverCapsConfig, args=argv, description=__doc__)
    caps = [DEFAULT] + [tuple(int(v) for v in c.split(",")) for c in a.caps]
    key = jax.random.PRNGKey(0)
    rows, ratios, ref, ref_rate = [], {}, None, None
    for it, ls in caps:
        env = PointMaze(
            backend="mjx", walls=HIGL_WALLS, sensors=True, solver_iterations=it,
            solver_ls_iterations=ls,
        )  # fmt: skip
        run = make_rollout(env, a.batch, a.steps)
        qpos, viol = (np.asarray(x) for x in run(key))
        rate = a.batch * a.steps / time_fn(run, key, repeats=a.repeats, warmup=0)
        name = f"caps_{it}_{ls}"
        if ref is None:
            ref, ref_rate = (qpos, viol), rate
        diff = np.abs(qpos - ref[0])
        rows += [
            {"name": f"{name}/env_steps_per_s", "batch": a.batch, "value": rate,
             "unit": "env steps/s (MJX, higl walls)"},
            {"name": f"{name}/max_abs_dqpos", "batch": a.batch, "value": float(diff.max()),
             "unit": f"max |qpos - qpos at {DEFAULT}| over {a.steps} steps"},
            {"name": f"{name}/mean_abs_dqpos", "batch": a.batch, "value": float(diff.mean()),
             "unit": "mean |qpos difference|"},
            {"name": f"{name}/violations", "batch": a.batch, "value": float(viol.sum()),
             "unit": "violation steps (all episodes)"},
        ]  # fmt: skip
        if (it, ls) != DEFAULT:
            ratios[f"{name}_vs_default"] = rate / ref_rate
        print(f"{name}: {rate:,.0f} env steps/s, max |dq| {diff.max():.2e}", flush=True)
    write_results("solver_caps", rows, ratios, results_dir=a.results_dir)


if __name__ == "__main__":
    main()
