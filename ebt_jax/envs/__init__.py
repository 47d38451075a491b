"""Point Maze environments: HIGL's PointMaze-v1 as a batched MuJoCo MJX brax env (docs/design.md#envs).

``from ebt_jax.envs import PointMaze``; ``env = PointMaze(layout="u_maze", backend="mjx",
walls="higl")``. Modules: ``maze`` (grid → wall boxes, clearance, rays, MJCF), ``point_maze``
(the env, both backends and wall models; a ``brax.envs.Env``, so brax's wrappers apply),
``base`` (``GoalEnv``, the interface the trainer and agents are written against),
``registry`` (envs by name through brax's registry: ``"ebt_point_maze"``, ``"ebt_point_room"``),
``render`` (top-down pictures), ``reference``
(the same env stepped by MuJoCo C). Imports no other ebt_jax subpackage.
"""

from ebt_jax.envs.base import GoalEnv
from ebt_jax.envs.maze import LAYOUTS, SENSOR_ANGLES, WALL_MODES, Maze
from ebt_jax.envs.point_maze import (
    BRAX_NAME,
    GOAL_DIM,
    PointMaze,
    PointMazeConfig,
    PointState,
    State,
)
from ebt_jax.envs.registry import (
    OPEN_ROOM,
    ROOM_NAME,
    PointRoom,
    check_env_name,
    env_config,
    env_names,
    make_env,
    register_env,
)
from ebt_jax.envs.render import plot_maze, save_maze_png

__all__ = [
    "BRAX_NAME",
    "GOAL_DIM",
    "OPEN_ROOM",
    "ROOM_NAME",
    "GoalEnv",
    "PointRoom",
    "check_env_name",
    "env_config",
    "env_names",
    "make_env",
    "register_env",
    "LAYOUTS",
    "SENSOR_ANGLES",
    "WALL_MODES",
    "Maze",
    "PointMaze",
    "PointMazeConfig",
    "PointState",
    "State",
    "plot_maze",
    "save_maze_png",
]
