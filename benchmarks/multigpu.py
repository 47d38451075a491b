"""Scaling of the seed-sharded sweep over devices: the same ``Trainer`` code on 1, 2, 4, ... GPUs.

For each device count G (up to every visible device) a sweep of ``seeds_per_device × G`` seeds of
the chosen preset is sharded over the first G devices and one steady-state chunk (past the
planner start, so every manager update plans) is timed after a first, compiling call. Weak
scaling: the one-device run carries ``seeds_per_device`` seeds, and

    scaling_efficiency_{G}gpu = throughput(G devices) / (G × throughput(1 device))

with throughput in seed·env-steps/s. Results go to ``benchmarks/results/multigpu.json`` (docs/design.md#benchmarks).

    python -m benchmarks.multigpu                          # every visible GPU, paper preset
    XLA_FLAGS=--xla_force_host_platform_device_count=4 JAX_PLATFORMS=cpu \\
        python -m benchmarks.multigpu --preset tiny --seeds-per-device 2 --chunk-steps 100  # CPU check
"""

from __future__ import annotations

import dataclasses
import os
import sys
from typing import Literal

import jax
import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks._common import (  # noqa: E402
    device_name,
    print_table,
    row,
    time_steady_chunk,
    write_results,
)
from ebt_jax.agents.registry import default_agent  # noqa: E402
from ebt_jax.results.experiments import AgentName, PresetName  # noqa: E402
from ebt_jax.train import Trainer, preset  # noqa: E402


def device_counts(available: int, requested: list[int] | None) -> list[int]:
    """1, 2, 4, ... up to ``available`` (and ``available`` itself), or the requested counts."""
    if requested:
        bad = [g for g in requested if g < 1 or g > available]
        if bad:
            raise ValueError(f"device counts {bad} are not in 1..{available} (visible devices)")
        return sorted(set(requested) | {1})
    counts, g = [], 1
    while g <= available:
        counts.append(g)
        g *= 2
    if counts[-1] != available:
        counts.append(available)
    return counts


def measure(agent: str, preset_name: str, seeds: int, devices, chunk_steps: int | None, backend):
    over = dict(num_seeds=seeds)
    cfg = preset(preset_name, agent, **over)
    if chunk_steps is not None:
        cfg = dataclasses.replace(cfg, eval_every_steps=chunk_steps, total_steps=chunk_steps * 1000)
    if backend is not None:
        cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, backend=backend))
    t = Trainer(cfg, log=lambda s: None, devices=devices)
    if t.devices_used != len(devices):
        raise ValueError(f"{seeds} seeds do not shard evenly over {len(devices)} devices")
    dt, first = time_steady_chunk(t)
    return cfg.eval_every_steps * seeds / dt, dt, first


@dataclasses.dataclass(frozen=True)
class MultiGpuConfig:
    """Weak scaling of the seed-sharded sweep over devices."""

    # agents measured (default: the registry's default agent)
    agents: tuple[AgentName, ...] = (default_agent(),)
    # the training preset
    preset: PresetName = "paper"
    # seeds per device
    seeds_per_device: int = 8
    # device counts to run (None: 1, 2, 4, ... up to every visible device)
    devices: tuple[int, ...] | None = None
    # env steps per timed chunk (None: the preset's evaluation interval)
    chunk_steps: int | None = None
    # physics backend (None: the preset's)
    backend: Literal["mjx", "kinematic"] | None = None


def main(argv=None) -> None:
    args = tyro.cli(MultiGpuConfig, args=argv, description=__doc__)
    all_devices = jax.devices()
    counts = device_counts(len(all_devices), list(args.devices) if args.devices else None)
    print(f"{len(all_devices)} x {device_name()}; device counts {counts}", flush=True)
    rows, ratios = [], {}
    for agent in args.agents:
        thr = {}
        for g in counts:
            seeds = args.seeds_per_device * g
            sps, dt, first = measure(
                agent, args.preset, seeds, all_devices[:g], args.chunk_steps, args.backend
            )
            thr[g] = sps
            print(f"{agent}: {g} devices, {seeds} seeds: {sps:10.0f} seed-env-steps/s "
                  f"(chunk {dt:.2f}s, first call {first:.1f}s)", flush=True)  # fmt: skip
            tag = f"{agent}_{args.preset}/devices{g}"
            rows += [
                row(f"{tag}/seed_env_steps_per_s", seeds, sps, "seed-env-steps/s"),
                row(f"{tag}/chunk_seconds", seeds, dt, "s per chunk"),
                row(f"{tag}/first_call_seconds", seeds, first, "s (compile + first chunk)"),
            ]
        suffix = "" if agent == default_agent() else f"_{agent}"
        for g in counts[1:]:
            ratios[f"scaling_efficiency_{g}gpu{suffix}"] = thr[g] / (g * thr[1])
    print_table(rows, ratios)
    write_results("multigpu", rows, ratios)


if __name__ == "__main__":
    main()
