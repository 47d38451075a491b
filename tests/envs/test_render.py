"""The top-down maze picture used by the explanation tools."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _pictures import PixelMap, colour_at, near, read_png
from matplotlib.figure import Figure

from ebt_jax.envs import PointMaze
from ebt_jax.envs.maze import SENSOR_ANGLES
from ebt_jax.envs.render import DEFAULT_COLORS, maze_figure, plot_maze


@pytest.mark.parametrize("layout", ["u_maze", "s_maze"])
def test_picture_shows_the_episode_where_it_went(tmp_path, layout):
    env = PointMaze(layout=layout, backend="kinematic")
    step = jax.jit(env.step)
    s = env.reset(jax.random.PRNGKey(0), goal=jnp.asarray(env.eval_goal))
    traj = [np.asarray(s.obs[:3])]
    for a in jax.random.uniform(jax.random.PRNGKey(1), (30, 2), minval=-1, maxval=1):
        s = step(s, a.at[0].set(1.0))
        traj.append(np.asarray(s.obs[:3]))
    traj = np.array(traj)
    subgoals = traj[::10, :2] + 1.0
    fig = maze_figure(
        env.maze,
        trajectory=traj,
        start=traj[0, :2],
        goal=env.eval_goal,
        landmarks=env.maze.cell_centers,
        subgoals=subgoals,
        success_radius=2.5,
        title=layout,
    )
    ax = fig.axes[0]
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert sorted(legend) == ["goal", "landmarks", "start", "subgoals", "trajectory"]
    path = str(tmp_path / f"{layout}.png")
    fig.savefig(path, dpi=100)
    img = read_png(path)
    at = PixelMap(img, env.maze)
    blue = DEFAULT_COLORS["trajectory"]
    # every step of the episode is drawn in the trajectory's colour where the agent was ...
    markers = np.concatenate([env.maze.cell_centers, subgoals, traj[:1, :2]])
    mids = (traj[3:-3, :2] + traj[4:-2, :2]) / 2
    mids = [p for p in mids if np.min(np.linalg.norm(markers - p, axis=1)) > 0.6]
    assert len(mids) >= 10
    assert all(colour_at(img, at(p), blue) for p in mids)
    # ... and nowhere else: trajectory-coloured pixels (outside the legend) lie on the path
    rows, cols = np.nonzero(near(img, blue, tol=40))
    box = ax.get_legend().get_window_extent()
    height = img.shape[0]
    outside = ~((cols >= box.x0) & (cols <= box.x1) & (rows >= height - box.y1) & (rows <= height - box.y0))  # fmt: skip
    dense = np.stack([np.interp(np.linspace(0, len(traj) - 1, 2000), np.arange(len(traj)), traj[:, d]) for d in (0, 1)], 1)  # fmt: skip
    path_px = np.array([at(p) for p in dense])
    far = [
        np.min(np.abs(path_px - (r, c)).max(1))
        for r, c in zip(rows[outside], cols[outside], strict=True)
    ]
    assert len(far) > 0 and max(far) <= 3
    # the markers are where they belong
    assert colour_at(img, at(traj[0, :2]), DEFAULT_COLORS["start"])
    assert colour_at(img, at(env.eval_goal), DEFAULT_COLORS["goal"])
    others = np.concatenate([subgoals, traj[:, :2], np.asarray(env.eval_goal)[None]])
    alone = [c for c in env.maze.cell_centers if np.min(np.linalg.norm(others - c, axis=1)) > 1]
    assert alone and all(colour_at(img, at(c), DEFAULT_COLORS["landmarks"]) for c in alone)
    # a point of the free space far from the path is background
    free = [
        c
        for c in env.maze.cell_centers + 1.0
        if np.min(np.linalg.norm(traj[:, :2] - c, axis=1)) > 3
    ]
    assert free and not any(colour_at(img, at(c), blue) for c in free)


def test_sensor_rays_end_at_the_walls(tmp_path):
    env = PointMaze(backend="kinematic")
    pose = np.array([8.0, 4.0, 0.3], np.float32)  # in the U-maze's right corridor
    path = str(tmp_path / "rays.png")
    maze_figure(env.maze, sensor_rays_at=pose).savefig(path, dpi=100)
    img = read_png(path)
    at = PixelMap(img, env.maze)
    angles = pose[2] + np.asarray(SENSOR_ANGLES)
    dist = np.asarray(env.maze.ray_distance(np.repeat(pose[None, :2], 8, 0), angles))
    rays = DEFAULT_COLORS["rays"]
    for a, d in zip(angles, np.minimum(dist, env.maze.sensor_range), strict=True):
        u = np.array([np.cos(a), np.sin(a)])
        assert colour_at(img, at(pose[:2] + 0.6 * d * u), rays)  # drawn along the ray ...
        if d < env.maze.sensor_range - 1:  # ... and not through the wall it hits
            assert not colour_at(img, at(pose[:2] + (d + 0.8) * u), rays)


def test_plot_maze_returns_axes_and_accepts_per_step_colours():
    env = PointMaze(backend="kinematic")
    ax = Figure().add_subplot()
    traj = np.stack([np.linspace(0, 8, 20), np.zeros(20)], 1)
    out = plot_maze(ax, env.maze, trajectory=traj, trajectory_colors=["red"] * 10 + ["blue"] * 10)
    assert out is ax
    assert ax.get_xlim() == (-6.0, 14.0) and ax.get_aspect() == 1.0
    assert len(ax.collections) == 1  # the per-segment coloured trajectory
