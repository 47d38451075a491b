"""Drivers of the paper's experiments: load or train runs, execute them, write Table I and Fig. 5.

``run_table1(Table1Config(...))`` and ``run_figure5(Figure5Config(...))`` are what ``ebt-jax table1``
/ ``ebt-jax figure5`` and ``experiments/{table1,figure5}.py`` call; the statistics themselves live
in :mod:`ebt_jax.results.table1` and :mod:`ebt_jax.results.figure5` (pure numpy).

**Executors.** A row of Table I is a trained checkpoint *executed* one way. An executor is a
callable ``executor(trainer, state, goals, episodes, seed) -> report`` where ``goals`` is a float32
``[G, 2]`` array, ``state`` the run's ``TrainState`` (leading seed axis S) and ``report`` the dict
``{"success"|"violations"|"steps": [G, S, E] numpy}`` of :func:`ebt_jax.evaluate.evaluate_trainer`
(E = ``episodes`` deterministic episodes per goal and seed; ``steps`` = env steps to reach the goal,
or the episode length when not reached). ``"policy"`` is HIGL's evaluation (the subgoal policy on
the final goal every k steps); ``"tree"`` is the paper's Fig. 3 execution tree,
``ebt_jax.agents.ebt.evaluate_tree`` (same signature). HIGL and HIGL Safe
rows use ``"policy"``, the EBT row ``"tree"`` on the higl_safe checkpoint (SPEC §E: one trained
model yields both rows) unless an ``ebt`` run is given.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal

import numpy as np

from ebt_jax.results import figure5 as fig5
from ebt_jax.results import table1 as tab1

# Fig. 4 of the paper: the five execution goals (ebt_jax.evaluate.PAPER_GOALS, restated here so the
# config module imports no JAX; a test checks they agree).
PAPER_GOALS = ((-1.0, 7.0), (0.0, 8.0), (3.0, 6.5), (9.5, 9.5), (8.0, 4.0))
AGENT_NAMES = ("higl", "higl_safe", "ebt")
# the training presets' names (ebt_jax.train.PRESETS, restated without JAX; a test checks)
PRESETS = ("paper", "cpu", "quick", "tiny")
PresetName = Literal[PRESETS]


# The name of a row's "+ shield" twin under Table1Config.shield: "<agent>_shield".
SHIELD_SUFFIX = "_shield"


def agent_executor(name: str) -> str:
    """How agent ``name``'s row is executed by default ("policy" | "tree"): the agent registry's
    entry (imported when asked: this module imports no JAX)."""
    from ebt_jax.agents.registry import executor_of

    return executor_of(name)


# Which trained agents each row may execute (the EBT row: higl_safe's components, SPEC §E).
ROW_CHECKPOINTS = {
    "higl": ("higl",),
    "higl_safe": ("higl_safe", "ebt"),
    "ebt": ("higl_safe", "ebt"),
}
# Fields that do not change what a run learns: ignored when recognising a run's preset.
_NOT_PRESET_FIELDS = ("num_seeds", "seed", "total_steps")

Executor = Callable[..., dict]


def policy_executor(trainer, state, goals, episodes: int, seed: int) -> dict:
    """HIGL's evaluation (subgoal policy conditioned on the final goal): ``[G, S, E]`` report."""
    from ebt_jax import evaluate

    return evaluate.evaluate_trainer(trainer, state, goals, episodes=episodes, seed=seed)


def load_tree_executor() -> Executor:
    """``ebt_jax.agents.ebt.evaluate_tree``, or a clear error when the EBT executor is not there."""
    try:
        ebt = importlib.import_module("ebt_jax.agents.ebt")
    except ImportError as e:
        raise RuntimeError(
            "the EBT row of Table I needs the Fig. 3 tree executor `ebt_jax.agents.ebt.evaluate_tree"
            "(trainer, state, goals, episodes, seed)`, but `ebt_jax.agents.ebt` cannot be imported "
            f"({e}); pass executors={{'tree': ...}} or leave 'ebt' out of agents"
        ) from e
    fn = getattr(ebt, "evaluate_tree", None)
    if not callable(fn):
        raise RuntimeError(
            "`ebt_jax.agents.ebt` has no `evaluate_tree(trainer, state, goals, episodes, seed)`: "
            "the EBT row of Table I cannot be executed by the Fig. 3 tree"
        )
    return fn


