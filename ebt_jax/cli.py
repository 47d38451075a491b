"""``ebt-jax`` command line (docs/design.md#commands): one tyro CLI, every subcommand from :data:`COMMANDS`.

    ebt-jax train [PRESET-AGENT] [--num-seeds 4 --env.backend kinematic ...] [--resume]
    ebt-jax eval RUN_DIR [--goals X Y ...] [--episodes N] [--executor tree|policy] [--tree FILE]
    ebt-jax explain RUN_DIR|shipped:AGENT --goal X Y [--executor tree|policy] [--seed N] [--out DIR] [--tree FILE]
    ebt-jax table1 [--preset quick --seeds 2 | --shipped | --run higl=DIR higl_safe=DIR ...] [--tree FILE]
    ebt-jax figure5 [--preset quick --seeds 2 | --from-run DIR ...]
    ebt-jax sweep [--presets quick tiny --agents higl ebt --seeds 2 --set agent.critic_lr=1e-3,3e-3 ...]
    ebt-jax evolve [--run shipped:higl_safe --population 256 --generations 20 --resume ...]
    ebt-jax demo [--batch 8 --ticks 12]
    ebt-jax bench NAME [--args "..."]

Adding a subcommand is one entry: ``COMMANDS["explain"] = explain`` where ``explain`` is a
function whose typed, defaulted parameters are its options and whose docstring is its help
(import heavy modules inside the function, so ``ebt-jax --help`` stays quick).
"""

from __future__ import annotations

import contextlib
import functools
import io
import os
import sys
from collections.abc import Callable
from typing import Annotated, Literal

import numpy as np
import tyro

with contextlib.redirect_stdout(io.StringIO()):
    # MJX prints "Failed to import warp" for its optional Warp backend; users need not see it.
    import mujoco.mjx  # noqa: F401

from ebt_jax.evolve.search import EvolveConfig  # noqa: E402
from ebt_jax.results.experiments import Figure5Config, Table1Config  # noqa: E402
from ebt_jax.results.sweep import SweepConfig  # noqa: E402
from ebt_jax.train.config import PresetConfig, preset  # noqa: E402
from ebt_jax.validation import ConfigError, check_int, check_real  # noqa: E402


class CommandError(Exception):
    """A bad argument a command found (no such run directory, a goal inside a wall, ...):
    :func:`main` prints it as one line and exits with status 2, as for a :class:`ConfigError`."""


class UsageExit(SystemExit):
    """Exit status 2 after the one-line message of a bad argument (``str()``: the message)."""

    def __init__(self, message: str):
        super().__init__(2)
        self.message = message

    def __str__(self) -> str:
        return self.message


# `ebt-jax train` without a preset runs the quick preset of the registry's default agent.
DEFAULT_TRAIN = preset("quick")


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
    from ebt_jax.checkpoint import CheckpointError
    from ebt_jax.train import HostConfig, NonFiniteError, Trainer

    cfg = config
    cfg.validate()
    if max_chunks is not None:
        check_int("max_chunks", max_chunks, low=1)
    if time_budget_s is not None:
        check_real("time_budget_s", time_budget_s, low=0)
    host = HostConfig(out_dir=out_dir or f"runs/{cfg.agent.name}", checkpoint=checkpoint,
                      tensorboard=tensorboard)  # fmt: skip
    print(f"ebt-jax train: agent={cfg.agent.name} backend={cfg.env.backend} seeds={cfg.num_seeds} "
          f"envs/seed={cfg.num_envs} steps/seed={cfg.total_steps} -> {host.out_dir}")  # fmt: skip
    trainer = Trainer(cfg, host)
    try:
        state, history = trainer.fit(
            resume=resume, max_chunks=max_chunks, time_budget_s=time_budget_s
        )
    except CheckpointError as e:  # a run directory of another config, or no intact checkpoint
        raise CommandError(str(e)) from None
    # diverged, or a checkpoint write failed: one line, the last good checkpoint stays
    except (NonFiniteError, OSError) as e:
        raise SystemExit(f"ebt-jax train: {e}") from None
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
    executor: Literal["tree", "policy"] | None = None,
    out: str | None = None,
    tree: str | None = None,
) -> None:
    """Evaluate the newest (or best) checkpoint of a run directory on the paper's five goals (or --goals),
    every seed, deterministic episodes; writes eval.json and trajectory.png into it (tree
    executor: eval_tree.json and one explained episode in eval_tree/).

    Args:
        run_dir: a directory written by `ebt-jax train` (config.json, checkpoints/); it may
            have been moved since. RUN_DIR@best: its best evaluation's checkpoint.
        goals: x y pairs (default: the paper's five goals).
        episodes: episodes per goal and seed.
        seed: evaluation key (start jitter).
        executor: policy (HIGL's evaluation) or tree (the Fig. 3 EBT; higl_safe / ebt runs);
            default: the agent's own (policy for higl and higl_safe, tree for ebt).
        out: write the JSON here instead of into the run directory.
        tree: a user-defined tree over the Fig. 3 leaves, BehaviorTree.CPP XML (as `ebt-jax
            evolve` writes it), executed instead of Fig. 3: eval_tree_<stem>.json and
            eval_tree_<stem>/.
    """
    from ebt_jax import evaluate

    try:
        out = evaluate.evaluate_run_dir(run_dir, goals, episodes, seed, executor, out, tree)
    except (FileNotFoundError, ValueError) as e:
        raise CommandError(str(e)) from None
    print(out["read"])
    print(out["text"])
    print(f"wrote {out['json']} and {out['png']}")


