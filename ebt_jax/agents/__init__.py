"""The paper's agents: one interface (``types.Agent``), one registry (``registry.AGENTS``).

HIGL and HIGL Safe live in ``agents/higl``; EBT (the training EBT and the Fig. 3 execution tree)
in ``agents/ebt``. Every per-agent fact is an entry of ``registry.AGENTS``.
"""

from ebt_jax.agents.config import AgentConfig, PerfConfig
from ebt_jax.agents.registry import AGENTS, AgentEntry, agent_config, make_agent, register
from ebt_jax.agents.types import Agent, Episode

__all__ = [
    "AGENTS",
    "Agent",
    "AgentConfig",
    "AgentEntry",
    "Episode",
    "agent_config",
    "PerfConfig",
    "make_agent",
    "register",
]