def default_executors() -> dict[str, Executor | None]:
    """``{"policy": policy_executor, "tree": None}``: None = :func:`load_tree_executor` when needed."""
    return {"policy": policy_executor, "tree": None}


def infer_preset(cfg) -> str:
    """The preset a run's ``TrainConfig`` was made from, ignoring seeds, budget, host fields and
    the agent's inert fields (``AgentConfig.inert_fields``):
    ``"quick"``, or ``"paper (env.backend=kinematic)"`` when up to 3 fields were overridden, or
    ``"custom"``."""
    from ebt_jax.train import preset

    def flat(d: dict, prefix: str = "") -> dict:
        out = {}
        for k, v in d.items():
            if isinstance(v, dict):
                out.update(flat(v, f"{prefix}{k}."))
            elif prefix or k not in _NOT_PRESET_FIELDS:
                out[f"{prefix}{k}"] = v
        return out

    ours = flat(dataclasses.asdict(cfg))
    inert = {f"agent.{f}" for f in cfg.agent.inert_fields()}
    best = None
    for name in PRESETS:
        ref = flat(dataclasses.asdict(preset(name, cfg.agent.name)))
        diff = sorted(
            k for k in set(ref) | set(ours) if k not in inert and ref.get(k) != ours.get(k)
        )
        if best is None or len(diff) < len(best[1]):
            best = (name, diff)
    name, diff = best
    if not diff:
        return name
    if len(diff) <= 3:
        return f"{name} ({', '.join(f'{k}={ours.get(k)}' for k in diff)})"
    return "custom"


def walls_of(cfg) -> str:
    """The wall model of a run. Configs from before the ``walls`` field ran the contact model."""
    return getattr(cfg.env, "walls", "contact")


def device_kind() -> str:
    import jax

    return jax.devices()[0].device_kind


@dataclasses.dataclass(frozen=True)
class LoadedRun:
    """A trained run ready to execute: its trainer (compiled lazily), final state and labels."""

    # the run directory (config.json, checkpoints/, metrics_seed*.jsonl)
    run_dir: str
    # the ebt_jax.train.Trainer of the run's config
    trainer: Any
    # the restored TrainState (leading seed axis)
    state: Any
    # environment steps per seed the checkpoint was trained for
    steps: int
    # the backend it trained on when executed on another (on_backend); None: the trainer's
    trained_backend: str | None = None
    # which checkpoint of the run: "latest" or "best" (the best evaluation's)
    checkpoint: str = "latest"


def load_run(source: str) -> LoadedRun:
    """Load the newest complete checkpoint of an ``ebt-jax train`` run directory (which may have
    been moved: its path is a host option, not part of the config); ``RUN_DIR@best`` loads the
    checkpoint of its best evaluation instead (``HostConfig.keep_best``)."""
    from ebt_jax.train import HostConfig, Trainer, split_source

    run_dir, which = split_source(source)
    cfg = run_config(run_dir)
    host = HostConfig(out_dir=run_dir, checkpoint=False)
    trainer = Trainer(cfg, host, log=lambda s: None)
    restored = trainer.restore(which)
    if restored is None:
        where = trainer.checkpoints(which).directory
        raise FileNotFoundError(f"no complete checkpoint in {where}")
    state, chunk = restored
    return LoadedRun(run_dir, trainer, state, chunk * cfg.eval_every_steps, checkpoint=which)


SHIPPED_PREFIX = "shipped:"


def run_config(source: str):
    """The ``TrainConfig`` of a run directory (its config.json) or of ``shipped:<agent>``, read
    without loading any checkpoint (for checks before anything is compiled)."""
    if source.startswith(SHIPPED_PREFIX):
        from ebt_jax.shipped import load_shipped

        return load_shipped(source[len(SHIPPED_PREFIX) :]).config
    from ebt_jax.train import config_from_json, split_source

    source = split_source(source)[0]
    cfg_path = os.path.join(source, "config.json")
    if not os.path.exists(cfg_path):
        raise FileNotFoundError(f"{cfg_path} not found: is {source!r} an `ebt-jax train` run?")
    with open(cfg_path) as f:
        return config_from_json(f.read())


def load_source(source: str, backend: str | None = None) -> LoadedRun:
    """:func:`load_run` of a run directory, or the shipped agent of ``shipped:<agent>``;
    ``backend``: executed on that physics backend (:func:`on_backend`)."""
    if source.startswith(SHIPPED_PREFIX):
        from ebt_jax.shipped import load_shipped_run

        run = load_shipped_run(source[len(SHIPPED_PREFIX) :])
    else:
        run = load_run(source)
    return on_backend(run, backend)


