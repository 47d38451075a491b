"""Point Maze environments: HIGL's PointMaze-v1 as a batched MuJoCo MJX env (SPEC §B).

``from ebt_jax.envs import PointMaze``; ``env = PointMaze(layout="u_maze", backend="mjx")``.
This package imports no other ebt_jax subpackage.
"""

from ebt_jax.envs.maze import LAYOUTS, SENSOR_ANGLES, Maze
from ebt_jax.envs.point_maze import KinematicState, PointMaze, PointMazeConfig, State

__all__ = [
    "LAYOUTS",
    "SENSOR_ANGLES",
    "KinematicState",
    "Maze",
    "PointMaze",
    "PointMazeConfig",
    "State",
]
