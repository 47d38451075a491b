"""The paper's agents: ``higl``, ``higl_safe`` and ``ebt`` share one trainer and differ by config (SPEC §E)."""

from ebt_jax.agents.config import AGENTS, AgentConfig, agent_config

__all__ = ["AGENTS", "AgentConfig", "agent_config"]