def on_backend(run: LoadedRun, backend: str | None) -> LoadedRun:
    """``run`` executed on another physics backend (``"mjx"`` | ``"kinematic"``; None: its own):
    the same learned state, a trainer whose env differs only in ``env.backend``. Labels record
    the executed backend and ``trained_backend``."""
    from ebt_jax.train import Trainer

    cfg = run.trainer.cfg
    if backend is None or backend == cfg.env.backend:
        return run
    # an unknown backend is refused by the env the Trainer builds
    moved = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, backend=backend))
    trainer = Trainer(moved, run.trainer.host, log=run.trainer.log)
    return dataclasses.replace(run, trainer=trainer, trained_backend=cfg.env.backend)


def train_run(
    preset_name: str,
    agent: str,
    seeds: int,
    run_dir: str,
    total_steps: int | None = None,
    resume: bool = False,
    log: Callable[[str], None] = print,
) -> LoadedRun:
    """Train ``agent`` with a preset for ``seeds`` seeds (one compiled sweep) into ``run_dir``."""
    from ebt_jax.train import HostConfig, Trainer, preset

    over: dict[str, Any] = dict(num_seeds=seeds)
    if total_steps is not None:
        over["total_steps"] = total_steps
    cfg = preset(preset_name, agent, **over)
    trainer = Trainer(cfg, HostConfig(out_dir=run_dir), log=log)
    state, history = trainer.fit(resume=resume)
    return LoadedRun(run_dir, trainer, state, int(history[-1]["steps"]) if history else 0)


def run_labels(run: LoadedRun) -> dict:
    """What a result made from ``run`` is labelled with (SPEC §H)."""
    cfg = run.trainer.cfg
    return {
        "run_dir": run.run_dir,
        "agent_trained": cfg.agent.name,
        "preset": infer_preset(cfg),
        "steps": run.steps,
        "checkpoint": run.checkpoint,
        "backend": cfg.env.backend,
        "trained_backend": run.trained_backend or cfg.env.backend,
        "walls": walls_of(cfg),
        "seeds": cfg.num_seeds,
        "base_seed": cfg.seed,
        "episode_length": cfg.env.episode_length,
    }


def _common(values: Mapping[str, Any]):
    """One value when all agents agree, else the per-agent dict."""
    vals = list(values.values())
    return vals[0] if all(v == vals[0] for v in vals) else dict(values)


