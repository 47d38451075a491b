"""Reading maze pictures back: where a point of the maze lies in a PNG, and which colour is there.

The picture's axes span the maze's outer wall boxes exactly (``plot_maze`` sets the limits to
them), so the bounding box of the wall-coloured pixels is the axes' data area: a point (x, y)
maps to a pixel linearly, with no knowledge of the figure's layout.
"""

from __future__ import annotations

import matplotlib.colors as mcolors
import matplotlib.image as mpimg
import numpy as np

from ebt_jax.envs.render import DEFAULT_COLORS


def rgb(colour) -> np.ndarray:
    """uint8 [3] of a matplotlib colour."""
    return (np.asarray(mcolors.to_rgb(colour)) * 255).round().astype(int)


def read_png(path) -> np.ndarray:
    """int [H, W, 3] RGB of a PNG (alpha dropped)."""
    return (mpimg.imread(path)[..., :3] * 255).round().astype(int)


def near(img: np.ndarray, colour, tol: int = 40) -> np.ndarray:
    """bool [H, W]: pixels within ``tol`` of ``colour`` on every channel."""
    return (np.abs(img - rgb(colour)) <= tol).all(-1)


class PixelMap:
    """Maze coordinates -> pixel (row, col) of a maze picture."""

    def __init__(self, img: np.ndarray, maze):
        rows, cols = np.nonzero(near(img, DEFAULT_COLORS["wall"], tol=6))
        assert len(rows), "no wall-coloured pixels: not a maze picture"
        self.r0, self.r1, self.c0, self.c1 = rows.min(), rows.max(), cols.min(), cols.max()
        (self.x0, self.y0), (self.x1, self.y1) = maze.boxes_lo.min(0), maze.boxes_hi.max(0)

    def __call__(self, xy) -> tuple[int, int]:
        x, y = float(xy[0]), float(xy[1])
        col = self.c0 + (x - self.x0) / (self.x1 - self.x0) * (self.c1 - self.c0)
        row = self.r1 - (y - self.y0) / (self.y1 - self.y0) * (self.r1 - self.r0)
        return int(round(row)), int(round(col))


def colour_at(img: np.ndarray, px: tuple[int, int], colour, radius: int = 2, tol: int = 40) -> bool:
    """Whether a pixel within ``radius`` of ``px`` has ``colour`` (lines are antialiased)."""
    r, c = px
    window = img[max(r - radius, 0) : r + radius + 1, max(c - radius, 0) : c + radius + 1]
    return bool(near(window, colour, tol).any())


def assert_episode_drawn(png, maze, records: list[dict], executor: str, k: int, goal) -> None:
    """``episode.png`` of ``ebt_jax.explain`` shows the recorded episode where it went: step n's
    segment of the path carries the colour of its subtask (tree: the landmark pursued; policy:
    the subgoal period n // k, tab10 in order of first appearance), and the goal its marker."""
    from matplotlib import colormaps

    img = read_png(png)
    at = PixelMap(img, maze)
    xy = np.array([records[0]["xy"]] + [r["next_xy"] for r in records])
    task = (
        [r["landmark"]["index"] for r in records]
        if executor == "tree"
        else [n // k for n in range(len(records))]
    )
    label = {t: i for i, t in enumerate(dict.fromkeys(task))}
    # markers drawn over the path (the subgoals the picture shows, the landmarks, start, goal and
    # the agent at the end), and how far they reach (maze units)
    if executor == "tree":
        shown = [r["subgoal"] for r in records if "SafeGetSG" in r["leaves"]]
        shown += [r["landmark"]["xy"] for r in records]
    else:
        shown = [r["subgoal"] for n, r in enumerate(records) if n % k == 0]
    marks = [(xy[0], 0.35), (xy[-1], 0.6), (np.asarray(goal), 0.45)]
    marks += [(np.asarray(p, float), 0.3) for p in shown]
    checked = 0
    for n in range(len(records)):
        mid = (xy[n] + xy[n + 1]) / 2
        if np.linalg.norm(xy[n + 1] - xy[n]) < 0.01 or any(
            np.linalg.norm(p - mid) < reach for p, reach in marks
        ):
            continue  # the agent did not move, or a marker covers the path here
        assert colour_at(img, at(mid), colormaps["tab10"](label[task[n]] % 10)), (
            f"step {n} at {mid}"
        )
        checked += 1
    # an episode that moved checks its path (one that stayed at its start has none to check)
    assert checked >= 1 or np.max(np.linalg.norm(xy - xy[0], axis=1)) < 0.6
    assert colour_at(img, at(goal), DEFAULT_COLORS["goal"])
