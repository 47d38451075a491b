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
``ebt_jax.agents.ebt.evaluate_tree`` (same signature). Each row's executor, the checkpoints it
may execute and the run it falls back on are the agent's registry entry
(``ebt_jax.agents.registry``): HIGL and HIGL Safe rows use ``"policy"``, the EBT row ``"tree"``
on the HIGL Safe checkpoint (one trained model yields both rows) unless an EBT run is given.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal

import numpy as np

from ebt_jax import bt, evaluate
from ebt_jax.agents import ebt
from ebt_jax.agents.registry import (
    AGENTS,
    agent_names,
    paper_table1,
    row_checkpoints,
    table_order,
)
from ebt_jax.envs.maze import PHYSICS
from ebt_jax.evaluate import PAPER_GOALS
from ebt_jax.results import figure5 as fig5
from ebt_jax.results import protocol as proto
from ebt_jax.results import table1 as tab1
from ebt_jax.runs import (
    SHIPPED_PREFIX,
    LoadedRun,
    device_kind,
    infer_preset,
    load_run,
    load_shipped_run,
    load_source,
    on_backend,
    physics_of,
    run_config,
    run_labels,
    train_run,
    trained_agent,
    walls_of,
)
from ebt_jax.train import (
    HostConfig,
    Trainer,
    config_from_json,
    make_env,
    preset,
    read_history,
    split_source,
)
from ebt_jax.train.config import PRESETS
from ebt_jax.validation import check_int, check_real

__all__ = [  # the run loaders are re-exported: results code and its callers read runs here
    "SHIPPED_PREFIX",
    "LoadedRun",
    "device_kind",
    "infer_preset",
    "load_run",
    "load_shipped_run",
    "load_source",
    "on_backend",
    "run_config",
    "run_labels",
    "train_run",
    "walls_of",
]

PresetName = Literal[tuple(PRESETS)]
# Agent names on command lines: the registered agents (validated against the registry at run
# time, so an agent registered after import is accepted too).
AgentName = Literal[agent_names()]

# The name of a row's "+ shield" twin under Table1Config.shield: "<agent>_shield".
SHIELD_SUFFIX = "_shield"
# The name of a tree-executed row's twin under Table1Config.tree: "<agent>_tree_<stem>".
TREE_INFIX = "_tree_"
# Table I's files while rows are still being executed: "<name>_partial.*" (the rows so far; the
# complete table removes them), so a command stopped mid-way keeps the rows it finished.
PARTIAL_SUFFIX = "_partial"

Executor = Callable[..., dict]


def policy_executor(trainer, state, goals, episodes: int, seed: int) -> dict:
    """HIGL's evaluation (subgoal policy conditioned on the final goal): ``[G, S, E]`` report."""
    return evaluate.evaluate_trainer(trainer, state, goals, episodes=episodes, seed=seed)


def default_executors() -> dict[str, Executor]:
    """The executors by name (``ebt_jax.agents.registry.EXECUTORS``): ``"policy"`` is
    :func:`policy_executor`, ``"tree"`` the Fig. 3 tree (``ebt_jax.agents.ebt.evaluate_tree``)."""
    return {"policy": policy_executor, "tree": ebt.evaluate_tree}


def split_row_run(item: str, what: str = "RUN_DIR") -> tuple[str, str]:
    """``"AGENT=RUN_DIR"`` (or ``AGENT=<what>``) -> ``(agent, run_dir)``; ValueError when it has
    no ``=``."""
    agent, sep, run_dir = item.partition("=")
    if not sep or not agent or not run_dir:
        noun, example = ("run", "higl=runs/higl") if what == "RUN_DIR" else ("table", "higl=t.json")
        raise ValueError(f"a row's {noun} is AGENT={what} (e.g. {example}), got {item!r}")
    return agent, run_dir


def _tree_complexity(executor: str, program: bt.Program | None = None) -> dict | None:
    """{"nodes", "depth"} of the tree an executor runs (``program``, else Fig. 3 for "tree";
    None for "policy")."""
    if executor != "tree":
        return None
    return bt.complexity(ebt.execute.fig3_structure() if program is None else program)