# ---- Table I ---------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Table1Config:
    """Table I: train (or load) HIGL, HIGL Safe and EBT, execute each on the five goals, tabulate."""

    # rows of the table (paper: higl, higl_safe, ebt)
    agents: tuple[Literal["higl", "higl_safe", "ebt"], ...] = AGENT_NAMES
    # run directories of trained higl agents (RUN_DIR@best: its best evaluation's checkpoint),
    # their seeds pooled in the row; None: train one with `preset`
    higl_run: tuple[str, ...] | None = None
    # run directories of trained higl_safe agents (seeds pooled); None: train one with `preset`
    higl_safe_run: tuple[str, ...] | None = None
    # run directories executed for the EBT row (higl_safe or ebt; seeds pooled); None: the
    # higl_safe runs (SPEC §E)
    ebt_run: tuple[str, ...] | None = None
    # agents without a run directory come from ebt_jax/shipped/ (no training) instead of `preset`
    shipped: bool = False
    # where the shipped agent files are read from (None: inside the installed package)
    shipped_dir: str | None = None
    # training preset for agents without a run directory
    preset: PresetName = "quick"
    # seeds per agent when training (one compiled sweep per agent)
    seeds: int = 2
    # environment steps per seed when training (None: the preset's)
    total_steps: int | None = None
    # continue interrupted trainings from their checkpoints
    resume: bool = False
    # where trained runs are written: <runs_dir>/table1_<preset>_<agent>
    runs_dir: str = "runs"
    # deterministic episodes per goal and seed (paper: 500 per goal)
    episodes_per_goal: int = 500
    # execution goals (paper Fig. 4)
    goals: tuple[tuple[float, float], ...] = PAPER_GOALS
    # key of the evaluation episodes' start jitter
    eval_seed: int = 1234
    # where the table is written: <out_dir>/<name>.{json,md,csv} and <name>_records.npz
    out_dir: str = "experiments/results"
    # basename of the files written
    name: str = "table1"
    # device label (None: jax's first device)
    device: str | None = None
    # execute every agent on this physics backend instead of the one it trained on (e.g. the
    # kinematic twin for a quick table on a CPU); the table records both
    backend: Literal["mjx", "kinematic"] | None = None
    # add a row "<agent> + shield" for every row: the same runs and episode starts, every move
    # through the safety shield (ebt_jax.agents.ebt.shield), the only change
    shield: bool = False

    def __post_init__(self):
        # one run directory may be given as a plain string (Python callers)
        for row in AGENT_NAMES:
            if isinstance(getattr(self, f"{row}_run"), str):
                object.__setattr__(self, f"{row}_run", (getattr(self, f"{row}_run"),))

    def row_runs(self, row: str) -> tuple[str, ...]:
        """The run directories given for `row` (empty: none given)."""
        return getattr(self, f"{row}_run") or ()

    def validate(self) -> None:
        """Fail before anything is compiled on options that cannot run."""
        if not self.agents or len(set(self.agents)) != len(self.agents):
            raise ValueError(f"agents must be distinct and non-empty, got {self.agents}")
        bad = [a for a in self.agents if a not in AGENT_NAMES]
        if bad:
            raise ValueError(f"unknown agents {bad}; choose from {AGENT_NAMES}")
        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}; choose from {PRESETS}")
        if self.seeds < 1 or self.episodes_per_goal < 1:
            raise ValueError("seeds and episodes_per_goal must be >= 1")
        if not self.goals or any(len(g) != 2 for g in self.goals):
            raise ValueError(f"goals must be (x, y) pairs, got {self.goals}")
        from ebt_jax.train import split_source

        for row in AGENT_NAMES:
            given = [split_source(d)[0] for d in self.row_runs(row)]
            if getattr(self, f"{row}_run") is not None and not given:
                raise ValueError(f"{row}_run is empty; give run directories or leave it out")
            if len(set(given)) != len(given):
                raise ValueError(f"{row}_run names a run directory twice: {given}")
            for d in self.row_runs(row):
                self._check_run(row, d)

    def _check_run(self, row: str, d: str) -> None:
        """Run directory `d` exists and trained an agent the `row` row can execute."""
        from ebt_jax.train import split_source

        path = os.path.join(split_source(d)[0], "config.json")  # RUN_DIR or RUN_DIR@best
        if not os.path.exists(path):
            raise FileNotFoundError(f"{row}_run={d!r}: no config.json there (not a run directory)")
        with open(path) as f:
            trained = json.load(f).get("agent", {}).get("name")
        if trained not in ROW_CHECKPOINTS[row]:
            raise ValueError(
                f"{row}_run={d!r} trained {trained!r}; the {row} row executes a "
                f"{' or '.join(ROW_CHECKPOINTS[row])} checkpoint"
            )


# The labels that must agree between runs pooled in one row (the same experiment, other seeds).
POOLED_MUST_AGREE = (
    "agent_trained",
    "preset",
    "backend",
    "trained_backend",
    "walls",
    "episode_length",
)


def pool_reports(reports: Sequence[Mapping[str, Any]]) -> dict:
    """Evaluation reports of several runs (arrays ``[G, S_i, E]``) side by side: ``[G, ΣS_i, E]``
    (same goals and episodes per goal; ``goals`` kept, other non-array entries dropped)."""
    first = reports[0]
    goals = np.asarray(first["goals"])
    for r in reports[1:]:
        if not np.array_equal(np.asarray(r["goals"]), goals):
            raise ValueError("pooled reports were evaluated on different goals")
    names = [n for n in first if n != "goals" and np.ndim(first[n]) == 3]
    out = {n: np.concatenate([np.asarray(r[n]) for r in reports], axis=1) for n in names}
    out["goals"] = goals
    return out


def check_poolable(
    labels: Sequence[Mapping[str, Any]], keys: Sequence[str], base_seeds: Sequence[int]
) -> None:
    """Runs pooled as the seeds of one experiment: their ``labels`` agree on ``keys`` and their
    base seeds differ (seed i of a run is fold_in(PRNGKey(base_seed), i): equal bases repeat
    the same seeds). Raises ValueError naming what differs or repeats."""
    for key in keys:
        values = [lab[key] for lab in labels]
        if any(v != values[0] for v in values):
            dirs = [lab.get("run_dir") for lab in labels]
            raise ValueError(f"runs pooled as one experiment differ in {key}: {values} ({dirs})")
    if len(set(base_seeds)) != len(base_seeds):
        raise ValueError(
            f"runs pooled as one experiment share a base seed (the same seeds twice): "
            f"{list(base_seeds)}"
        )


