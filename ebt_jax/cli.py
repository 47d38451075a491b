"""``ebt-jax`` command line: ``train | eval | demo | bench``.

``ebt-jax train --preset quick --agent higl [tyro overrides of TrainConfig ...] [--resume]``
``ebt-jax eval runs/quick_higl [--goals X Y [X Y ...]] [--episodes N]``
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


def _eval(argv: list[str]) -> None:
    import json

    import numpy as np

    from ebt_jax import evaluate
    from ebt_jax.train import Trainer, config_from_json

    p = argparse.ArgumentParser(
        prog="ebt-jax eval",
        description="Evaluate the newest checkpoint of a run directory on the paper's five goals "
        "(or --goals), every seed, deterministic episodes; writes eval.json and trajectory.png.",
    )
    p.add_argument(
        "run_dir", help="a directory written by `ebt-jax train` (config.json, checkpoints/)"
    )
    p.add_argument(
        "--goals", type=float, nargs="+", default=None, help="x y pairs (default: paper's)"
    )
    p.add_argument("--episodes", type=int, default=20, help="episodes per goal and seed")
    p.add_argument("--seed", type=int, default=1234, help="evaluation key (start jitter)")
    args = p.parse_args(argv)
    cfg_path = os.path.join(args.run_dir, "config.json")
    if not os.path.exists(cfg_path):
        raise SystemExit(f"{cfg_path} not found: is {args.run_dir!r} an `ebt-jax train` run?")
    if args.episodes < 1:
        raise SystemExit("--episodes must be >= 1")
    goals = evaluate.PAPER_GOALS
    if args.goals is not None:
        if len(args.goals) % 2:
            raise SystemExit(f"--goals takes x y pairs, got {len(args.goals)} numbers")
        goals = tuple(zip(args.goals[::2], args.goals[1::2], strict=True))
    with open(cfg_path) as f:
        cfg = config_from_json(f.read())
    trainer = Trainer(dataclasses.replace(cfg, out_dir=args.run_dir))
    try:
        trainer.env.check_goals(np.asarray(goals, np.float32))  # a goal in a wall fails here
    except ValueError as e:
        raise SystemExit(f"ebt-jax eval: {e}") from None
    restored = trainer.restore()
    if restored is None:
        raise SystemExit(f"no complete checkpoint in {os.path.join(args.run_dir, 'checkpoints')}")
    state, chunk = restored
    print(f"{args.run_dir}: {cfg.agent.name}, {cfg.num_seeds} seeds, checkpoint after chunk {chunk} "
          f"({chunk * cfg.eval_every_steps} env steps per seed)")  # fmt: skip
    report = evaluate.evaluate_trainer(
        trainer, state, goals, episodes=args.episodes, seed=args.seed
    )
    print(evaluate.format_report(report))
    out = {
        "run_dir": args.run_dir,
        "env_steps_per_seed": chunk * cfg.eval_every_steps,
        "episodes": args.episodes,
        "goals": np.asarray(report["goals"]).tolist(),
        "per_goal": [
            evaluate.summarize(
                {n: report[n][g : g + 1] for n in ("success", "violations", "steps")}
            )
            for g in range(len(goals))
        ],
        "all": evaluate.summarize(report),
    }
    path = os.path.join(args.run_dir, "eval.json")
    with open(path, "w") as f:
        json.dump(out, f, indent=1)
    png = evaluate.plot_eval_trajectory(
        trainer, state, os.path.join(args.run_dir, "trajectory.png"), goal=tuple(goals[0])
    )
    print(f"wrote {path} and {png}")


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
    p.add_argument("name", choices=["bt_tick", "env_sps", "learners", "train_sps", "multigpu"])
    args, rest = p.parse_known_args(argv)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    path = os.path.join(root, "benchmarks", f"{args.name}.py")
    if not os.path.exists(path):
        raise SystemExit(f"benchmark script not found: {path} (run from a source checkout)")
    sys.argv = [path, *rest]
    runpy.run_path(path, run_name="__main__")


COMMANDS = {"train": _train, "eval": _eval, "demo": _demo, "bench": _bench}


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        print("usage: ebt-jax {" + ",".join(COMMANDS) + "} ...")
        print("  train  train an agent (presets quick/paper/tiny), then evaluate and plot")
        print("  eval   evaluate a run directory's newest checkpoint on the paper's goals")
        print("  demo   tick the paper's Fig. 3 behavior tree batched under jit/vmap")
        print("  bench  run a benchmark from benchmarks/")
        raise SystemExit(0 if argv and argv[0] in ("-h", "--help") else 2)
    COMMANDS[argv[0]](argv[1:])


if __name__ == "__main__":
    main()