def _common(values: Mapping[str, Any]):
    """One value when all agents agree, else the per-agent dict."""
    vals = list(values.values())
    return vals[0] if all(v == vals[0] for v in vals) else dict(values)


# ---- Table I ---------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Table1Config:
    """Table I: train (or load) each agent's run, execute it on the five goals, tabulate."""

    # rows of the table, in table order (default: every registered agent)
    agents: tuple[AgentName, ...] = agent_names()
    # trained runs of the rows, AGENT=RUN_DIR (RUN_DIR@best: its best evaluation's checkpoint);
    # several runs of one row pool their seeds; a row without one is trained with `preset` (or
    # executes the run of the agent its registry entry names, e.g. the EBT row the HIGL Safe run)
    run: tuple[str, ...] = ()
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
    # continue interrupted trainings from their checkpoints; with a protocol, also take the rows
    # an interrupted table of the same name finished from its rows-so-far files
    # (<out_dir>/<name>_partial.*), so only the rest are executed and the table is the one an
    # uninterrupted run writes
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
    # with --backend mjx: execute in this walls="higl" physics variant (envs.maze.PHYSICS) with
    # its own Newton caps, e.g. rk4_shared_contacts for runs recorded before the variants
    # (None: each run's own physics)
    physics: Literal[tuple(PHYSICS)] | None = None
    # a pre-registered protocol (ebt_jax.results.protocol.PROTOCOLS): its rows, its runs (each
    # checked against it), episodes, goals and evaluation key; run/shipped/preset unused
    protocol: str | None = None
    # where the protocol's runs live (None: the protocol's runs_root)
    protocol_runs_root: str | None = None
    # with a protocol: score the runs' best-evaluation checkpoints (the labelled secondary table)
    protocol_best: bool = False
    # rows already scored in an earlier table, ROW=TABLE_JSON (that table's JSON; its records
    # file beside it): read, not executed, e.g. a row whose runs were trained and executed on
    # another machine. Its goals, episodes per goal and evaluation key must be this table's and,
    # with a protocol, its labels the protocol's (seeds, budget, checkpoint, preset, physics);
    # with --shield, the row's "+ shield" twin is read from the same table (e.g. two partial
    # tables of one set of runs made into one)
    records_from: tuple[str, ...] = ()
    # add a row "<agent> + shield" for every row: the same runs and episode starts, every move
    # through the safety shield (ebt_jax.agents.ebt.shield), the only change
    shield: bool = False
    # a user-defined tree over the Fig. 3 leaves (BehaviorTree.CPP XML, as `ebt-jax evolve`
    # writes it): every tree-executed row gets a twin "<agent>_tree_<stem>" executed by it on
    # the same runs and episode starts; the files are <name>_tree_<stem>.* unless --name is given
    tree: str | None = None
    # a sentence saying how the table was made (e.g. a reduced episode count), kept in its JSON
    note: str | None = None

    def __post_init__(self):
        # one run (one earlier row) may be given as a plain string (Python callers)
        for name in ("run", "records_from"):
            if isinstance(getattr(self, name), str):
                object.__setattr__(self, name, (getattr(self, name),))

    def rows_from_records(self) -> dict[str, str]:
        """``{row: table JSON}`` of the rows read from earlier tables (``records_from``)."""
        return dict(split_row_run(item, "TABLE_JSON") for item in self.records_from)

    def row_runs(self, row: str) -> tuple[str, ...]:
        """The run directories given for `row` (empty: none given)."""
        return tuple(d for a, d in map(split_row_run, self.run) if a == row)

    def validate(self) -> None:
        """Fail before anything is compiled on options that cannot run."""
        if not self.agents or len(set(self.agents)) != len(self.agents):
            raise ValueError(f"agents must be distinct and non-empty, got {self.agents}")
        bad = [a for a in self.agents if a not in AGENTS]
        if bad:
            raise ValueError(f"unknown agents {bad}; choose from {agent_names()}")
        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}; choose from {tuple(PRESETS)}")
        for name in ("seeds", "episodes_per_goal"):
            check_int(name, getattr(self, name), low=1)
        if self.total_steps is not None:
            check_int("total_steps", self.total_steps, low=1)
        if not self.goals or any(len(g) != 2 for g in self.goals):
            raise ValueError(f"goals must be (x, y) pairs, got {self.goals}")
        rows = [split_row_run(item)[0] for item in self.run]
        unused = sorted(set(rows) - set(self.agents))
        if unused:
            raise ValueError(f"runs given for {unused}, which are not rows of the table")
        for row in dict.fromkeys(rows):
            given = [split_source(d)[0] for d in self.row_runs(row)]
            if len(set(given)) != len(given):
                raise ValueError(f"the {row} row names a run directory twice: {given}")
            for d in self.row_runs(row):
                self._check_run(row, d)
        if self.physics is not None and self.backend != "mjx":
            raise ValueError(f"--physics {self.physics} is MJX physics: add --backend mjx")
        read = [split_row_run(item, "TABLE_JSON")[0] for item in self.records_from]
        if len(set(read)) != len(read):
            raise ValueError(f"--records-from names a row twice: {read}")
        if set(read) - set(self.agents):
            raise ValueError(f"--records-from: {sorted(set(read) - set(self.agents))} are not rows")
        if set(read) & set(rows):
            raise ValueError(f"rows {sorted(set(read) & set(rows))} given both a run and records")
        if read and self.tree is not None:
            raise ValueError("rows read with --records-from get no tree twins: leave out --tree")
        if self.tree is not None:
            if not any(AGENTS[a].executor == "tree" for a in self.agents):
                raise ValueError(
                    f"--tree: no row of {list(self.agents)} is executed by the tree; add one of "
                    f"{[a for a, e in AGENTS.items() if e.executor == 'tree']}"
                )
            ebt.read_tree(self.tree)  # a bad tree file fails here, before anything is trained

    def _check_run(self, row: str, d: str) -> None:
        """Run directory `d` exists and trained an agent the `row` row can execute."""
        trained = trained_agent(d)  # RUN_DIR or RUN_DIR@best
        if trained not in row_checkpoints(row):
            raise ValueError(
                f"run {row}={d!r} trained {trained!r}; the {row} row executes a "
                f"{' or '.join(row_checkpoints(row))} checkpoint"
            )


