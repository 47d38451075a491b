"""The agent registry: the one source of every per-agent fact.

Each entry of :data:`AGENTS` says how to build the agent (``make(train_config, env) -> Agent``),
what makes it what it is (its ``AgentConfig`` field values and config class), how a trained run
of it is executed (the executor, which checkpoints its Table I row may execute, whether the
execution tree may execute its checkpoints), whether it is shipped inside the package, its
display label and its row of the paper's Table I. The order of :data:`AGENTS` is the table
order. Everything else (presets, command lines, Table I, Fig. 5, sweeps, shipped agents) reads
these facts from here; adding an agent is one entry (:func:`register`) plus its package.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable, Iterable
from typing import Any, Literal

from ebt_jax.agents.config import AgentConfig

# How a trained run is executed: "policy" (the agent's own execution actions, HIGL's
# evaluation) or "tree" (the paper's Fig. 3 execution tree over the run's learned components).
EXECUTORS = ("policy", "tree")


@dataclasses.dataclass(frozen=True)
class AgentEntry:
    """Every fact about one named agent."""

    # make(train_config, env) -> an object implementing ebt_jax.agents.types.Agent, or its
    # "module:function" path, imported when the agent is first built (so that this table sits
    # below the agent packages, which read it)
    make: Callable[[Any, Any], Any] | str
    # how the agent is shown in tables and figures
    label: str
    # AgentConfig fields this agent sets (e.g. safe=True)
    defaults: dict = dataclasses.field(default_factory=dict)
    # its config class: AgentConfig or a subclass with the agent's own fields
    config: type = AgentConfig
    # how its runs are executed by default: "policy" or "tree"
    executor: Literal["policy", "tree"] = "policy"
    # trained agents whose checkpoints its Table I row may execute; () = its own only
    checkpoints: tuple[str, ...] = ()
    # the Fig. 3 execution tree may execute its checkpoints (it learns the tree's components)
    tree_executable: bool = False
    # a table row of this agent given no run executes this agent's run (one model, two rows)
    row_from: str | None = None
    # a trained file of it ships inside the package (ebt_jax/shipped/<name>.npz)
    shipped: bool = False
    # its row of the paper's Table I: {"violations"|"timesteps": {"mean","median","std"}}
    paper_row: dict | None = None

    def __post_init__(self):
        if self.executor not in EXECUTORS:
            raise ValueError(f"executor must be one of {EXECUTORS}, got {self.executor!r}")
        if isinstance(self.make, str) and self.make.count(":") != 1:
            raise ValueError(f"make must be a callable or 'module:function', got {self.make!r}")
        if not (isinstance(self.config, type) and issubclass(self.config, AgentConfig)):
            raise TypeError(f"config must be AgentConfig or a subclass, got {self.config!r}")
        if self.executor == "tree" and not self.tree_executable:
            raise ValueError("an agent executed by the tree must be tree_executable")


def _paper_row(violations: tuple, timesteps: tuple) -> dict:
    keys = ("mean", "median", "std")
    return {
        "violations": dict(zip(keys, violations, strict=True)),
        "timesteps": dict(zip(keys, timesteps, strict=True)),
    }


# The safe agents: the safety terms and proximity sensors, and components the Fig. 3 tree can
# execute (their rows may execute either one's checkpoint)
_SAFE_FACTS = dict(
    defaults=dict(safe=True, landmark_clearance=0.5),
    checkpoints=("higl_safe", "ebt"),
    tree_executable=True,
)

AGENTS: dict[str, AgentEntry] = {
    "higl": AgentEntry(
        make="ebt_jax.agents.higl:make_higl",
        label="HIGL",
        shipped=True,
        paper_row=_paper_row((8.1, 6.0, 7.45), (90.6, 95.0, 34.7)),
    ),
    "higl_safe": AgentEntry(
        make="ebt_jax.agents.higl:make_higl",
        label="HIGL Safe",
        shipped=True,
        **_SAFE_FACTS,
        paper_row=_paper_row((0.06, 0.0, 0.4), (112.3, 111.0, 33.2)),
    ),  # fmt: skip
    # HIGL Safe's components trained by the training EBT (agents/ebt/training.py), executed by
    # the Fig. 3 tree; without a run of its own its row executes the HIGL Safe run
    "ebt": AgentEntry(
        make="ebt_jax.agents.ebt.training:make_ebt",
        label="EBT",
        shipped=True,
        **_SAFE_FACTS,
        executor="tree",
        row_from="higl_safe",
        paper_row=_paper_row((0.01, 0.0, 0.17), (111.0, 113.0, 31.2)),
    ),  # fmt: skip
}

# Paper Table I: episodes per agent (500 for each of the five goals) and its significance note.
PAPER_EPISODES = 2500
PAPER_P_VALUES = "p < 0.001 (two-sample t-test) for higl vs higl_safe and higl vs ebt"


def register(name: str, entry: AgentEntry) -> None:
    """Add agent ``name``; refuses a name already taken or an entry naming unknown agents."""
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"agent names are identifiers, got {name!r}")
    if name in AGENTS:
        raise ValueError(f"agent {name!r} is already registered")
    known = set(AGENTS) | {name}
    named = set(entry.checkpoints) | ({entry.row_from} if entry.row_from else set())
    if named - known:
        raise ValueError(f"agent {name!r} names unknown agents {sorted(named - known)}")
    AGENTS[name] = entry


def check_agent(name: str) -> AgentEntry:
    """The entry of ``name``; ValueError naming the registered agents when there is none."""
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; choose one of {tuple(AGENTS)}")
    return AGENTS[name]


def agent_names() -> tuple[str, ...]:
    """Every registered agent, in table order."""
    return tuple(AGENTS)


def default_agent() -> str:
    """The agent a command trains when none is named: the first of the table."""
    return next(iter(AGENTS))


def row_checkpoints(name: str) -> tuple[str, ...]:
    """The trained agents whose checkpoints the Table I row of ``name`` may execute."""
    return check_agent(name).checkpoints or (name,)


def tree_agents() -> tuple[str, ...]:
    """The agents whose checkpoints the Fig. 3 execution tree may execute."""
    return tuple(n for n, e in AGENTS.items() if e.tree_executable)


def shipped_agents() -> tuple[str, ...]:
    """The agents shipped inside the package."""
    return tuple(n for n, e in AGENTS.items() if e.shipped)


def table_order(names: Iterable[str]) -> list[str]:
    """``names`` in table order (registered agents first, then any others alphabetically)."""
    names = list(names)
    return [n for n in AGENTS if n in names] + sorted(n for n in names if n not in AGENTS)


def paper_table1() -> dict:
    """The paper's Table I rows of the registered agents that have one."""
    rows = {n: e.paper_row for n, e in AGENTS.items() if e.paper_row is not None}
    return {"episodes": PAPER_EPISODES, "agents": rows, "p_values": PAPER_P_VALUES}


def agent_config(name: str, **overrides) -> AgentConfig:
    """The config of agent ``name``: its class with its defaults, then ``overrides``."""
    entry = check_agent(name)
    cfg = entry.config(**{"name": name, **entry.defaults, **overrides})
    cfg.validate()
    return cfg


def check_tree_agent(name: str) -> None:
    """ValueError unless a run of ``name`` can be executed by the Fig. 3 tree."""
    if name not in tree_agents():
        raise ValueError(
            f"the Fig. 3 tree executes {' or '.join(tree_agents())} checkpoints (the safe agents' "
            f"learned components); this run trained {name!r}: use the policy executor"
        )


def executor_of(name: str) -> str:
    """The executor of agent ``name``'s episodes ("policy" | "tree")."""
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; choose one of {tuple(AGENTS)}")
    return AGENTS[name].executor


def make_agent(cfg, env):
    """The agent named by ``cfg.agent.name`` for run config ``cfg`` in ``env``."""
    make = check_agent(cfg.agent.name).make
    if isinstance(make, str):
        module, function = make.split(":")
        make = getattr(importlib.import_module(module), function)
    return make(cfg, env)
