"""Maze geometry: a grid of wall/free cells and a scale → wall boxes, exact clearance, MJCF.

A layout is a list of equal-length strings, row ``i`` of the grid, with ``1`` = wall cell,
``0`` = free cell and ``r`` = the free cell where the agent starts. Cell ``(i, j)`` is centred
at ``(scale·(j − j_r), scale·(i − i_r))`` for the start cell ``(i_r, j_r)`` (rows grow with y),
so HIGL's U-maze (scale 4) puts cell ``(i, j)`` at ``(4j − 4, 4i − 4)`` and the start at the
origin. Wall cells are merged greedily into few axis-aligned boxes (fewer MJX contact pairs).

Everything the environment needs on device (clearance, free-space tests, ray casts, sampling)
is a pure jnp function of constant arrays held by :class:`Maze`; host-side checks raise
``ValueError`` before anything is compiled.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

# HIGL's PointMaze-v1 U-maze (docs/design.md#envs); rows are y, columns x.
U_MAZE = (
    "11111",
    "1r001",
    "11101",
    "10001",
    "11111",
)

# An S-shaped maze on the same cell grid: three corridors joined at alternating ends.
S_MAZE = (
    "1111111",
    "1r00001",
    "1111101",
    "1000001",
    "1011111",
    "1000001",
    "1111111",
)

LAYOUTS: dict[str, tuple[str, ...]] = {"u_maze": U_MAZE, "s_maze": S_MAZE}

AGENT_RADIUS = 0.5  # HIGL's point: a sphere of radius 0.5
SENSOR_RANGE_CELLS = 3.0  # proximity range = 3 × scale (12 for the U-maze)
# Ray directions relative to the heading, counter-clockwise: π/8, 3π/8, …, 15π/8 (= −π/8).
SENSOR_ANGLES = tuple((2 * k + 1) * math.pi / 8 for k in range(8))
# Wall models (docs/design.md#envs): "higl" = HIGL's PointMaze-v1 step (teleport, centre-in-wall revert);
# "contact" = frictionless push-out, the body slides along walls.
WALL_MODES = ("higl", "contact")
# the wall model of HIGL's PointMaze-v1 (and of the paper)
HIGL_WALLS = WALL_MODES[0]
# HIGL's floor is at z = 0, touching the sphere at distance exactly 0, where whether MuJoCo
# counts the contact (and its friction, the only damping) hangs on the rounding of the heading's
# rotation, differently in float32 (MJX) and float64 (C). Raised this much ("merged" physics),
# the contact is always on in both; its position term (stiffness × 1e-4) is negligible next to
# the friction.
FLOOR_Z = 1e-4


@dataclasses.dataclass(frozen=True)
class Physics:
    """One MJCF variant of HIGL's ``point.xml`` + ``maze_env.py`` model (``walls="higl"``)."""

    # one 4×4 box per wall cell (HIGL's maze_env) instead of the merged rectangles
    cell_boxes: bool
    # floor plane height (HIGL: 0, touching the sphere); None: no floor
    floor_z: float | None
    # MuJoCo integrator (HIGL: RK4)
    integrator: str
    # Newton solver caps: iterations, line-search iterations (MuJoCo's defaults: 100, 50)
    iterations: int
    ls_iterations: int
    # "mjx": mjx.step; "shared_contacts": RK4 whose stages share the step's contacts, each
    # stage's constraint problem solved by `iterations` dense Newton steps (envs.point_physics)
    solver: str = "mjx"


# The HIGL wall model's physics variants, scored against MuJoCo C on "exact" by
# benchmarks/physics_fidelity.py (see README, "Physics").
PHYSICS: dict[str, Physics] = {
    # HIGL's model as it is: 18 cell boxes, floor at z = 0, RK4, MuJoCo's default solver
    "exact": Physics(True, 0.0, "RK4", 100, 50),
    # the same model, one Newton iteration (4 line-search steps) per RK4 stage
    "newton1": Physics(True, 0.0, "RK4", 1, 4),
    # the same, without the floor (whose friction the rounding switches on and off)
    "newton1_nofloor": Physics(True, None, "RK4", 1, 4),
    # merged wall rectangles, floor raised by FLOOR_Z (friction always on), Newton caps 10 / 10
    "merged": Physics(False, FLOOR_Z, "RK4", 10, 10),
    # Euler instead of RK4 (a quarter of the stages), one Newton iteration, no floor
    "euler_newton1": Physics(True, None, "Euler", 1, 4),
    # RK4 whose four stages share the contacts found at the step's start, each stage's
    # constraint problem solved to convergence (4 dense Newton steps), no floor
    "rk4_shared_contacts": Physics(True, None, "RK4", 4, 4, solver="shared_contacts"),
}
# Height of the agent's centre (and of its rays) in each wall model's MJCF.
RAY_Z = {"higl": 0.5, "contact": 0.0}


