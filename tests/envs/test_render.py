"""The top-down maze picture used by the explanation tools."""

import jax
import jax.numpy as jnp
import matplotlib.image as mpimg
import numpy as np
import pytest
from matplotlib.figure import Figure

from ebt_jax.envs import PointMaze
from ebt_jax.envs.render import plot_maze, save_maze_png


@pytest.mark.parametrize("layout", ["u_maze", "s_maze"])
def test_picture_of_maze_with_trajectory_start_goal_and_rays(tmp_path, layout):
    env = PointMaze(layout=layout, backend="kinematic")
    step = jax.jit(env.step)
    s = env.reset(jax.random.PRNGKey(0), goal=jnp.asarray(env.eval_goal))
    traj = [np.asarray(s.obs[:3])]
    for a in jax.random.uniform(jax.random.PRNGKey(1), (30, 2), minval=-1, maxval=1):
        s = step(s, a.at[0].set(1.0))
        traj.append(np.asarray(s.obs[:3]))
    traj = np.array(traj)
    path = save_maze_png(
        str(tmp_path / f"{layout}.png"),
        env.maze,
        trajectory=traj,
        start=traj[0, :2],
        goal=env.eval_goal,
        sensor_rays_at=traj[-1],
        landmarks=env.maze.cell_centers,
        subgoals=traj[::10, :2] + 1.0,
        success_radius=2.5,
        title=layout,
    )
    img = mpimg.imread(path)
    assert img.shape[0] >= 300 and img.shape[1] >= 300
    # Walls, free space and the coloured overlays are all there: many distinct colours.
    colours = np.unique((img[..., :3] * 255).astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) > 50


def test_plot_maze_returns_axes_and_accepts_per_step_colours():
    env = PointMaze(backend="kinematic")
    ax = Figure().add_subplot()
    traj = np.stack([np.linspace(0, 8, 20), np.zeros(20)], 1)
    out = plot_maze(ax, env.maze, trajectory=traj, trajectory_colors=["red"] * 10 + ["blue"] * 10)
    assert out is ax
    assert ax.get_xlim() == (-6.0, 14.0) and ax.get_aspect() == 1.0
    assert len(ax.collections) == 1  # the per-segment coloured trajectory
