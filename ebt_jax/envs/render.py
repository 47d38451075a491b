"""Top-down matplotlib pictures of a maze: walls, trajectory, start, goal, rays, landmarks.

:func:`plot_maze` draws on a given axes and returns it, so explanation tools can layer their
own artists (graph paths, subtask colouring) on the same picture.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import tyro

from ebt_jax.envs.maze import LAYOUTS, SENSOR_ANGLES, Maze
from ebt_jax.envs.point_maze import PointMaze

DEFAULT_COLORS = {
    "wall": "#8c7355",
    "free": "#f7f4ee",
    "trajectory": "#1f5fbf",
    "start": "#2ca02c",
    "goal": "#d62728",
    "rays": "#ff7f0e",
    "landmarks": "#9467bd",
    "subgoals": "#17becf",
    "agent": "#1f5fbf",
}


def plot_maze(
    ax: Any,
    maze: Maze,
    trajectory: np.ndarray | None = None,
    start: np.ndarray | None = None,
    goal: np.ndarray | None = None,
    sensor_rays_at: np.ndarray | None = None,
    landmarks: np.ndarray | None = None,
    subgoals: np.ndarray | None = None,
    colors: Mapping[str, str] | None = None,
    trajectory_colors: Sequence[Any] | np.ndarray | None = None,
    success_radius: float | None = None,
    show_agent: bool = True,
    title: str | None = None,
) -> Any:
    """Draw ``maze`` top-down on matplotlib ``ax``; returns ``ax``.

    trajectory [T, 2] (or [T, ≥2], xy first) line; trajectory_colors [T] per-point colours
    (e.g. by active subtask) draw coloured segments instead; start / goal [2] markers (goal
    with a success-radius circle when success_radius is given); sensor_rays_at [3] = (x, y, θ)
    draws the 8 proximity rays to their analytic hits (clipped at the sensor range);
    landmarks [L, 2], subgoals [S, 2] scatter points; colors overrides DEFAULT_COLORS.
    """
    import matplotlib.patches as mpatches

    col = dict(DEFAULT_COLORS, **(colors or {}))
    (x0, y0), (x1, y1) = maze.bounds
    ax.add_patch(mpatches.Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=col["free"], zorder=0))
    for lo, hi in zip(maze.boxes_lo, maze.boxes_hi, strict=True):
        ax.add_patch(
            mpatches.Rectangle(
                (float(lo[0]), float(lo[1])),
                float(hi[0] - lo[0]),
                float(hi[1] - lo[1]),
                facecolor=col["wall"],
                edgecolor="none",
                zorder=1,
            )
        )
    if trajectory is not None:
        tr = np.asarray(trajectory, dtype=float)[:, :2]
        if trajectory_colors is not None:
            from matplotlib.collections import LineCollection

            seg = np.stack([tr[:-1], tr[1:]], axis=1)
            lc = LineCollection(seg, colors=list(trajectory_colors)[: len(seg)], linewidths=1.6)
            lc.set_zorder(3)
            ax.add_collection(lc)
        else:
            ax.plot(
                tr[:, 0], tr[:, 1], color=col["trajectory"], lw=1.4, zorder=3, label="trajectory"
            )
        if show_agent and len(tr):
            ax.add_patch(
                mpatches.Circle(
                    tuple(tr[-1]), maze.radius, facecolor=col["agent"], alpha=0.35, zorder=4
                )
            )
    if sensor_rays_at is not None:
        x, y, th = (float(v) for v in np.asarray(sensor_rays_at)[:3])
        ang = th + np.asarray(SENSOR_ANGLES)
        dist = np.asarray(maze.ray_distance(np.array([[x, y]] * 8, np.float32), ang))
        dist = np.minimum(dist, maze.sensor_range)
        for a, dd in zip(ang, dist, strict=True):
            ax.plot(
                [x, x + dd * np.cos(a)],
                [y, y + dd * np.sin(a)],
                color=col["rays"],
                lw=0.8,
                zorder=5,
            )
        ax.add_patch(mpatches.Circle((x, y), maze.radius, fill=False, color=col["rays"], zorder=5))
    if landmarks is not None:
        lm = np.asarray(landmarks, dtype=float).reshape(-1, 2)
        ax.scatter(
            lm[:, 0],
            lm[:, 1],
            s=28,
            marker="D",
            color=col["landmarks"],
            zorder=6,
            label="landmarks",
        )
    if subgoals is not None:
        sg = np.asarray(subgoals, dtype=float).reshape(-1, 2)
        ax.scatter(
            sg[:, 0], sg[:, 1], s=16, marker="x", color=col["subgoals"], zorder=6, label="subgoals"
        )
    if start is not None:
        s = np.asarray(start, dtype=float)
        ax.scatter([s[0]], [s[1]], s=70, marker="o", color=col["start"], zorder=7, label="start")
    if goal is not None:
        g = np.asarray(goal, dtype=float)
        ax.scatter([g[0]], [g[1]], s=110, marker="*", color=col["goal"], zorder=7, label="goal")
        if success_radius:
            ax.add_patch(
                mpatches.Circle(
                    tuple(g[:2]), success_radius, fill=False, ls="--", color=col["goal"], zorder=2
                )
            )
    bx0, by0 = maze.boxes_lo.min(0)
    bx1, by1 = maze.boxes_hi.max(0)
    ax.set_xlim(float(bx0), float(bx1))
    ax.set_ylim(float(by0), float(by1))
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    if title:
        ax.set_title(title)
    return ax


def maze_figure(maze: Maze, figsize=(5, 5), **kwargs) -> Any:
    """A matplotlib Figure (no pyplot state touched) of plot_maze(**kwargs) with a legend of
    the labelled artists."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    plot_maze(ax, maze, **kwargs)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    return fig