def explain(
    run: tyro.conf.Positional[str],
    goal: tuple[float, float] = (3.0, 6.5),
    executor: Literal["tree", "policy"] | None = None,
    seed: int = 0,
    out: str | None = None,
    key: int = 0,
    backend: Literal["mjx", "kinematic"] | None = None,
    shield: bool = False,
    tree: str | None = None,
) -> None:
    """Explain one episode of a trained agent: per-step records (JSONL), the tree with
    statuses at chosen steps, the segment summary (printed) and a PNG over the maze.

    Args:
        run: a run directory of `ebt-jax train` (its newest checkpoint; RUN_DIR@best: its best
            evaluation's), or shipped:<agent>.
        goal: x y of the episode's goal (inside the maze, not in a wall).
        executor: tree (the Fig. 3 EBT; higl_safe / ebt runs) or policy (HIGL's evaluation: the
            same records without tree fields); default: tree where the run allows it.
        seed: which seed of the run (sweep index) is explained.
        out: where the files go (default: <run>/explain_<executor>; with --tree
            <run>/explain_tree_<stem>).
        key: the episode's start jitter and the tree's landmark draw.
        backend: execute on this physics backend instead of the one the agent trained on.
        shield: every move passes the safety shield (its interventions are explained).
        tree: a user-defined tree over the Fig. 3 leaves, BehaviorTree.CPP XML (as `ebt-jax
            evolve` writes it), executed and explained instead of Fig. 3.
    """
    from ebt_jax.agents import ebt
    from ebt_jax.agents.registry import tree_agents
    from ebt_jax.results import experiments
    from ebt_jax.shipped import ShippedAgentError
    from ebt_jax.train import make_env, split_source

    try:
        # every check on the config alone, before any checkpoint is read or anything compiles
        cfg = experiments.run_config(run)
        if executor is None:
            executor = "tree" if tree is not None or cfg.agent.name in tree_agents() else "policy"
        if tree is not None and executor != "tree":
            raise ValueError(f"--tree is executed by the tree executor, not {executor!r}")
        if executor == "tree":
            ebt.check_tree_agent(cfg.agent.name)
        program = None if tree is None else ebt.read_tree(tree)
        label = executor if tree is None else f"tree_{ebt.tree_stem(tree)}"
        make_env(cfg).check_goals(np.asarray([goal], np.float32))
        if not 0 <= seed < cfg.num_seeds:
            raise ValueError(f"seed index {seed} is outside the run's {cfg.num_seeds} seeds")
        if out is None:
            if run.startswith(experiments.SHIPPED_PREFIX):
                out = os.path.join("runs", run.replace(":", "_"), f"explain_{label}")
            else:
                run_dir, which = split_source(run)
                tail = "" if which == "latest" else f"_{which}"
                out = os.path.join(run_dir, f"explain_{label}{tail}")
        loaded = experiments.load_source(run, backend)
    except (FileNotFoundError, ValueError, ShippedAgentError) as e:
        raise CommandError(str(e)) from None
    shown = ebt.explain_trained(
        loaded.trainer, loaded.state, goal, out, executor=executor, seed_index=seed, key=key,
        shield=shield, program=program,
    )  # fmt: skip
    on = loaded.trainer.cfg.env.backend
    print(f"{run}: {cfg.agent.name}, seed {seed}, {loaded.steps} env steps per seed, "
          f"executed on {on}" + (f" (trained on {cfg.env.backend})" if on != cfg.env.backend else ""))  # fmt: skip
    if loaded.read:
        print(loaded.read)
    print(shown["summary"], end="")
    print("wrote " + ", ".join(shown["paths"].values()))