# The labels that must agree between runs pooled in one row (the same experiment, other seeds).
POOLED_MUST_AGREE = (
    "agent_trained",
    "preset",
    "backend",
    "trained_backend",
    "physics",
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


def _read_table_json(path: str) -> dict:
    if not os.path.isfile(path):
        raise FileNotFoundError(f"--records-from: no table {path!r} (a table's .json)")
    with open(path) as f:
        return json.load(f)


def _table_row_label(table: Mapping, row: str, path: str) -> dict:
    if row not in table.get("runs", {}):
        raise ValueError(f"--records-from: table {path} has no row {row!r} (rows: "
                         f"{sorted(table.get('runs', {}))})")  # fmt: skip
    return dict(table["runs"][row])


def read_table_row(
    path: str, row: str, cfg: Table1Config, shield: bool = False
) -> tuple[dict, dict, dict | None]:
    """Row ``row`` of the table written at ``path`` (its JSON; the records file beside it):
    ``(records, labels, tree complexity)``, checked to be a row of the table ``cfg`` makes (the
    same goals, episodes per goal and evaluation key; its own runs executed as written, no user
    tree, and through the shield exactly when ``shield``, i.e. ``row`` is a "+ shield" twin).
    ValueError naming the first thing that differs."""
    table = _read_table_json(path)
    label = _table_row_label(table, row, path)
    for key in ("episodes_per_goal", "eval_seed"):
        if table.get(key) != getattr(cfg, key):
            raise ValueError(f"--records-from: {path} has {key} {table.get(key)!r}; this table "
                             f"{getattr(cfg, key)!r}")  # fmt: skip
    if "tree_file" in label:
        raise ValueError(f"--records-from: row {row} of {path} is a tree twin")
    if bool(label.get("shield")) != shield:
        raise ValueError(f"--records-from: row {row} of {path} was executed "
                         f"{'without' if shield else 'through'} the shield")  # fmt: skip
    if cfg.backend is not None and label["backend"] != cfg.backend:
        raise ValueError(f"--records-from: row {row} of {path} executed on {label['backend']}; "
                         f"this table on {cfg.backend}")  # fmt: skip
    recs, goals = tab1.load_records(os.path.join(os.path.dirname(path), table["records_file"]))
    if not np.array_equal(goals, np.asarray(cfg.goals, np.float32)):
        raise ValueError(f"--records-from: {path} was executed on goals {goals.tolist()}; this "
                         f"table on {list(cfg.goals)}")  # fmt: skip
    if row not in recs:
        raise ValueError(f"--records-from: the records of {path} have no row {row!r}")
    device = table["device"]
    label["device"] = device[row] if isinstance(device, dict) else device
    label["records_from"] = path
    return tab1.check_records(row, recs[row], len(goals)), label, table["agents"][row]["tree"]


# Labels in which a row and its "+ shield" twin differ: how each was executed.
EXECUTION_LABELS = ("shield", "executor_fn", "execution_wall_s", "device", "records_from")


def check_shield_twin(label: Mapping, twin: Mapping, row: str, path: str) -> None:
    """The "+ shield" twin read from ``path`` executed the same runs as its row: their labels
    agree but for how each was executed. ValueError naming the first label that differs."""
    for key in sorted((set(label) | set(twin)) - set(EXECUTION_LABELS)):
        if label.get(key) != twin.get(key):
            raise ValueError(f"--records-from: in {path}, row {row}{SHIELD_SUFFIX} has {key} "
                             f"{twin.get(key)!r}, row {row} {label.get(key)!r}")  # fmt: skip


def check_protocol_row(p: proto.Protocol, row: str, path: str, best: bool = False) -> None:
    """Row ``row`` of the table at ``path`` scored the protocol's runs of that row: the agent,
    preset, physics, walls, episode length, seeds, base seed, budget and checkpoint its labels
    record are the protocol's, and it was executed by the row's executor on the backend it
    trained on. ValueError naming the first label that differs."""
    label = _table_row_label(_read_table_json(path), row, path)
    agent = p.row_agent(row)
    cfg = p.config(agent)
    expected = {
        "agent_trained": agent,
        "preset": infer_preset(cfg),
        "physics": physics_of(cfg),
        "walls": walls_of(cfg),
        "episode_length": cfg.env.episode_length,
        "seeds": p.seeds,
        "base_seed": p.base_seed,
        "steps": p.total_steps,
        "checkpoint": "best" if best else p.checkpoint,
        "backend": cfg.env.backend,
        "trained_backend": cfg.env.backend,
        "executor": AGENTS[row].executor,
    }
    for key, value in expected.items():
        if label.get(key) != value:
            raise ValueError(f"protocol {p.name}: row {row} of {path} has {key} "
                             f"{label.get(key)!r} (protocol: {value!r})")  # fmt: skip


def partial_json(out_dir: str, name: str) -> str:
    """The JSON of table ``name``'s rows-so-far files (written while later rows execute)."""
    return tab1.table_paths(out_dir, f"{name}{PARTIAL_SUFFIX}")["json"]


def resumed_rows(
    cfg: Table1Config, name: str, rows: Sequence[str], log: Callable[[str], None] = print
) -> tuple[str, ...]:
    """``ROW=<partial JSON>`` for each of ``rows`` (not already read with ``records_from``) that
    the rows-so-far files of an interrupted table ``name`` hold, with its "+ shield" twin under
    --shield; none when there are no such files."""
    path = partial_json(cfg.out_dir, name)
    if not os.path.isfile(path):
        return ()
    if cfg.tree is not None:
        raise ValueError(f"--resume: rows read from {path} get no tree twins; leave out --tree "
                         "or move the rows-so-far files away")  # fmt: skip
    done = set(_read_table_json(path).get("runs", {}))
    given = cfg.rows_from_records()
    finished = [
        row
        for row in rows
        if row not in given and row in done and (not cfg.shield or row + SHIELD_SUFFIX in done)
    ]
    if finished:
        log(f"== resuming {path}: rows {', '.join(finished)} are read")
    return tuple(f"{row}={path}" for row in finished)


def protocol_table1(cfg: Table1Config, log: Callable[[str], None] = print) -> Table1Config:
    """The Table I config of ``cfg.protocol``: exactly its rows and runs (each checked against the
    protocol: a missing, mismatched or unfinished run is an error), episodes, goals and key."""
    if cfg.run or cfg.shipped:
        raise ValueError("table1 --protocol reads the protocol's runs: leave out --run/--shipped")
    p = proto.get(cfg.protocol, cfg.protocol_runs_root)
    suffix = "@best" if cfg.protocol_best else ""
    name = cfg.name
    if name == Table1Config.name:
        name = f"table1_{p.name}" + ("_best" if cfg.protocol_best else "")
    if cfg.resume:
        resumed = resumed_rows(cfg, name, [row for row, _ in p.rows], log)
        cfg = dataclasses.replace(cfg, records_from=cfg.records_from + resumed)
    read = cfg.rows_from_records()
    unknown = sorted(set(read) - {row for row, _ in p.rows})
    if unknown:
        raise ValueError(f"--records-from: {unknown} are not rows of protocol {p.name}")
    for row, path in read.items():
        check_protocol_row(p, row, path, cfg.protocol_best)
    runs = tuple(
        f"{row}={proto.check_run(p, agent)}{suffix}" for row, agent in p.rows if row not in read
    )
    log(f"== protocol {p.name}: {', '.join(runs + cfg.records_from)}")
    return dataclasses.replace(
        cfg,
        agents=tuple(row for row, _ in p.rows),
        run=runs,
        episodes_per_goal=p.episodes_per_goal,
        goals=p.goals,
        eval_seed=p.eval_seed,
        name=name,
        protocol=None,
    )


def run_table1(
    cfg: Table1Config,
    executors: Mapping[str, Executor | None] | None = None,
    log: Callable[[str], None] = print,
) -> dict:
    """Train or load each agent, execute it on ``cfg.goals``, write Table I; returns
    :func:`ebt_jax.results.table1.write_table1`'s ``{"table", "paths"}``.

    ``executors`` overrides :func:`default_executors` by name (``"policy"``, ``"tree"``).
    """
    # the user's own --records-from tables (a table resumed from its rows-so-far files is not one)
    given = {os.path.realpath(p) for p in cfg.rows_from_records().values()}
    if cfg.protocol is not None:
        cfg = protocol_table1(cfg, log)
    cfg.validate()
    program = None if cfg.tree is None else ebt.read_tree(cfg.tree)
    if cfg.tree is not None and cfg.name == Table1Config.name:
        cfg = dataclasses.replace(cfg, name=f"{cfg.name}{TREE_INFIX}{ebt.tree_stem(cfg.tree)}")
    partial = f"{cfg.name}{PARTIAL_SUFFIX}"
    own_partial = os.path.realpath(partial_json(cfg.out_dir, cfg.name))
    execs = {**default_executors(), **(executors or {})}
    goals = np.asarray(cfg.goals, np.float32)
    if not cfg.shipped:
        # a goal in a wall is refused before anything is trained or compiled
        make_env(preset(cfg.preset, cfg.agents[0])).check_goals(goals)

    runs: dict[str, list[LoadedRun]] = {}

    def get(agent: str) -> list[LoadedRun]:
        if agent in runs:
            return runs[agent]
        given = cfg.row_runs(agent)
        if not given and cfg.shipped:
            log(f"== {agent}: the shipped agent")
            runs[agent] = [load_shipped_run(agent, cfg.shipped_dir)]
        elif not given and AGENTS[agent].row_from is not None:
            runs[agent] = get(AGENTS[agent].row_from)
        elif given:
            runs[agent] = []
            for d in given:
                log(f"== {agent}: loading {d}")
                runs[agent].append(load_run(d))
                log(runs[agent][-1].read)
        else:
            run_dir = os.path.join(cfg.runs_dir, f"table1_{cfg.preset}_{agent}")
            log(f"== {agent}: training preset {cfg.preset}, {cfg.seeds} seeds -> {run_dir}")
            runs[agent] = [
                train_run(cfg.preset, agent, cfg.seeds, run_dir, cfg.total_steps, cfg.resume, log)
            ]
        return runs[agent]

    # rows of earlier tables read (and checked against this one) before anything is loaded
    records, labels, trees = {}, {}, {}
    for base, path in cfg.rows_from_records().items():
        twin = f"{base}{SHIELD_SUFFIX}"
        resumed = os.path.realpath(path) == own_partial and own_partial not in given
        for name in [base, twin] if cfg.shield else [base]:
            records[name], labels[name], trees[name] = read_table_row(path, name, cfg, name == twin)
            log(f"== {name}: {records[name]['success'].size} episodes read from {path}")
            if resumed:  # a row this table executed before it was stopped: its labels as written
                labels[name] = _table_row_label(_read_table_json(path), name, path)
        if cfg.shield:
            check_shield_twin(labels[base], labels[twin], base, path)
    device = cfg.device or device_kind()
    # every row's runs loaded, moved and checked (goals, pooling) before any is executed
    executed = [a for a in cfg.agents if a not in records]
    rows = {a: [on_backend(r, cfg.backend, cfg.physics) for r in get(a)] for a in executed}
    merged = {a: merge_run_labels([run_labels(r) for r in rs]) for a, rs in rows.items()}
    for rs in rows.values():
        for run in rs:
            run.trainer.env.check_goals(goals)
    # (row name, agent, executor name, shielded, user tree)
    jobs = [(agent, agent, AGENTS[agent].executor, False, None) for agent in executed]
    if program is not None:
        stem = ebt.tree_stem(cfg.tree)
        jobs += [
            (f"{agent}{TREE_INFIX}{stem}", agent, "tree", False, program)
            for agent in cfg.agents
            if AGENTS[agent].executor == "tree"
        ]
    if cfg.shield:
        jobs += [(f"{n}{SHIELD_SUFFIX}", a, e, True, p) for n, a, e, _, p in jobs]

    def write(name: str, pending: Sequence[str] = ()) -> dict:
        meta = {
            "device": _common({a: v["device"] for a, v in labels.items()}),
            "seeds": _common({a: v["seeds"] for a, v in labels.items()}),
            "episodes_per_goal": cfg.episodes_per_goal,
            **{k: _common({a: v[k] for a, v in labels.items()}) for k in ("preset", "steps", "backend", "physics", "walls")},
            "eval_seed": cfg.eval_seed,
            **({} if cfg.note is None else {"note": cfg.note}),
            **({"pending": list(pending)} if pending else {}),
            "runs": labels,
        }  # fmt: skip
        order = table_order(records)
        recs, done = {a: records[a] for a in order}, {a: trees[a] for a in order}
        return tab1.write_table1(cfg.out_dir, recs, goals, meta, name, paper_table1(), done)

    for i, (name, agent, exec_name, shielded, tree) in enumerate(jobs):
        if tree is not None:
            fn = ebt.tree_executor(tree, shield=shielded)
        elif shielded:
            fn = ebt.shielded_executor(exec_name)
        else:
            fn = execs[exec_name]
        reports, wall = [], 0.0
        for run in rows[agent]:
            t0 = time.perf_counter()
            reports.append(fn(run.trainer, run.state, goals, cfg.episodes_per_goal, cfg.eval_seed))
            wall += time.perf_counter() - t0
        records[name] = tab1.records_from_report(pool_reports(reports))
        labels[name] = {
            **merged[agent],
            "shield": shielded,
            "executor": exec_name,
            "executor_fn": f"{fn.__module__}.{getattr(fn, '__qualname__', repr(fn))}",
            "execution_wall_s": wall,
            "device": device,
        }
        if tree is not None:
            labels[name]["tree_file"] = cfg.tree
            labels[name]["label"] = f"{AGENTS[agent].label} (tree: {ebt.tree_stem(cfg.tree)})"
        trees[name] = _tree_complexity(exec_name, tree)
        r = tab1.row(records[name])
        log(f"== {name}: {records[name]['success'].size} episodes ({exec_name}) in {wall:.1f}s: "
            f"success {r['success_rate']:.3f}, violations {r['violations']['mean']:.3f}")  # fmt: skip
        if i + 1 < len(jobs):  # the rows so far, kept should a later row not finish
            write(partial, pending=[job[0] for job in jobs[i + 1 :]])
    out = write(cfg.name)
    partial_paths = tab1.table_paths(cfg.out_dir, partial)
    if own_partial not in given:  # a partial the user read with --records-from is kept
        for path in partial_paths.values():
            if os.path.exists(path):
                os.remove(path)
    log(f"wrote {', '.join(out['paths'].values())}")
    return out


# ---- Fig. 5 ----------------------------------------------------------------------------------


def curve_name(tcfg) -> str:
    """The key of a run's Fig. 5 curve: its agent's name, ``"<agent>_shield"`` for a run trained
    with the safety shield (``agent.shield``), so the two train side by side as two curves."""
    return tcfg.agent.name + (SHIELD_SUFFIX if tcfg.agent.shield else "")


def curve_labels() -> dict[str, str]:
    """The legend's name of every curve key :func:`curve_name` gives (the registry's labels)."""
    labels = {name: entry.label for name, entry in AGENTS.items()}
    return {**labels, **{f"{n}{SHIELD_SUFFIX}": f"{lab} + shield" for n, lab in labels.items()}}


@dataclasses.dataclass(frozen=True)
class Figure5Config:
    """Fig. 5: training curves (eval success on (0, 8) and violations), mean ± std over seeds."""

    # agents to train (ignored with from_run)
    agents: tuple[AgentName, ...] = agent_names()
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
    # a pre-registered protocol: the curves of exactly its trained runs (each checked against it)
    protocol: str | None = None
    # where the protocol's runs live (None: the protocol's runs_root)
    protocol_runs_root: str | None = None
    # a sentence saying how the curves were made (e.g. a reduced preset), kept in the JSON
    note: str | None = None

    def validate(self) -> None:
        """Fail before anything is trained on options that cannot run (``ConfigError``)."""
        for name in ("seeds", "smoothing_window"):
            check_int(name, getattr(self, name), low=1)
        for name in ("total_steps", "num_envs"):
            if getattr(self, name) is not None:
                check_int(name, getattr(self, name), low=1)
        if self.time_budget_s is not None:
            check_real("time_budget_s", self.time_budget_s, low=0)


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
    """Train (or read) each agent's runs, write ``<out>/<name>.json`` (docs/design.md#results keys) and ``.png``.

    Returns ``{"result": dict, "paths": {"json", "png"}}``.
    """
    if cfg.protocol is not None:
        if cfg.from_run:
            raise ValueError("figure5 --protocol reads the protocol's runs: leave out --from-run")
        p = proto.get(cfg.protocol, cfg.protocol_runs_root)
        name = cfg.name if cfg.name != Figure5Config.name else f"figure5_{p.name}"
        runs = tuple(proto.check_run(p, a) for a in p.trained)
        cfg = dataclasses.replace(cfg, from_run=runs, name=name, protocol=None)
    cfg.validate()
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
        groups.setdefault(curve_name(tcfg), []).append((run_dir, tcfg, history))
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
    if cfg.note is not None:
        result["note"] = cfg.note
    result["smoothing"] = {
        "window": cfg.smoothing_window,
        "kind": "trailing moving average over evaluation points, applied to the PNG only, alike "
        "to every curve (mean and std of every agent); the JSON holds the raw statistics",
    }
    with open(json_path, "w") as f:
        json.dump(result, f, indent=1)
    png = fig5.plot(
        result, os.path.join(cfg.out, f"{cfg.name}.png"), cfg.smoothing_window, None, curve_labels()
    )
    log(f"wrote {json_path} and {png}")
    return {"result": result, "paths": {"json": json_path, "png": png}}
