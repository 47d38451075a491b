"""The environment interface the trainer, the agents and evaluation are written against.

An env is a ``brax.envs.Env`` (so brax's wrappers apply) over goal-conditioned episodes with a
safety verdict: it samples training goals, checks given goals on the host, judges violations
and unsafe subgoals, and exposes its maze for landmarks, clearance and pictures. Envs are built
by name from brax's registry (:mod:`ebt_jax.envs.registry`); :class:`~ebt_jax.envs.PointMaze`
and its layouts implement this protocol.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import jax
import numpy as np

from ebt_jax.envs.maze import Maze


@runtime_checkable
class GoalEnv(Protocol):
    """A goal-conditioned brax env with a safety verdict (shapes unbatched; vmap adds the batch)."""

    # the env's frozen config (every field a run field, recorded in config.json)
    config: Any
    # the maze: walls, clearance, free-space tests, sampling, pictures
    maze: Maze
    # the training evaluation goal [goal_size]
    eval_goal: np.ndarray

    @classmethod
    def from_config(cls, config: Any) -> GoalEnv:
        """The env of ``config`` (the evaluation env is this with ``terminate_on_success``)."""
        ...

    @property
    def observation_size(self) -> int: ...

    @property
    def action_size(self) -> int: ...

    @property
    def goal_size(self) -> int: ...

    @property
    def episode_length(self) -> int: ...

    def reset(self, rng: jax.Array, goal: jax.Array | None = None) -> Any:
        """A fresh episode towards ``goal`` (None: a sampled training goal); a brax ``State``."""
        ...

    def step(self, state: Any, action: jax.Array) -> Any: ...

    def violation(self, state: Any) -> jax.Array:
        """1.0 when ``state`` is a safety violation, else 0.0 (float32 [])."""
        ...

    def subgoal_unsafe(self, xy: jax.Array) -> jax.Array:
        """1.0 where the subgoal position ``xy [..., 2]`` is unsafe."""
        ...

    def keeps_delta(self, xy: jax.Array) -> jax.Array:
        """True where ``xy [..., 2]`` keeps the landmark clearance from every wall."""
        ...

    def clearance(self, xy: jax.Array) -> jax.Array:
        """Distance of ``xy [..., 2]`` to the nearest wall."""
        ...

    def achieved_goal(self, obs: jax.Array) -> jax.Array:
        """The goal-space position ``[..., goal_size]`` of observations ``obs [..., O]``."""
        ...

    def check_goals(self, goals: Any) -> np.ndarray:
        """``goals [G, goal_size]`` as float32; ValueError for one outside the env or in a wall."""
        ...

    def sample_goal(self, key: jax.Array) -> jax.Array: ...