def parse_grid(layout: Sequence[str] | np.ndarray) -> tuple[np.ndarray, tuple[int, int]]:
    """Validate a layout; returns (walls bool [H, W], start cell (i, j)).

    Raises ValueError naming the problem: ragged rows, unknown characters, no/several start
    cells, a border that is not all wall, a start that is a wall, disconnected free space.
    """
    if isinstance(layout, str):
        raise TypeError("layout grid must be a sequence of row strings, not one string")
    rows = [str(r) for r in layout] if not isinstance(layout, np.ndarray) else None
    if rows is None:
        arr = np.asarray(layout)
        if arr.ndim != 2:
            raise ValueError(f"maze grid must be 2-D, got shape {arr.shape}")
        rows = ["".join(str(int(v)) if str(v) in "01" else str(v) for v in row) for row in arr]
    if len(rows) < 3:
        raise ValueError(f"maze grid needs at least 3 rows, got {len(rows)}")
    width = len(rows[0])
    for i, r in enumerate(rows):
        if len(r) != width:
            raise ValueError(f"maze grid row {i} has length {len(r)}, expected {width}: {r!r}")
        bad = set(r) - set("01r")
        if bad:
            raise ValueError(f"maze grid row {i} has unknown cell characters {sorted(bad)}: {r!r}")
    if width < 3:
        raise ValueError(f"maze grid needs at least 3 columns, got {width}")
    starts = [(i, j) for i, r in enumerate(rows) for j, c in enumerate(r) if c == "r"]
    if len(starts) != 1:
        raise ValueError(f"maze grid needs exactly one start cell 'r', found {len(starts)}")
    walls = np.array([[c == "1" for c in r] for r in rows], dtype=bool)
    border = np.concatenate([walls[0], walls[-1], walls[:, 0], walls[:, -1]])
    if not border.all():
        raise ValueError("maze grid border must be all walls ('1') so the agent is enclosed")
    # Free space must be one connected region, else some goals are unreachable by design.
    free = ~walls
    seen = np.zeros_like(free)
    queue = deque([starts[0]])
    seen[starts[0]] = True
    while queue:
        i, j = queue.popleft()
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            a, b = i + di, j + dj
            if free[a, b] and not seen[a, b]:
                seen[a, b] = True
                queue.append((a, b))
    if (free & ~seen).any():
        i, j = np.argwhere(free & ~seen)[0]
        raise ValueError(f"maze free cell ({i}, {j}) is not connected to the start cell")
    return walls, starts[0]


