"""The paper's agents (SPEC §E): one interface (``types.Agent``), one registry (``AGENTS``).

``higl`` and ``higl_safe`` live in ``agents/higl``; ``ebt`` is trained as ``higl_safe`` until
``agents/ebt`` adds its own entry to ``AGENTS``.
"""

from ebt_jax.agents.config import AgentConfig, agent_config
from ebt_jax.agents.registry import AGENTS, AgentEntry, make_agent
from ebt_jax.agents.types import Agent, Episode

__all__ = ["AGENTS", "Agent", "AgentConfig", "AgentEntry", "Episode", "agent_config", "make_agent"]