# the defaults of `ebt-jax table1` / `figure5` / `sweep` (module-level: one instance each)
DEFAULT_TABLE1 = Table1Config()
DEFAULT_FIGURE5 = Figure5Config()
DEFAULT_SWEEP = SweepConfig()


def table1(config: Annotated[Table1Config, tyro.conf.arg(name="")] = DEFAULT_TABLE1) -> None:
    """Table I: train (or load, or take the shipped) HIGL, HIGL Safe and EBT, execute
    each on the five goals, write the table (Markdown, CSV, JSON) beside the paper's values."""
    from ebt_jax.results.experiments import run_table1

    try:
        run_table1(config)
    except (FileNotFoundError, ValueError) as e:
        raise CommandError(str(e)) from None


def figure5(config: Annotated[Figure5Config, tyro.conf.arg(name="")] = DEFAULT_FIGURE5) -> None:
    """Fig. 5: training curves (eval success on (0, 8), violations) of each agent,
    mean ± std over seeds, JSON and PNG."""
    from ebt_jax.results.experiments import run_figure5

    try:
        run_figure5(config)
    except (FileNotFoundError, ValueError) as e:
        raise CommandError(str(e)) from None


def sweep(config: Annotated[SweepConfig, tyro.conf.arg(name="")] = DEFAULT_SWEEP) -> None:
    """Train a grid of presets × agents × --set FIELD=V1,V2 values, one run directory each under
    --out-dir (configs identical up to the base seed share one compiled program; a run's seeds
    are vmapped in it), then write summary.json and summary.md: final and best eval success,
    steps to >= 0.9 success, violations and wall-clock per run."""
    from ebt_jax.results.sweep import run_sweep

    try:
        run_sweep(config)
    except (FileNotFoundError, ValueError) as e:
        raise CommandError(str(e)) from None


DEFAULT_EVOLVE = EvolveConfig()


def evolve(config: Annotated[EvolveConfig, tyro.conf.arg(name="")] = DEFAULT_EVOLVE) -> None:
    """Evolve execution-tree structures by genetic programming over the Fig. 3 leaves: random
    initial trees, subtree crossover and mutation, tournament selection, elitism; fitness =
    success - λ·violations - μ·nodes - ν·steps/T (T the episode length) from batched episodes on
    the five goals with a trained agent's leaves (one compiled call per generation). Writes the
    population (resumable with --resume), the best tree (text, BehaviorTree.CPP XML, JSON) every
    generation, and at the end --results (JSON, fitness PNG, the best tree beside Fig. 3)."""
    from ebt_jax.evolve.search import evolve as run_evolve

    try:
        run_evolve(config)
    except (FileNotFoundError, FileExistsError, ValueError) as e:
        raise SystemExit(f"ebt-jax evolve: {e}") from None


def demo(batch: int = 8, ticks: int = 12) -> None:
    """Tick the paper's Fig. 3 behavior tree batched under jit/vmap.

    Args:
        batch: trees ticked side by side.
        ticks: ticks to run.
    """
    from ebt_jax.agents.ebt.demo import run_demo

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
    "explain": explain,
    "table1": table1,
    "figure5": figure5,
    "sweep": sweep,
    "evolve": evolve,
    "demo": demo,
    "bench": bench,
}


# Where compiled programs persist between commands (JAX's persistent compilation cache): a
# second `table1`, `explain` or `train --resume` of the same config skips XLA compilation.
# EBT_JAX_CACHE_DIR overrides the place; "off" turns it off.
CACHE_ENV = "EBT_JAX_CACHE_DIR"
DEFAULT_CACHE_DIR = os.path.join("~", ".cache", "ebt-jax", "xla")


