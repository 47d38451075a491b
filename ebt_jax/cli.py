"""``ebt-jax`` command line: ``train | eval | demo | bench``.

``ebt-jax train --preset quick --agent higl [tyro overrides of TrainConfig ...] [--resume]``
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys

import tyro

from ebt_jax.train import TrainConfig


@dataclasses.dataclass(frozen=True)
class TrainCommand:
    """Train an agent (a sweep when ``config.num_seeds > 1``), then evaluate it and draw its curves."""

    config: TrainConfig  # the run; every field is a flag (--config.num-seeds, --config.env.backend, ...)
    resume: bool = False  # continue from the newest checkpoint in config.out_dir
    max_chunks: int | None = None  # stop after this many chunks (the run can be resumed later)
    time_budget_s: float | None = (
        None  # stop at the last chunk boundary within this wall-clock budget
    )


def _train(argv: list[str]) -> None:
    from ebt_jax.train import Trainer, preset

    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--preset", default="quick", choices=["quick", "paper", "tiny"])
    pre.add_argument("--agent", default="higl", choices=["higl", "higl_safe", "ebt"])
    known, rest = pre.parse_known_args(argv)
    if "-h" in rest or "--help" in rest:
        print(
            "ebt-jax train --preset {quick,paper,tiny} --agent {higl,higl_safe,ebt} [overrides] [--resume]\n"
        )
    default = TrainCommand(config=preset(known.preset, known.agent))
    cmd = tyro.cli(TrainCommand, args=rest, default=default, prog="ebt-jax train")
    cfg = cmd.config
    print(f"ebt-jax train: agent={cfg.agent.name} backend={cfg.env.backend} seeds={cfg.num_seeds} "
          f"envs/seed={cfg.num_envs} steps/seed={cfg.total_steps} -> {cfg.out_dir}")  # fmt: skip
    trainer = Trainer(cfg)
    state, history = trainer.fit(
        resume=cmd.resume, max_chunks=cmd.max_chunks, time_budget_s=cmd.time_budget_s
    )
    from ebt_jax import plots

    png = plots.training_curves(
        history, os.path.join(cfg.out_dir, "curves.png"), title=cfg.agent.name
    )
    print(f"training curves: {png}")
    from ebt_jax import evaluate

    report = evaluate.evaluate_trainer(trainer, state, episodes=cfg.eval_episodes)
    print(evaluate.format_report(report))
    traj_png = evaluate.plot_eval_trajectory(
        trainer, state, os.path.join(cfg.out_dir, "trajectory.png")
    )
    print(f"evaluation trajectory: {traj_png}")


def _demo(argv: list[str]) -> None:
    from ebt_jax.bt.demo import run_demo

    p = argparse.ArgumentParser(
        prog="ebt-jax demo", description="Tick the paper's Fig. 3 tree batched."
    )
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--ticks", type=int, default=12)
    args = p.parse_args(argv)
    print(run_demo(batch=args.batch, ticks=args.ticks))


def _bench(argv: list[str]) -> None:
    import runpy

    p = argparse.ArgumentParser(
        prog="ebt-jax bench", description="Run a benchmark script from benchmarks/."
    )
    p.add_argument("name", choices=["bt_tick", "env_sps", "learners", "train_sps"])
    args, rest = p.parse_known_args(argv)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    path = os.path.join(root, "benchmarks", f"{args.name}.py")
    if not os.path.exists(path):
        raise SystemExit(f"benchmark script not found: {path} (run from a source checkout)")
    sys.argv = [path, *rest]
    runpy.run_path(path, run_name="__main__")


COMMANDS = {"train": _train, "demo": _demo, "bench": _bench}


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        print("usage: ebt-jax {" + ",".join(COMMANDS) + "} ...")
        print("  train  train an agent (presets quick/paper/tiny), then evaluate and plot")
        print("  demo   tick the paper's Fig. 3 behavior tree batched under jit/vmap")
        print("  bench  run a benchmark from benchmarks/")
        raise SystemExit(0 if argv and argv[0] in ("-h", "--help") else 2)
    COMMANDS[argv[0]](argv[1:])


if __name__ == "__main__":
    main()