def save_maze_png(path: str, maze: Maze, figsize=(5, 5), dpi: int = 100, **kwargs) -> str:
    """Render :func:`maze_figure` to a PNG at ``path``; returns path."""
    maze_figure(maze, figsize, **kwargs).savefig(path, dpi=dpi)
    return path


@dataclasses.dataclass(frozen=True)
class RenderConfig:
    """A picture of every layout with a sample run."""

    # where the PNGs go (one per layout)
    out_dir: tyro.conf.Positional[str]
    # control steps of the sample run (forward at full speed, random turns)
    steps: int = 150


def render_layouts(cfg: RenderConfig) -> list[str]:
    """Write ``<out_dir>/<layout>.png`` for every layout of ``LAYOUTS``; returns the paths."""
    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in LAYOUTS:
        env = PointMaze(layout=name, backend="kinematic")
        step = jax.jit(env.step)
        s = env.reset(jax.random.PRNGKey(0), goal=jnp.asarray(env.eval_goal))
        traj = [np.asarray(s.obs[:3])]
        turns = jax.random.uniform(jax.random.PRNGKey(1), (cfg.steps,), minval=-0.6, maxval=0.6)
        for t in turns:
            s = step(s, jnp.stack([jnp.ones(()), t]))
            traj.append(np.asarray(s.obs[:3]))
        traj = np.array(traj)
        paths.append(
            save_maze_png(
                str(out / f"{name}.png"),
                env.maze,
                trajectory=traj,
                start=traj[0, :2],
                goal=env.eval_goal,
                sensor_rays_at=traj[-1],
                success_radius=env.config.success_radius,
                title=f"{name}: random run, start, goal, sensor rays",
            )
        )
    return paths


def main(argv: Sequence[str] | None = None) -> list[str]:
    """``python -m ebt_jax.envs.render OUT_DIR [--steps N]``."""
    paths = render_layouts(tyro.cli(RenderConfig, args=argv, description=RenderConfig.__doc__))
    print("\n".join(paths))
    return paths


if __name__ == "__main__":
    main()