def merge_run_labels(labels: Sequence[Mapping[str, Any]]) -> dict:
    """One row's labels from the :func:`run_labels` of its runs: a single run's as they are;
    several runs' with ``seeds`` summed, ``runs`` listing each run's labels, and every other
    label the common value or a per-run list. Raises ValueError when the runs are not one
    experiment (``POOLED_MUST_AGREE`` differs) or share a base seed."""
    if len(labels) == 1:
        return dict(labels[0])
    check_poolable(labels, POOLED_MUST_AGREE, [lab["base_seed"] for lab in labels])
    out: dict[str, Any] = {}
    for key in labels[0]:
        values = [lab[key] for lab in labels]
        out[key] = values[0] if all(v == values[0] for v in values) else values
    out["seeds"] = int(sum(lab["seeds"] for lab in labels))
    out["runs"] = [dict(lab) for lab in labels]
    return out


def run_table1(
    cfg: Table1Config,
    executors: Mapping[str, Executor | None] | None = None,
    log: Callable[[str], None] = print,
) -> dict:
    """Train or load each agent, execute it on ``cfg.goals``, write Table I; returns
    :func:`ebt_jax.results.table1.write_table1`'s ``{"table", "paths"}``.

    ``executors`` overrides :func:`default_executors` by name (``"policy"``, ``"tree"``); a None
    ``"tree"`` is :func:`load_tree_executor`, resolved (or refused) before anything is trained.
    """
    cfg.validate()
    execs = {**default_executors(), **(executors or {})}
    needed = {agent_executor(a) for a in cfg.agents}
    for name in needed:
        if execs.get(name) is None:
            if name != "tree":
                raise ValueError(f"no executor {name!r} given")
            execs["tree"] = load_tree_executor()
    goals = np.asarray(cfg.goals, np.float32)
    if not cfg.shipped:
        from ebt_jax.train import make_env, preset

        # a goal in a wall is refused before anything is trained or compiled
        make_env(preset(cfg.preset, "higl")).check_goals(goals)

    runs: dict[str, list[LoadedRun]] = {}

    def get(agent: str) -> list[LoadedRun]:
        if agent in runs:
            return runs[agent]
        given = cfg.row_runs(agent)
        if not given and cfg.shipped:
            from ebt_jax.shipped import load_shipped_run

            log(f"== {agent}: the shipped agent")
            runs[agent] = [load_shipped_run(agent, cfg.shipped_dir)]
        elif not given and agent == "ebt":
            runs[agent] = get("higl_safe")
        elif given:
            runs[agent] = []
            for d in given:
                log(f"== {agent}: loading {d}")
                runs[agent].append(load_run(d))
        else:
            run_dir = os.path.join(cfg.runs_dir, f"table1_{cfg.preset}_{agent}")
            log(f"== {agent}: training preset {cfg.preset}, {cfg.seeds} seeds -> {run_dir}")
            runs[agent] = [
                train_run(cfg.preset, agent, cfg.seeds, run_dir, cfg.total_steps, cfg.resume, log)
            ]
        return runs[agent]

    # every row's runs loaded, moved and checked (goals, pooling) before any is executed
    rows = {a: [on_backend(r, cfg.backend) for r in get(a)] for a in cfg.agents}
    merged = {a: merge_run_labels([run_labels(r) for r in rs]) for a, rs in rows.items()}
    for rs in rows.values():
        for run in rs:
            run.trainer.env.check_goals(goals)
    records, labels = {}, {}
    jobs = [(agent, agent, agent_executor(agent), None) for agent in cfg.agents]
    if cfg.shield:
        from ebt_jax.agents.ebt import shielded_executor

        jobs += [
            (f"{agent}{SHIELD_SUFFIX}", agent, agent_executor(agent), shielded_executor)
            for agent in cfg.agents
        ]
    for name, agent, exec_name, shielded in jobs:
        fn = execs[exec_name] if shielded is None else shielded(exec_name)
        reports, wall = [], 0.0
        for run in rows[agent]:
            t0 = time.perf_counter()
            reports.append(fn(run.trainer, run.state, goals, cfg.episodes_per_goal, cfg.eval_seed))
            wall += time.perf_counter() - t0
        records[name] = tab1.records_from_report(pool_reports(reports))
        labels[name] = {
            **merged[agent],
            "shield": shielded is not None,
            "executor": exec_name,
            "executor_fn": f"{fn.__module__}.{getattr(fn, '__qualname__', repr(fn))}",
            "execution_wall_s": wall,
        }
        r = tab1.row(records[name])
        log(f"== {name}: {records[name]['success'].size} episodes ({exec_name}) in {wall:.1f}s: "
            f"success {r['success_rate']:.3f}, violations {r['violations']['mean']:.3f}")  # fmt: skip
    meta = {
        "device": cfg.device or device_kind(),
        "seeds": _common({a: v["seeds"] for a, v in labels.items()}),
        "episodes_per_goal": cfg.episodes_per_goal,
        **{k: _common({a: v[k] for a, v in labels.items()}) for k in ("preset", "steps", "backend", "walls")},
        "eval_seed": cfg.eval_seed,
        "runs": labels,
    }  # fmt: skip
    out = tab1.write_table1(cfg.out_dir, records, goals, meta, cfg.name)
    log(f"wrote {', '.join(out['paths'].values())}")
    return out


