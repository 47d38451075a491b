"""The agent registry: the one list of agent names (SPEC §E).

Adding an agent is one entry: ``AGENTS["name"] = AgentEntry(make=..., defaults=...)`` where
``make(train_config, env) -> Agent`` builds it once for a run and ``defaults`` are the
``AgentConfig`` field values that make it what it is.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any


@dataclasses.dataclass(frozen=True)
class AgentEntry:
    """How to build one named agent."""

    # make(train_config, env) -> an object implementing ebt_jax.agents.types.Agent
    make: Callable[[Any, Any], Any]
    # AgentConfig fields this agent sets (e.g. safe=True)
    defaults: dict = dataclasses.field(default_factory=dict)
    # how its episodes are executed, in evaluation during training and by default after it:
    # "policy" (HIGL's evaluation) or "tree" (the Fig. 3 execution EBT over its components)
    executor: str = "policy"
    # whether the Fig. 3 tree can execute its checkpoints (the safe agents' components)
    tree_executable: bool = False

    def __post_init__(self):
        if self.executor not in EXECUTORS:
            raise ValueError(f"executor must be one of {EXECUTORS}, got {self.executor!r}")
        if self.executor == "tree" and not self.tree_executable:
            raise ValueError("an agent executed by the tree must be tree_executable")


# How an agent's episodes can be executed (ebt_jax.agents.ebt.execute.EXECUTORS).
EXECUTORS = ("tree", "policy")


def _higl(cfg, env):
    from ebt_jax.agents.higl import make_higl

    return make_higl(cfg, env)


def _ebt(cfg, env):
    from ebt_jax.agents.ebt.training import make_ebt

    return make_ebt(cfg, env)


_SAFE = dict(safe=True, landmark_clearance=0.5)

AGENTS: dict[str, AgentEntry] = {
    "higl": AgentEntry(make=_higl),
    "higl_safe": AgentEntry(make=_higl, defaults=_SAFE, tree_executable=True),
    # higl_safe's components, trained by the training EBT (agents/ebt/training.py) and
    # executed by the Fig. 3 tree (its Fig. 5 curve is the tree's)
    "ebt": AgentEntry(make=_ebt, defaults=_SAFE, executor="tree", tree_executable=True),
}


def executor_of(name: str) -> str:
    """The executor of agent ``name``'s episodes ("policy" | "tree")."""
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; choose one of {tuple(AGENTS)}")
    return AGENTS[name].executor


def tree_agents() -> tuple[str, ...]:
    """The agents whose checkpoints the Fig. 3 tree executes."""
    return tuple(n for n, e in AGENTS.items() if e.tree_executable)


def make_agent(cfg, env):
    """The agent named by ``cfg.agent.name`` for run config ``cfg`` in ``env``."""
    name = cfg.agent.name
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; choose one of {tuple(AGENTS)}")
    return AGENTS[name].make(cfg, env)
