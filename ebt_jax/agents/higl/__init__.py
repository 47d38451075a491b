"""HIGL and HIGL Safe (docs/design.md#agents), split by role: ``types`` (state pytrees, converted configs),
``acting`` (execution-level functions and HIGL's acting step), ``learner`` (updates and HIGL's
episode-end schedule), ``agent`` (the agent interface over them)."""

from ebt_jax.agents.higl.agent import HIGLAgent, make_higl
from ebt_jax.agents.higl.types import GOAL_DIM, HIGLActor, HIGLConfigs, HIGLState, Schedule

__all__ = [
    "GOAL_DIM",
    "HIGLActor",
    "HIGLAgent",
    "HIGLConfigs",
    "HIGLState",
    "Schedule",
    "make_higl",
]
