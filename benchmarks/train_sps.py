"""Training throughput: env steps/s and learner updates/s vs seeds and parallel envs per seed.

Times one steady-state chunk of a preset (``--preset``, default ``paper``: HIGL's schedule, MJX
physics by default; ``--backend`` overrides the preset's backend):
``chunk_steps`` env steps per seed with all episode-end updates and one evaluation, at a point of
the schedule where the planner is on (so each manager update plans over 40 landmarks + 128 goals).
Adjacency retraining (every 50k steps) is outside the timed chunk. Results go to
``benchmarks/results/train_sps.json`` (docs/design.md#benchmarks format).

    python benchmarks/train_sps.py                                   # GPU defaults
    python benchmarks/train_sps.py --seeds 1 2 --envs 1 --chunk-steps 1000 --backend kinematic  # CPU
    python benchmarks/train_sps.py --preset cpu --agent higl_safe --seeds 1 --envs 1 \
        --name train_sps_cpu_preset                        # the cpu preset's speed
    python benchmarks/train_sps.py --seeds 8 --envs 1 --one-program-with higl_safe   # the protocol's program
"""

from __future__ import annotations

import dataclasses
import os
import sys
from typing import Literal

import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks._common import chunk_trainer, row, time_steady_chunk, write_results  # noqa: E402
from ebt_jax.agents.registry import default_agent  # noqa: E402
from ebt_jax.results.experiments import AgentName, PresetName  # noqa: E402
from ebt_jax.train import preset  # noqa: E402


def measure(
    seeds: int,
    envs: int,
    backend: str,
    chunk_steps: int,
    agent: str | tuple[str, ...],
    name: str,
    preset_name: str = "paper",
) -> list[dict]:
    """Rows of one program: ``agent``'s ``seeds`` runs, or (a tuple) each agent's ``seeds`` runs
    trained as one program; env steps and updates count every run's."""
    agents = (agent,) if isinstance(agent, str) else tuple(agent)
    trainer = chunk_trainer(preset_name, agents, seeds, envs, backend, chunk_steps)
    cfg, runs = trainer.cfg, trainer.runs * seeds
    dt, compile_s = time_steady_chunk(trainer)
    ep = cfg.chunk_episodes
    n_low = round(cfg.low_updates_per_step * cfg.steps_per_episode) * ep
    n_high = -(-cfg.steps_per_episode // cfg.agent.k) * ep
    tag = f"{name}/envs{envs}"
    print(f"runs {runs:3d} envs {envs:3d}: {runs * chunk_steps / dt:10.0f} env-steps/s  "
          f"{runs * (n_low + n_high) / dt:10.0f} updates/s  (chunk {dt:.2f}s, first call {compile_s:.1f}s)", flush=True)  # fmt: skip
    return [
        row(f"{tag}/env_steps_per_s", seeds, runs * chunk_steps / dt, "env steps/s (all runs)"),
        row(
            f"{tag}/updates_per_s",
            seeds,
            runs * (n_low + n_high) / dt,
            "TD3 updates/s (both levels, all runs)",
        ),
        row(f"{tag}/chunk_seconds", seeds, dt, f"s per {chunk_steps}-step chunk"),
        row(f"{tag}/first_call_seconds", seeds, compile_s, "s (compile + first chunk)"),
    ]


@dataclasses.dataclass(frozen=True)
class TrainSpsConfig:
    """Training throughput of one preset and agent over seeds x parallel envs."""

    # seed counts (vmapped in one program each)
    seeds: tuple[int, ...] = (1, 4, 16, 64)
    # parallel envs per seed
    envs: tuple[int, ...] = (1, 10)
    # physics backend (None: the preset's)
    backend: Literal["mjx", "kinematic"] | None = None
    # env steps per seed of the timed chunk
    chunk_steps: int = 5000
    # the agent trained (default: the registry's default agent)
    agent: AgentName = default_agent()
    # further agents trained in one program with ``agent``, each with the same seeds
    # (ebt_jax.train.joint; the protocol's program: --agent higl --one-program-with higl_safe)
    one_program_with: tuple[AgentName, ...] = ()
    # the training preset
    preset: PresetName = "paper"
    # results file benchmarks/results/NAME.json
    name: str = "train_sps"
    # where the results file goes (None: benchmarks/results)
    results_dir: str | None = None


def main(argv=None) -> None:
    args = tyro.cli(TrainSpsConfig, args=argv, description=__doc__)
    backend = args.backend or preset(args.preset, args.agent).env.backend
    agents = (args.agent, *args.one_program_with)
    tag = f"train_{'+'.join(agents)}_{backend}"
    if args.preset != TrainSpsConfig.preset:
        tag = f"train_{'+'.join(agents)}_{args.preset}_{backend}"
    rows = []
    for envs in args.envs:
        for seeds in args.seeds:
            rows += measure(
                seeds,
                envs,
                backend,
                args.chunk_steps,
                agents,
                tag,
                args.preset,
            )
    write_results(
        args.name,
        rows,
        {},
        extra_versions=("mujoco", "mujoco-mjx", "optax"),
        results_dir=args.results_dir,
    )


if __name__ == "__main__":
    main()
