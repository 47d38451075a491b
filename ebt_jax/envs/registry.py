"""Envs by name: brax's registry (``brax.envs.register_environment`` / ``get_environment``).

A run names its env (``TrainConfig.env_name``) beside the env's config (``TrainConfig.env``);
:func:`make_env` builds it through brax's registry, so every env registered here is also
``brax.envs.get_environment(name, **fields)``. Registered: ``"ebt_point_maze"``
(:class:`~ebt_jax.envs.PointMaze`, HIGL's U-maze by default) and ``"ebt_point_room"``
(:class:`PointRoom`: the same point agent in one open room).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from brax import envs as brax_envs

from ebt_jax.envs.base import GoalEnv
from ebt_jax.envs.point_maze import BRAX_NAME, PointMaze, PointMazeConfig

# An open room on the U-maze's cell grid: 3 x 3 free cells, the start in a corner (x, y in
# [-2, 10] at scale 4), no inner walls.
OPEN_ROOM = (
    "11111",
    "1r001",
    "10001",
    "10001",
    "11111",
)
ROOM_NAME = "ebt_point_room"

# names registered through :func:`register_env`, in registration order
_REGISTERED: dict[str, type] = {}


class PointRoom(PointMaze):
    """The point agent of :class:`PointMaze` in :data:`OPEN_ROOM` (another layout by default)."""

    def __init__(self, layout: Any = OPEN_ROOM, **fields: Any):
        super().__init__(layout=layout, **fields)

    @classmethod
    def default_config(cls) -> PointMazeConfig:
        return PointMazeConfig(layout=OPEN_ROOM)


def register_env(name: str, env_class: type) -> None:
    """Register ``env_class`` (a :class:`GoalEnv` with ``from_config`` / ``default_config``)
    under ``name`` in brax's registry."""
    for method in ("from_config", "default_config"):
        if not callable(getattr(env_class, method, None)):
            raise TypeError(f"{env_class.__name__} has no {method}(): it cannot be a run's env")
    brax_envs.register_environment(name, env_class)
    _REGISTERED[name] = env_class


def env_names() -> tuple[str, ...]:
    """The envs a run may name."""
    return tuple(_REGISTERED)


def check_env_name(name: str) -> type:
    """The class registered as ``name``; ValueError naming the registered envs when none is."""
    if name not in _REGISTERED:
        raise ValueError(f"unknown env {name!r}; choose one of {env_names()}")
    return _REGISTERED[name]


def env_config(name: str, **overrides: Any):
    """The default config of env ``name`` with field ``overrides``."""
    return dataclasses.replace(check_env_name(name).default_config(), **overrides)


def make_env(name: str, config: Any) -> GoalEnv:
    """The env registered as ``name`` with ``config`` (its fields as constructor arguments)."""
    check_env_name(name)
    return brax_envs.get_environment(name, **dataclasses.asdict(config))


register_env(BRAX_NAME, PointMaze)
register_env(ROOM_NAME, PointRoom)
