"""Make a shipped agent from a trained run: ``python -m ebt_jax.shipped.make --run RUN_DIR --agent NAME``.

Reads the newest complete checkpoint of ``RUN_DIR`` (an ``ebt-jax train`` run) and writes
``ebt_jax/shipped/<NAME>.npz`` (format: :mod:`ebt_jax.shipped`). A run of any agent whose
checkpoints the row of NAME executes is accepted (``ebt_jax.agents.registry.row_checkpoints``).
"""

from __future__ import annotations

import dataclasses
import os
from typing import Literal

import tyro

from ebt_jax import shipped
from ebt_jax.agents.registry import shipped_agents
from ebt_jax.runs import load_run


@dataclasses.dataclass(frozen=True)
class MakeConfig:
    """Write a shipped agent file from a real run directory."""

    # the trained run directory (config.json, checkpoints/)
    run: str
    # the shipped name (ebt_jax.agents.registry.shipped_agents(); a row may ship a checkpoint
    # of another agent it executes, e.g. the EBT row a HIGL Safe run)
    agent: Literal[shipped_agents()]
    # where the file goes (None: inside the installed package, ebt_jax/shipped/)
    out_dir: str | None = None
    # sweep indices of the seeds to ship (None: all of the run's seeds)
    seeds: tuple[int, ...] | None = None
    # replay observations kept for the execution tree's landmark graph (per seed)
    replay_sample: int = 2000
    # float16 is used for a float array when max abs error <= rtol * max |x|
    rtol: float = 1e-3


def make(cfg: MakeConfig) -> str:
    """Write the shipped file; returns its path."""
    run = load_run(cfg.run)
    path = shipped.path_for(cfg.agent, cfg.out_dir)
    meta = shipped.write_shipped(
        path, cfg.agent, run.state, run.trainer.config_json(), cfg.run, run.steps,
        seeds=cfg.seeds, replay_sample=cfg.replay_sample, rtol=cfg.rtol,
    )  # fmt: skip
    n16 = sum(e["stored_dtype"] == "float16" for e in meta["leaves"])
    print(f"wrote {path} ({os.path.getsize(path) / 1e6:.2f} MB): {cfg.agent} from {cfg.run} "
          f"({run.steps} steps/seed, seeds {meta['seeds']}), {n16}/{len(meta['leaves'])} arrays "
          "float16")  # fmt: skip
    return path


def main(argv: list[str] | None = None) -> None:
    make(tyro.cli(MakeConfig, args=argv, description=__doc__))


if __name__ == "__main__":
    main()