def merge_wall_cells(walls: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Greedy cover of wall cells by disjoint rectangles; returns [(i0, j0, i1, j1)] inclusive."""
    todo = walls.copy()
    rects = []
    h, w = walls.shape
    for i in range(h):
        for j in range(w):
            if not todo[i, j]:
                continue
            j1 = j
            while j1 + 1 < w and todo[i, j1 + 1]:
                j1 += 1
            i1 = i
            while i1 + 1 < h and todo[i1 + 1, j : j1 + 1].all():
                i1 += 1
            todo[i : i1 + 1, j : j1 + 1] = False
            rects.append((i, j, i1, j1))
    return rects


@dataclasses.dataclass(frozen=True, eq=False)
class Maze:
    """A maze's geometry as constant arrays; all array methods are jit/vmap-able.

    Attributes: ``walls`` bool [H, W]; ``start_cell`` (i, j); ``scale`` cell size;
    ``boxes_lo`` / ``boxes_hi`` float32 [B, 2] wall box corners; ``radius`` agent radius.
    """

    name: str
    walls: np.ndarray
    start_cell: tuple[int, int]
    scale: float
    boxes_lo: np.ndarray
    boxes_hi: np.ndarray
    radius: float = AGENT_RADIUS

    @classmethod
    def from_layout(
        cls, layout: str | Sequence[str] = "u_maze", scale: float = 4.0, name: str | None = None
    ) -> Maze:
        """Build from a layout name in ``LAYOUTS`` or a grid of row strings."""
        if isinstance(layout, str):
            if layout not in LAYOUTS:
                raise ValueError(f"unknown maze layout {layout!r}; known: {sorted(LAYOUTS)}")
            name = name or layout
            layout = LAYOUTS[layout]
        if not (
            isinstance(scale, int | float) and math.isfinite(scale) and scale > 2 * AGENT_RADIUS
        ):
            raise ValueError(
                f"maze scale must be a finite number > {2 * AGENT_RADIUS}, got {scale!r}"
            )
        walls, start = parse_grid(layout)
        rects = merge_wall_cells(walls)
        s = float(scale)
        lo = [((j0 - start[1]) * s - s / 2, (i0 - start[0]) * s - s / 2) for i0, j0, _, _ in rects]
        hi = [((j1 - start[1]) * s + s / 2, (i1 - start[0]) * s + s / 2) for _, _, i1, j1 in rects]
        return cls(
            name=name or "custom",
            walls=walls,
            start_cell=start,
            scale=s,
            boxes_lo=np.asarray(lo, np.float32),
            boxes_hi=np.asarray(hi, np.float32),
        )

    # ----- host-side constants -------------------------------------------------------------
    def cell_center(self, i: int, j: int) -> np.ndarray:
        """Centre (x, y) of grid cell (i, j)."""
        return np.array(
            [(j - self.start_cell[1]) * self.scale, (i - self.start_cell[0]) * self.scale],
            np.float32,
        )

    @property
    def cell_centers(self) -> np.ndarray:
        """Centres of the free cells, float32 [N, 2] (row-major order)."""
        return np.stack([self.cell_center(i, j) for i, j in np.argwhere(~self.walls)])

    @property
    def wall_centers(self) -> np.ndarray:
        """Centres of the wall cells, float32 [M, 2]."""
        return np.stack([self.cell_center(i, j) for i, j in np.argwhere(self.walls)])

    @property
    def bounds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Bounding box of the free cells ((xmin, ymin), (xmax, ymax)); [-2, 10]² for the U-maze."""
        c = self.cell_centers
        h = self.scale / 2
        lo, hi = c.min(0) - h, c.max(0) + h
        return (float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1]))

    @property
    def start(self) -> np.ndarray:
        """Start position (x, y) float32 [2] (the 'r' cell centre, the origin)."""
        return self.cell_center(*self.start_cell)

    @property
    def sensor_range(self) -> float:
        """Proximity sensor range: 3 × scale (12 for the U-maze)."""
        return SENSOR_RANGE_CELLS * self.scale

    @property
    def convex_corners(self) -> np.ndarray:
        """Wall corners that stick out into free space (one wall cell of four around them) [K, 2].

        There MuJoCo's sphere–box contact pushes radially and small differences between
        backends grow; elsewhere the twin and MJX agree to solver precision.
        """
        w = self.walls.astype(int)
        count = w[:-1, :-1] + w[1:, :-1] + w[:-1, 1:] + w[1:, 1:]  # cells around vertex (i+½, j+½)
        pts = [self.cell_center(i, j) + self.scale / 2 for i, j in np.argwhere(count == 1)]
        return np.asarray(pts, np.float32).reshape(-1, 2)

    @property
    def num_boxes(self) -> int:
        return int(self.boxes_lo.shape[0])

    def free_fraction(self, margin: float = 0.0, n: int = 65536, seed: int = 0) -> float:
        """Monte-Carlo fraction of the bounding box ≥ margin from every wall (host)."""
        (x0, y0), (x1, y1) = self.bounds
        p = np.random.default_rng(seed).uniform((x0, y0), (x1, y1), size=(n, 2))
        return float(np.mean(_np_sdf(self, p) >= margin))

    def check_points(self, points, what: str = "goal", margin: float = 0.0) -> np.ndarray:
        """Host check: points [..., 2] inside the bounds and not inside a wall, else ValueError.

        ``margin`` is the required distance from the point to every wall (0: not inside one).
        Returns the points as float32 numpy [..., 2].
        """
        p = np.asarray(points, dtype=np.float64)
        if p.ndim == 0 or p.shape[-1] != 2:
            raise ValueError(f"{what} must have shape [..., 2], got {p.shape}")
        flat = p.reshape(-1, 2)
        if not np.isfinite(flat).all():
            bad = flat[~np.isfinite(flat).all(-1)][0]
            raise ValueError(f"{what} {bad.tolist()} is not finite")
        (x0, y0), (x1, y1) = self.bounds
        cl = _np_sdf(self, flat)
        for q, c in zip(flat, cl, strict=True):
            if not (x0 <= q[0] <= x1 and y0 <= q[1] <= y1):
                raise ValueError(
                    f"{what} {q.tolist()} is outside the maze {self.name!r} bounds "
                    f"[{x0}, {x1}] × [{y0}, {y1}]"
                )
            if c < margin:
                where = "inside a wall" if c < 0 else f"within {margin} of a wall"
                raise ValueError(f"{what} {q.tolist()} is {where} of maze {self.name!r}")
        return p.astype(np.float32)

    # ----- device geometry -----------------------------------------------------------------
    def box_sdf(self, xy: jax.Array) -> jax.Array:
        """Signed distance from points [..., 2] to every wall box → [..., B] (negative inside)."""
        xy = jnp.asarray(xy, jnp.float32)
        c = jnp.asarray((self.boxes_lo + self.boxes_hi) / 2)
        h = jnp.asarray((self.boxes_hi - self.boxes_lo) / 2)
        q = jnp.abs(xy[..., None, :] - c) - h
        outside = jnp.linalg.norm(jnp.maximum(q, 0.0), axis=-1)
        inside = jnp.minimum(jnp.max(q, axis=-1), 0.0)
        return outside + inside

    def sdf(self, xy: jax.Array) -> jax.Array:
        """Signed distance from points [..., 2] to the union of wall boxes → [...] (< 0 inside)."""
        return jnp.min(self.box_sdf(xy), axis=-1)

    def clearance(self, xy: jax.Array) -> jax.Array:
        """Distance from the point xy [..., 2] to the nearest obstacle boundary → [...] ≥ 0.

        Exact (the wall boxes' union); 0 inside a wall or outside the maze bounds (docs/design.md#envs).
        """
        d = self.sdf(xy)
        return jnp.where(self.in_bounds(xy), jnp.maximum(d, 0.0), 0.0)

    def in_wall(self, xy: jax.Array) -> jax.Array:
        """Whether points [..., 2] lie in a wall cell, bounds inclusive → bool [...].

        HIGL's ``MazeEnv._is_in_collision`` (``minx <= x <= maxx and miny <= y <= maxy`` over the
        wall cells); the merged boxes cover exactly the union of the closed wall cells.
        """
        xy = jnp.asarray(xy, jnp.float32)[..., None, :]
        inside = (xy >= jnp.asarray(self.boxes_lo)) & (xy <= jnp.asarray(self.boxes_hi))
        return jnp.any(jnp.all(inside, axis=-1), axis=-1)

    def in_bounds(self, xy: jax.Array) -> jax.Array:
        """Whether points [..., 2] lie in the free-cell bounding box → bool [...]."""
        (x0, y0), (x1, y1) = self.bounds
        xy = jnp.asarray(xy)
        return (xy[..., 0] >= x0) & (xy[..., 0] <= x1) & (xy[..., 1] >= y0) & (xy[..., 1] <= y1)

    def is_free(self, xy: jax.Array, margin: float | jax.Array = 0.0) -> jax.Array:
        """Point xy [..., 2] in bounds, not inside a wall, ≥ ``margin`` from every wall → bool [...].

        For margin > 0 this is ``clearance(xy) >= margin``; margin 0 admits wall surfaces.
        """
        return self.in_bounds(xy) & (self.sdf(xy) >= margin)

    def sample_free(self, key: jax.Array, shape: Sequence[int] = (), margin: float = 0.0):
        """Uniform samples over {p in bounds: point clearance ≥ margin} → float32 [*shape, 2].

        Rejection sampling with a fixed candidate count chosen so that all candidates failing
        has probability < 1e-12 (then the free cell centre nearest the first candidate is used).
        """
        shape = tuple(shape)
        frac = self.free_fraction(margin)
        if frac <= 0.0:
            raise ValueError(f"maze {self.name!r} has no free space with margin {margin}")
        n = (
            1
            if frac >= 1.0
            else int(min(max(math.ceil(math.log(1e-12) / math.log1p(-frac)), 1), 4096))
        )
        (x0, y0), (x1, y1) = self.bounds
        cand = jax.random.uniform(
            key, shape + (n, 2), minval=jnp.array([x0, y0]), maxval=jnp.array([x1, y1])
        )
        ok = self.is_free(cand, margin)
        first = jnp.argmax(ok, axis=-1)
        pick = jnp.take_along_axis(cand, first[..., None, None], axis=-2)[..., 0, :]
        centers = jnp.asarray(self.cell_centers)
        near = centers[jnp.argmin(jnp.linalg.norm(cand[..., 0:1, :] - centers, axis=-1), axis=-1)]
        return jnp.where(jnp.any(ok, axis=-1)[..., None], pick, near)

    def push_out(self, xy: jax.Array) -> jax.Array:
        """Move agent centres xy [..., 2] out of every wall box to touching (sphere–box contact).

        The kinematic twin of MuJoCo's contact resolution: for each box in turn, a body that
        overlaps it is moved along the box-to-centre direction until its surface touches the box
        (a convex corner pushes radially, a face along its normal, so the body slides).

        Written without reductions, so that each box compiles to one or two element-wise loops
        rather than a chain of reductions: the norm of the 2-vector as ``sqrt(v² + reversed(v²))``
        (both coordinates hold it) and the nearest face (``argmin`` of x−lo, y−lo, hi−x, hi−y,
        the first on ties) by comparisons against the other coordinate's gaps.
        """
        p = jnp.asarray(xy, jnp.float32)
        r = self.radius
        is_x = jnp.asarray([True, False])
        for lo, hi in zip(self.boxes_lo, self.boxes_hi, strict=True):
            lo, hi = jnp.asarray(lo), jnp.asarray(hi)
            near = jnp.clip(p, lo, hi)
            v = p - near
            sq = v * v
            dist = jnp.sqrt(sq + sq[..., ::-1])
            out = near + v / jnp.maximum(dist, 1e-12) * r
            # Centre inside the box (cannot happen for steps < r; kept for safety): exit via
            # the nearest face. Own gaps (lo side, hi side) against the other coordinate's; on
            # ties the earlier of x-lo, y-lo, x-hi, y-hi wins.
            g_lo, g_hi = p - lo, hi - p
            o_lo, o_hi = g_lo[..., ::-1], g_hi[..., ::-1]
            lo_face = (g_lo <= g_hi) & jnp.where(is_x, g_lo <= o_lo, g_lo < o_lo) & (g_lo <= o_hi)
            hi_face = (g_hi < g_lo) & (g_hi < o_lo) & jnp.where(is_x, g_hi <= o_hi, g_hi < o_hi)
            exit_pt = jnp.where(lo_face, lo - r, jnp.where(hi_face, hi + r, p))
            p = jnp.where(dist < r, jnp.where(dist > 0, out, exit_pt), p)
        return p

    def ray_distance(self, origin: jax.Array, angle: jax.Array) -> jax.Array:
        """Distance along rays from origin [..., 2] at world angle [...] to the first wall → [...].

        Analytic slab test against every box; ``inf`` where no box is hit.
        """
        origin = jnp.asarray(origin, jnp.float32)
        d = jnp.stack([jnp.cos(angle), jnp.sin(angle)], axis=-1)
        lo, hi = jnp.asarray(self.boxes_lo), jnp.asarray(self.boxes_hi)
        o, d = origin[..., None, :], d[..., None, :]
        safe = jnp.where(jnp.abs(d) < 1e-12, 1e-12, d)
        t1, t2 = (lo - o) / safe, (hi - o) / safe
        # Axis-parallel rays: inside the slab the axis never bounds t; outside it never hits.
        inslab = (o >= lo) & (o <= hi)
        par = jnp.abs(d) < 1e-12
        tmin = jnp.where(par, jnp.where(inslab, -jnp.inf, jnp.inf), jnp.minimum(t1, t2))
        tmax = jnp.where(par, jnp.where(inslab, jnp.inf, -jnp.inf), jnp.maximum(t1, t2))
        tnear, tfar = jnp.max(tmin, axis=-1), jnp.min(tmax, axis=-1)
        hit = (tnear <= tfar) & (tfar >= 0.0)
        t = jnp.where(hit, jnp.maximum(tnear, 0.0), jnp.inf)
        return jnp.min(t, axis=-1)

    def sensor_readings(self, xy: jax.Array, heading: jax.Array) -> jax.Array:
        """The 8 proximity readings (R − d)/R at xy [..., 2], heading [...] → [..., 8] in [0, 1]."""
        ang = jnp.asarray(heading)[..., None] + jnp.asarray(SENSOR_ANGLES, jnp.float32)
        dist = self.ray_distance(jnp.asarray(xy)[..., None, :], ang)
        return readings_from_distance(dist, self.sensor_range)

    # ----- MJCF ----------------------------------------------------------------------------
    def to_mjcf(
        self,
        timestep: float = 0.02,
        walls: str = "higl",
        iterations: int | None = None,
        ls_iterations: int | None = None,
        physics: str = "merged",
    ) -> str:
        """MJCF text of this maze for a wall model: wall boxes, the point agent, 8 rangefinders.

        ``walls="higl"``: HIGL's PointMaze-v1 physics (``point.xml`` + ``maze_env.py``): RK4,
        MuJoCo's default solver, a floor plane, walls 2 high (z ∈ [0, 2]) colliding with the
        sphere (r 0.5, centre z 0.5) and the heading arrow (box 0.5×0.1×0.1 at x 0.6), condim 3,
        friction (1, 0.5, 0.5), density 100, default solref/solimp: soft contacts, so the body
        can penetrate walls and contact forces build up qvel, as in HIGL. ``physics`` names the
        variant in :data:`PHYSICS` (cell boxes or merged rectangles, the floor, the integrator,
        the Newton solver's caps); ``iterations`` / ``ls_iterations`` override its caps.

        ``walls="contact"`` (docs/design.md#envs): frictionless (condim 1) sphere–wall contacts only, a direct
        ``solref`` (stiffness 1/h², damping 1/h) with impedance 0.9999 so one step of the Newton
        solver (1 iteration, 4 line-search steps) pushes a penetrating body out exactly to the
        wall surface; eulerdamp and warm start disabled.

        Both declare a material and opaque walls (MJX rays need both); rays start at the
        sphere's centre.
        """
        if walls not in WALL_MODES:
            raise ValueError(f"unknown walls {walls!r}; choose one of {WALL_MODES}")
        h = float(timestep)
        higl = walls == "higl"
        z = RAY_Z[walls]
        if physics not in PHYSICS:
            raise ValueError(f"unknown physics {physics!r}; choose one of {tuple(PHYSICS)}")
        ph = PHYSICS[physics]
        iterations = ph.iterations if iterations is None else int(iterations)
        ls_iterations = ph.ls_iterations if ls_iterations is None else int(ls_iterations)
        boxes_lo, boxes_hi = self.boxes_lo, self.boxes_hi
        if higl and ph.cell_boxes:
            centres = self.wall_centers
            boxes_lo, boxes_hi = centres - self.scale / 2, centres + self.scale / 2
        geoms = []
        for n, (lo, hi) in enumerate(zip(boxes_lo, boxes_hi, strict=True)):
            c, s = (lo + hi) / 2, (hi - lo) / 2
            zc, aff = ("1", "1") if higl else ("0", "0")
            geoms.append(
                f'    <geom name="wall{n}" type="box" pos="{c[0]:.6g} {c[1]:.6g} {zc}" '
                f'size="{s[0]:.6g} {s[1]:.6g} 1" material="wall" contype="1" conaffinity="{aff}"/>'
            )
        sites, sensors = [], []
        for n, a in enumerate(SENSOR_ANGLES):
            sites.append(
                f'      <site name="ray{n}" pos="0 0 {z:g}" '
                f'zaxis="{math.cos(a):.9f} {math.sin(a):.9f} 0" size="0.05" rgba="1 0 0 0.3"/>'
            )
            sensors.append(
                f'    <rangefinder name="prox{n}" site="ray{n}" cutoff="{self.sensor_range:.6g}"/>'
            )
        (x0, y0), (x1, y1) = self.bounds
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        if higl:
            head = [
                '  <compiler angle="radian" inertiafromgeom="true"/>',
                f'  <option timestep="{h}" integrator="{ph.integrator}" iterations="{iterations}" '
                f'ls_iterations="{ls_iterations}"/>',
                "  <default>",
                '    <joint armature="0" damping="0" limited="false"/>',
                '    <geom conaffinity="0" condim="3" density="100" friction="1 0.5 0.5" '
                'margin="0"/>',
                "  </default>",
            ]
            floor = []
            if ph.floor_z is not None:
                floor = [
                    f'    <geom name="floor" type="plane" pos="0 0 {ph.floor_z:g}" '
                    'size="40 40 40" material="floor" conaffinity="1" condim="3"/>'
                ]
            agent = [
                f'      <geom name="agent" type="sphere" size="{self.radius}" pos="0 0 0.5" '
                'material="agent"/>',
                '      <geom name="arrow" type="box" size="0.5 0.1 0.1" pos="0.6 0 0.5" '
                'material="agent"/>',
            ]
        else:
            k, b = 1.0 / (h * h), 1.0 / h
            head = [
                '  <compiler angle="radian" autolimits="true"/>',
                f'  <option timestep="{h}" solver="Newton" iterations="1" ls_iterations="4" '
                'cone="pyramidal">',
                '    <flag eulerdamp="disable" warmstart="disable" gravity="disable" '
                'frictionloss="disable" limit="disable" equality="disable"/>',
                "  </option>",
                "  <default>",
                f'    <geom condim="1" solref="{-k:.9g} {-b:.9g}" '
                'solimp="0.9999 0.9999 0.001 0.5 2" margin="0" friction="0 0 0"/>',
                "  </default>",
            ]
            floor = []
            agent = [
                f'      <geom name="agent" type="sphere" size="{self.radius}" material="agent" '
                'contype="0" conaffinity="1"/>'
            ]
        return "\n".join(
            [
                f'<mujoco model="point_maze_{self.name}_{walls}">',
                *head,
                "  <asset>",
                '    <material name="wall" rgba="0.55 0.45 0.35 1"/>',
                '    <material name="agent" rgba="0.15 0.35 0.85 1"/>',
                '    <material name="floor" rgba="0.9 0.9 0.9 1"/>',
                "  </asset>",
                "  <worldbody>",
                f'    <light pos="{cx:.6g} {cy:.6g} 30" dir="0 0 -1"/>',
                *floor,
                *geoms,
                '    <body name="agent" pos="0 0 0">',
                '      <joint name="ballx" type="slide" axis="1 0 0"/>',
                '      <joint name="bally" type="slide" axis="0 1 0"/>',
                '      <joint name="rot" type="hinge" axis="0 0 1"/>',
                *agent,
                *sites,
                "    </body>",
                "  </worldbody>",
                "  <sensor>",
                *sensors,
                "  </sensor>",
                "</mujoco>",
            ]
        )


def readings_from_distance(dist: jax.Array, sensor_range: float) -> jax.Array:
    """(R − d)/R for ray distances d [...] (from the agent's centre); 0 beyond R or no hit."""
    dist = jnp.asarray(dist)
    hit = (dist >= 0.0) & (dist <= sensor_range)
    return jnp.where(hit, (sensor_range - dist) / sensor_range, 0.0).astype(jnp.float32)


def _np_sdf(maze: Maze, p: np.ndarray) -> np.ndarray:
    """Numpy (float64) twin of Maze.sdf for host checks; p [N, 2] → [N] (< 0 inside a wall)."""
    c = (maze.boxes_lo + maze.boxes_hi).astype(np.float64) / 2
    h = (maze.boxes_hi - maze.boxes_lo).astype(np.float64) / 2
    q = np.abs(p[:, None, :] - c) - h
    sdf = np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(-1), 0.0)
    return sdf.min(-1)
