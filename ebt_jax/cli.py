"""``ebt-jax`` command line (SPEC §J): one tyro CLI, every subcommand from :data:`COMMANDS`.

    ebt-jax train [PRESET-AGENT] [--num-seeds 4 --env.backend kinematic ...] [--resume]
    ebt-jax eval RUN_DIR [--goals X Y ...] [--episodes N]
    ebt-jax demo [--batch 8 --ticks 12]
    ebt-jax bench NAME [--args "..."]

Adding a subcommand is one entry: ``COMMANDS["explain"] = explain`` where ``explain`` is a
function whose typed, defaulted parameters are its options and whose docstring is its help
(import heavy modules inside the function, so ``ebt-jax --help`` stays quick).
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
from collections.abc import Callable
from typing import Literal

import tyro

with contextlib.redirect_stdout(io.StringIO()):
    # MJX prints "Failed to import warp" for its optional Warp backend; users need not see it.
    import mujoco.mjx  # noqa: F401

from ebt_jax.train.config import PresetConfig, preset  # noqa: E402

# `ebt-jax train` without a preset runs the quick preset of higl.
DEFAULT_TRAIN = preset("quick", "higl")


def train(
    config: PresetConfig = DEFAULT_TRAIN,
    out_dir: str | None = None,
    checkpoint: bool = True,
    tensorboard: bool = False,
    resume: bool = False,
    max_chunks: int | None = None,
    time_budget_s: float | None = None,
) -> None:
    """Train an agent (a sweep when --num-seeds > 1), then evaluate it and draw its curves.

    Args:
        config: the run: a preset (paper, quick, tiny) for an agent, then any field override.
        out_dir: metrics, config.json, checkpoints and figures (default: runs/<agent>).
        checkpoint: write an orbax checkpoint after every chunk.
        tensorboard: also write TensorBoard scalars.
        resume: continue from the newest checkpoint in out_dir.
        max_chunks: stop after this many chunks (the run can be resumed later).
        time_budget_s: stop at the last chunk boundary within this wall-clock budget.
    """
    from ebt_jax import evaluate, plots
    from ebt_jax.train import HostConfig, Trainer

    cfg = config
    host = HostConfig(out_dir=out_dir or f"runs/{cfg.agent.name}", checkpoint=checkpoint,
                      tensorboard=tensorboard)  # fmt: skip
    print(f"ebt-jax train: agent={cfg.agent.name} backend={cfg.env.backend} seeds={cfg.num_seeds} "
          f"envs/seed={cfg.num_envs} steps/seed={cfg.total_steps} -> {host.out_dir}")  # fmt: skip
    trainer = Trainer(cfg, host)
    state, history = trainer.fit(resume=resume, max_chunks=max_chunks, time_budget_s=time_budget_s)
    png = plots.training_curves(history, os.path.join(host.out_dir, "curves.png"), cfg.agent.name)
    print(f"training curves: {png}")
    report = evaluate.evaluate_trainer(trainer, state, episodes=cfg.eval_episodes)
    print(evaluate.format_report(report))
    traj_png = os.path.join(host.out_dir, "trajectory.png")
    print(f"evaluation trajectory: {evaluate.plot_eval_trajectory(trainer, state, traj_png)}")


def eval(  # noqa: A001 (the subcommand's name)
    run_dir: tyro.conf.Positional[str],
    goals: tuple[float, ...] | None = None,
    episodes: int = 20,
    seed: int = 1234,
) -> None:
    """Evaluate the newest checkpoint of a run directory on the paper's five goals (or --goals),
    every seed, deterministic episodes; writes eval.json and trajectory.png into it.

    Args:
        run_dir: a directory written by `ebt-jax train` (config.json, checkpoints/); it may
            have been moved since.
        goals: x y pairs (default: the paper's five goals).
        episodes: episodes per goal and seed.
        seed: evaluation key (start jitter).
    """
    from ebt_jax import evaluate

    try:
        out = evaluate.evaluate_run_dir(run_dir, goals, episodes, seed)
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(f"ebt-jax eval: {e}") from None
    print(out["text"])
    print(f"wrote {out['json']} and {out['png']}")


def demo(batch: int = 8, ticks: int = 12) -> None:
    """Tick the paper's Fig. 3 behavior tree batched under jit/vmap.

    Args:
        batch: trees ticked side by side.
        ticks: ticks to run.
    """
    from ebt_jax.bt.demo import run_demo

    print(run_demo(batch=batch, ticks=ticks))


def _benchmark_names() -> tuple[str, ...]:
    """Modules of the ``benchmarks`` package (installed with ebt-jax), private ones excluded."""
    import pkgutil

    try:
        import benchmarks
    except ImportError:
        return ()
    return tuple(
        sorted(
            m.name for m in pkgutil.iter_modules(benchmarks.__path__) if not m.name.startswith("_")
        )
    )


BenchName = Literal[_benchmark_names()] if _benchmark_names() else str  # type: ignore[valid-type]


def bench(name: tyro.conf.Positional[BenchName], args: str = "") -> None:
    """Run a benchmark of the ``benchmarks`` package (prints a table, writes its JSON).

    Args:
        name: the benchmark module.
        args: the benchmark's own options, as one string (e.g. "--seeds 4").
    """
    import importlib
    import shlex

    module = importlib.import_module(f"benchmarks.{name}")
    argv = shlex.split(args)
    sys.argv = [f"ebt-jax bench {name}", *argv]
    module.main(argv)


# name -> function; tyro turns each function's parameters into the subcommand's options.
COMMANDS: dict[str, Callable[..., None]] = {
    "train": train,
    "eval": eval,
    "demo": demo,
    "bench": bench,
}


def main(argv: list[str] | None = None) -> None:
    tyro.extras.subcommand_cli_from_dict(
        COMMANDS,
        prog="ebt-jax",
        description="Evolving Behavior Trees trained with HIGL, end to end in JAX.",
        args=sys.argv[1:] if argv is None else argv,
        config=(tyro.conf.CascadeSubcommandArgs,),
    )


if __name__ == "__main__":
    main()