def enable_compilation_cache() -> str | None:
    """Turn JAX's persistent compilation cache on for this process (programs that took at least
    a second to compile); returns its directory, or None when it is off. A directory the user
    gave JAX itself (JAX_COMPILATION_CACHE_DIR) is left as it is."""
    import jax

    if jax.config.jax_compilation_cache_dir:
        return jax.config.jax_compilation_cache_dir
    where = os.environ.get(CACHE_ENV, DEFAULT_CACHE_DIR)
    if where.strip().lower() in ("", "off"):
        return None
    path = os.path.abspath(os.path.expanduser(where))
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    return path


def _parse_only(fn: Callable[..., None]) -> Callable[..., Callable[[], None]]:
    """``fn`` with its signature and docstring (tyro reads them) that returns the bound call
    instead of running it: parsing ends before the command starts."""

    @functools.wraps(fn)
    def bound(*args, **kwargs):
        return functools.partial(fn, *args, **kwargs)

    return bound


# tyro's error boxes: the frame (UTF-8 or ASCII), and the footer that points at --help
_FRAME = "│╭╮╰╯─-"
_HELP_FOOTER = "For full helptext"


def one_line(box: str) -> str:
    """tyro's boxed parse error as one line: the message, what the argument takes (its usage,
    e.g. ``--num-seeds INT``) and the choices tyro offers; the title and --help footer dropped."""
    sections: list[list[str]] = [[]]
    lines = [ln.strip() for ln in box.splitlines() if ln.strip()]
    for row in lines[1:]:  # the first line is the title
        text = row.strip("│").strip()
        if not text or set(text) <= set(_FRAME):
            sections.append([])
        else:
            sections[-1].append(text)
    parts = []
    for rows in sections:
        if not rows or rows[0].startswith(_HELP_FOOTER):
            continue
        if rows[0] == "Argument helptext:":
            parts.append(f"(takes {rows[1]})" if len(rows) > 1 else "")
            continue
        parts.append(" ".join(rows))
    text = " ".join(p for p in parts if p).removeprefix("Error parsing ")
    return text or " ".join(box.translate({ord(c): " " for c in _FRAME}).split())


def _command_name(args: list[str]) -> str | None:
    return next((a for a in args if a in COMMANDS), None)


def fail_usage(command: str | None, message: str) -> UsageExit:
    """Print ``ebt-jax <command>: <message>`` as one line on stderr; the exit to raise."""
    line = f"ebt-jax {command}: " if command else "ebt-jax: "
    line += " ".join(str(message).split())
    print(line, file=sys.stderr, flush=True)
    return UsageExit(line)


def main(argv: list[str] | None = None) -> None:
    """Parse the command line, then run the command. A bad argument or config value (tyro's
    parse errors, every config's ``validate()``, a command's own checks) is one line on stderr
    naming the field, the value and what is allowed, and exit status 2, before anything
    compiles."""
    args = sys.argv[1:] if argv is None else list(argv)
    command = _command_name(args)
    captured = io.StringIO()
    columns = os.environ.get("COLUMNS")
    if not {"-h", "--help"} & set(args):  # tyro wraps error messages to the terminal: not here
        os.environ["COLUMNS"] = "10000"
    try:
        with contextlib.redirect_stderr(captured):
            run = tyro.extras.subcommand_cli_from_dict(
                {name: _parse_only(fn) for name, fn in COMMANDS.items()},
                prog="ebt-jax",
                description="Evolving Behavior Trees trained with HIGL, end to end in JAX.",
                args=args,
                config=(tyro.conf.CascadeSubcommandArgs,),
            )
    except SystemExit as e:
        if e.code not in (0, None):
            raise fail_usage(command, one_line(captured.getvalue())) from None
        sys.stderr.write(captured.getvalue())
        raise
    except (ValueError, TypeError) as e:  # a config's own check, run as tyro builds it
        raise fail_usage(command, str(e)) from None
    finally:
        if columns is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = columns
    sys.stderr.write(captured.getvalue())  # tyro's warnings, if any
    enable_compilation_cache()
    try:
        run()
    except (ConfigError, CommandError) as e:
        raise fail_usage(command, str(e)) from None


if __name__ == "__main__":
    main()