# ---- Fig. 5 ----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Figure5Config:
    """Fig. 5: training curves (eval success on (0, 8) and violations), mean ± std over seeds."""

    # agents to train (ignored with from_run)
    agents: tuple[Literal["higl", "higl_safe", "ebt"], ...] = AGENT_NAMES
    # training preset
    preset: PresetName = "paper"
    # seeds per agent (one compiled sweep per agent)
    seeds: int = 4
    # override the preset's env steps per seed
    total_steps: int | None = None
    # override the preset's parallel envs per seed
    num_envs: int | None = None
    # override the preset's physics backend
    backend: Literal["mjx", "kinematic"] | None = None
    # where the JSON and PNG are written
    out: str = "experiments/results"
    # where trained runs are written: <runs>/figure5_<preset>_<agent>
    runs: str = "runs"
    # continue interrupted runs from their checkpoints
    resume: bool = False
    # per agent: stop at the last chunk boundary within this wall-clock budget (partial curve,
    # marked complete: false; --resume continues it)
    time_budget_s: float | None = None
    # read the curves of existing run directories (config.json + metrics JSONL) instead of training
    from_run: tuple[str, ...] | None = None
    # basename of the JSON and PNG written (agents already in the JSON are kept unless redone)
    name: str = "figure5"
    # device label (None: jax's first device when training, "unknown" with from_run)
    device: str | None = None
    # moving-average window (evaluation points) applied alike to every drawn curve
    smoothing_window: int = fig5.SMOOTHING_WINDOW


def pool_histories(histories: Sequence[list[dict]], names: Sequence[str]) -> list[dict]:
    """Per-chunk histories of several runs (``read_history``) side by side: per-seed lists
    concatenated, up to the shortest run's last chunk (a curve point has every seed). Raises
    ValueError when the runs evaluated at different steps."""
    n = min(len(h) for h in histories)
    pooled = []
    for i in range(n):
        rows = [h[i] for h in histories]
        if any(r["steps"] != rows[0]["steps"] for r in rows):
            got = {name: r["steps"] for name, r in zip(names, rows, strict=True)}
            raise ValueError(f"runs evaluated at different steps (chunk {i}): {got}")
        keys = [k for k in rows[0] if all(k in r for r in rows)]
        rec = {k: rows[0][k] for k in ("chunk", "steps")}
        for k in keys:
            if k not in ("chunk", "steps"):
                rec[k] = [v for r in rows for v in r[k]]
        pooled.append(rec)
    return pooled


