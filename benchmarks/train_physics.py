"""Training on MJX in HIGL's wall model against training on the kinematic twin, in one run.

    python -m benchmarks.train_physics [--preset cpu] [--agent higl_safe] [--repeats 3]

Both configs are the preset's for the agent (1 seed, 1 env) with only ``env.backend`` changed:
the twin (``kinematic``) and MJX with the preset's physics variant (``env.physics``). Each times a
steady-state chunk (:func:`benchmarks._common.time_steady_chunk`, past the planner start, the
fastest of ``--repeats`` consecutive chunks), twin first, then MJX, in the same process.
Ratio ``train_sps_mjx_vs_twin`` = MJX env-steps/s ÷ twin env-steps/s (the physics target: ≥ 0.5,
MJX within 2× of the twin's cost). Writes ``benchmarks/results/train_physics.json``.
"""

from __future__ import annotations

import dataclasses

import tyro

from benchmarks._common import row, time_steady_chunk, write_results
from ebt_jax.agents.registry import tree_agents
from ebt_jax.train import Trainer, preset


@dataclasses.dataclass(frozen=True)
class Args:
    """Steady-state training speed, MJX (the preset's physics) vs the kinematic twin."""

    # training preset (its physics variant is the one timed on MJX)
    preset: str = "cpu"
    # agent trained (default: the first the tree can execute, a safe agent with sensors)
    agent: str = tree_agents()[0]
    # env steps per timed chunk (None: the preset's eval_every_steps)
    chunk_steps: int | None = 1000
    # consecutive chunks timed per backend (the fastest counts)
    repeats: int = 3
    # where the JSON goes (default benchmarks/results)
    results_dir: str | None = None


def steady_sps(args: Args, backend: str) -> tuple[float, float, str]:
    """(env steps/s of the fastest steady chunk, first-call seconds, physics label)."""
    cfg = preset(args.preset, args.agent)
    chunk = args.chunk_steps or cfg.eval_every_steps
    cfg = dataclasses.replace(
        cfg,
        env=dataclasses.replace(cfg.env, backend=backend),
        eval_every_steps=chunk,
        total_steps=chunk * 1000,
    )
    secs, first = time_steady_chunk(Trainer(cfg, log=lambda s: None), args.repeats)
    label = cfg.env.physics if backend == "mjx" else "twin"
    return chunk / secs, first, label


def main(args: Args) -> dict:
    rows, sps = [], {}
    for backend in ("kinematic", "mjx"):
        rate, first, label = steady_sps(args, backend)
        sps[backend] = rate
        print(
            f"{backend} ({label}): {rate:,.1f} env-steps/s (first call {first:.0f} s)", flush=True
        )
        tag = f"train_physics/{args.preset}-{args.agent}/{backend}"
        rows += [
            row(f"{tag}/env_steps_per_s", 1, rate, f"env steps/s (steady chunk, {label})"),
            row(f"{tag}/first_call_seconds", 1, first, "s (compile + first chunk)"),
        ]
    ratios = {"train_sps_mjx_vs_twin": sps["mjx"] / sps["kinematic"]}
    write_results("train_physics", rows, ratios, extra_versions=("mujoco", "mujoco-mjx"),
                  results_dir=args.results_dir)  # fmt: skip
    return {"rows": rows, "ratios": ratios}


if __name__ == "__main__":
    main(tyro.cli(Args))
