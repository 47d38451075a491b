"""Point Maze environments: HIGL's PointMaze-v1 as a batched MuJoCo MJX env (SPEC §B).

``from ebt_jax.envs import PointMaze``; ``env = PointMaze(layout="u_maze", backend="mjx")``.
Modules: ``maze`` (grid → wall boxes, clearance, rays, MJCF), ``point_maze`` (the env, both
backends), ``wrappers`` (vmap, auto-reset, evaluation), ``render`` (top-down pictures),
``reference`` (the same env stepped by MuJoCo C). Imports no other ebt_jax subpackage.
"""

from ebt_jax.envs.maze import LAYOUTS, SENSOR_ANGLES, Maze
from ebt_jax.envs.point_maze import KinematicState, PointMaze, PointMazeConfig, State
from ebt_jax.envs.render import plot_maze, save_maze_png
from ebt_jax.envs.wrappers import AutoResetWrapper, EvalWrapper, VmapWrapper

__all__ = [
    "LAYOUTS",
    "SENSOR_ANGLES",
    "AutoResetWrapper",
    "EvalWrapper",
    "KinematicState",
    "Maze",
    "PointMaze",
    "PointMazeConfig",
    "State",
    "VmapWrapper",
    "plot_maze",
    "save_maze_png",
]