def run_figure5(cfg: Figure5Config, log: Callable[[str], None] = print) -> dict:
    """Train (or read) each agent's runs, write ``<out>/<name>.json`` (SPEC §H keys) and ``.png``.

    Returns ``{"result": dict, "paths": {"json", "png"}}``.
    """
    from ebt_jax.train import HostConfig, Trainer, config_from_json, preset, read_history

    if cfg.smoothing_window < 1:
        raise ValueError("smoothing_window must be >= 1")
    if cfg.from_run:
        for d in cfg.from_run:
            if not os.path.exists(os.path.join(d, "config.json")):
                raise FileNotFoundError(f"{d}: no config.json (not an `ebt-jax train` run)")
    os.makedirs(cfg.out, exist_ok=True)
    json_path = os.path.join(cfg.out, f"{cfg.name}.json")
    result: dict = {"agents": {}}
    if os.path.exists(json_path):
        with open(json_path) as f:
            result = json.load(f)

    def labels(tcfg) -> dict:
        return dict(
            seeds=tcfg.num_seeds,
            eval_episodes=tcfg.eval_episodes,
            preset=infer_preset(tcfg),
            backend=tcfg.env.backend,
            walls=walls_of(tcfg),
            episode_length=tcfg.env.episode_length,
        )

    groups: dict[str, list] = {}  # runs of one agent pool their seeds into one curve
    for run_dir in cfg.from_run or ():
        with open(os.path.join(run_dir, "config.json")) as f:
            tcfg = config_from_json(f.read())
        history = read_history(run_dir, tcfg.num_seeds)
        if not history:
            raise ValueError(f"{run_dir}: no metrics JSONL for all {tcfg.num_seeds} seeds")
        groups.setdefault(tcfg.agent.name, []).append((run_dir, tcfg, history))
    for agent, runs in groups.items():
        history = pool_histories([h for _, _, h in runs], [d for d, _, _ in runs])
        bases = [t.seed for _, t, _ in runs]
        agree = [k for k in labels(runs[0][1]) if k != "seeds"]
        check_poolable([{**labels(t), "run_dir": d} for d, t, _ in runs], agree, bases)
        c = fig5.curve_arrays(history)
        walls_s = [float(h[-1]["wall_s"][0]) if "wall_s" in h[-1] else None for _, _, h in runs]
        one = len(runs) == 1
        result["agents"][agent] = fig5.entry(
            c,
            **{**labels(runs[0][1]), "seeds": sum(t.num_seeds for _, t, _ in runs)},
            run_dir=runs[0][0] if one else [d for d, _, _ in runs],
            base_seeds=bases,
            device=cfg.device or "unknown",
            wall_clock_s=walls_s[0] if one else walls_s,
            complete=all(int(c["steps"][-1]) == t.total_steps for _, t, _ in runs),
        )
    for agent in () if cfg.from_run else cfg.agents:
        host = HostConfig(out_dir=os.path.join(cfg.runs, f"figure5_{cfg.preset}_{agent}"))
        over: dict[str, Any] = dict(num_seeds=cfg.seeds)
        if cfg.total_steps is not None:
            over["total_steps"] = cfg.total_steps
        if cfg.num_envs is not None:
            over["num_envs"] = cfg.num_envs
        tcfg = preset(cfg.preset, agent, **over)
        if cfg.backend is not None:
            tcfg = dataclasses.replace(tcfg, env=dataclasses.replace(tcfg.env, backend=cfg.backend))
        device = cfg.device or device_kind()
        log(f"== {agent}: {tcfg.num_seeds} seeds x {tcfg.total_steps} steps, backend "
            f"{tcfg.env.backend}, device {device}")  # fmt: skip
        t0 = time.perf_counter()
        _, history = Trainer(tcfg, host, log=log).fit(
            resume=cfg.resume, time_budget_s=cfg.time_budget_s
        )
        wall = time.perf_counter() - t0
        c = fig5.curve_arrays(history)
        result["agents"][agent] = fig5.entry(
            c,
            **labels(tcfg),
            run_dir=host.out_dir,
            device=device,
            wall_clock_s=wall,
            complete=int(c["steps"][-1]) == tcfg.total_steps,
        )
        log(f"== {agent}: wall-clock {wall:.1f}s (compile included), best mean eval success "
            f"{np.max(c['success'].mean(1)):.2f}, final {c['success'].mean(1)[-1]:.2f}")  # fmt: skip
    result["smoothing"] = {
        "window": cfg.smoothing_window,
        "kind": "trailing moving average over evaluation points, applied to the PNG only, alike "
        "to every curve (mean and std of every agent); the JSON holds the raw statistics",
    }
    with open(json_path, "w") as f:
        json.dump(result, f, indent=1)
    png = fig5.plot(result, os.path.join(cfg.out, f"{cfg.name}.png"), cfg.smoothing_window)
    log(f"wrote {json_path} and {png}")
    return {"result": result, "paths": {"json": json_path, "png": png}}
