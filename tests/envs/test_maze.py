"""Maze generator and on-device geometry: layouts, clearance, rays, sampling, bad grids."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from ebt_jax.envs import LAYOUTS, Maze
from ebt_jax.envs.maze import merge_wall_cells, parse_grid


@pytest.fixture(scope="module")
def u():
    return Maze.from_layout("u_maze")


def test_u_maze_matches_higl_geometry(u):
    assert u.bounds == ((-2.0, -2.0), (10.0, 10.0))
    np.testing.assert_allclose(u.start, [0.0, 0.0])
    # Cell (i, j) is centred at (4j - 4, 4i - 4).
    np.testing.assert_allclose(u.cell_center(3, 1), [0.0, 8.0])
    assert len(u.cell_centers) == 7 and len(u.wall_centers) == 18
    # Merged walls: 4 outer sides + the inner wall, far fewer than 18 cells.
    assert u.num_boxes == 5
    inner = [
        (lo.tolist(), hi.tolist())
        for lo, hi in zip(u.boxes_lo, u.boxes_hi, strict=True)
        if lo[0] > -6 and hi[0] < 14 and lo[1] > -6 and hi[1] < 14
    ]
    assert inner == [([-2.0, 2.0], [6.0, 6.0])]


def test_merged_boxes_cover_exactly_the_wall_cells():
    for name, rows in LAYOUTS.items():
        walls, _ = parse_grid(rows)
        cover = np.zeros(walls.shape, int)
        for i0, j0, i1, j1 in merge_wall_cells(walls):
            cover[i0 : i1 + 1, j0 : j1 + 1] += 1
        np.testing.assert_array_equal(cover, walls.astype(int), err_msg=name)


def test_free_space_is_bounds_minus_inner_wall(u):
    p = jax.random.uniform(jax.random.PRNGKey(0), (20000, 2), minval=-2.0, maxval=10.0)
    inner = (p[:, 0] < 6) & (p[:, 1] > 2) & (p[:, 1] < 6)
    np.testing.assert_array_equal(np.asarray(u.is_free(p)), ~np.asarray(inner))
    assert not bool(u.is_free(jnp.array([10.5, 4.0])))  # outside the bounds, inside a wall
    assert bool(u.is_free(jnp.array([8.0, 4.0]), margin=1.9))
    assert not bool(u.is_free(jnp.array([8.0, 4.0]), margin=2.1))


@pytest.mark.parametrize(
    "xy, sdf",
    [
        ((0.0, 0.0), 2.0),  # corridor centre: 2 to the bottom and the inner wall
        ((8.0, 4.0), 2.0),  # right corridor centre
        ((9.0, 0.0), 1.0),  # 1 from the right wall
        ((7.0, 7.0), np.hypot(1.0, 1.0)),  # diagonal to the inner wall's corner (6, 6)
        ((4.0, 4.0), -2.0),  # centre of the inner wall: 2 deep
        ((10.5, 4.0), -0.5),  # inside the right wall
        ((-2.0, 0.0), 0.0),  # on the left wall's surface
    ],
)
def test_clearance_matches_analytic_distance(u, xy, sdf):
    xy = jnp.asarray(xy)
    np.testing.assert_allclose(float(u.sdf(xy)), sdf, atol=1e-5)
    # The point's clearance: the distance outside walls, 0 inside a wall.
    np.testing.assert_allclose(float(u.clearance(xy)), max(sdf, 0.0), atol=1e-5)
    assert bool(u.in_wall(xy)) == (sdf <= 0.0)  # inclusive bounds: the surface is in the wall


def test_clearance_is_zero_outside_the_maze_and_in_wall_is_inclusive(u):
    far = jnp.array([[-30.0, 0.0], [4.0, 40.0], [10.0001, 4.0]])
    np.testing.assert_array_equal(u.clearance(far), 0.0)
    assert float(u.sdf(far[0])) > 0  # the signed distance alone would be positive out there
    edge = jnp.array([[6.0, 4.0], [6.0001, 4.0], [0.0, 2.0], [0.0, 1.9999], [-2.0, -2.0]])
    np.testing.assert_array_equal(u.in_wall(edge), [True, False, True, False, True])


def test_clearance_is_batched_and_vmappable(u):
    p = jax.random.uniform(jax.random.PRNGKey(1), (4, 5, 2), minval=-2.0, maxval=10.0)
    batched = u.clearance(p)
    assert batched.shape == (4, 5)
    np.testing.assert_allclose(jax.vmap(jax.vmap(u.clearance))(p), batched, atol=1e-6)
    np.testing.assert_allclose(jax.jit(u.clearance)(p), batched, atol=1e-6)


def test_ray_distance_hits_known_walls(u):
    o = jnp.array([0.0, 0.0])
    cases = {0.0: 10.0, np.pi / 2: 2.0, np.pi: 2.0, -np.pi / 2: 2.0, np.pi / 4: 2.0 * np.sqrt(2)}
    for ang, dist in cases.items():
        np.testing.assert_allclose(float(u.ray_distance(o, jnp.asarray(ang))), dist, rtol=1e-5)
    # From (8, 0) straight up the right corridor: the top wall at y = 10.
    np.testing.assert_allclose(
        float(u.ray_distance(jnp.array([8.0, 0.0]), jnp.pi / 2)), 10.0, rtol=1e-5
    )


def test_sample_free_respects_margin_and_covers_free_cells(u):
    p = np.asarray(jax.jit(lambda k: u.sample_free(k, (4000,), margin=0.5))(jax.random.PRNGKey(2)))
    assert p.shape == (4000, 2)
    assert (np.asarray(u.clearance(p)) >= 0.5 - 1e-6).all()
    (x0, y0), (x1, y1) = u.bounds
    assert (p >= [x0, y0]).all() and (p <= [x1, y1]).all()
    cells = u.cell_centers
    nearest = np.argmin(np.linalg.norm(p[:, None] - cells, axis=-1), axis=1)
    counts = np.bincount(nearest, minlength=len(cells))
    assert (counts > 200).all()  # every free cell gets its share (~570 each)


def test_push_out_stops_the_body_at_the_wall_surface(u):
    # Into the right wall, into a concave corner, at the inner wall's convex corner.
    p = jnp.array([[9.7, 4.0], [9.8, 9.7], [6.2, 1.7], [5.0, 8.0]])
    out = np.asarray(u.push_out(p))
    np.testing.assert_allclose(out[0], [9.5, 4.0], atol=1e-6)
    np.testing.assert_allclose(out[1], [9.5, 9.5], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(out[2] - [6.0, 2.0]), 0.5, atol=1e-6)
    np.testing.assert_allclose(out[3], [5.0, 8.0])  # free: untouched
    assert (np.asarray(u.sdf(out)) >= 0.5 - 1e-5).all()


def _push_out_vector_form(maze, xy):
    """push_out as first written (vector norm and argmin per box): the numbers to match (up to
    float32 rounding: XLA may contract a multiply-add differently in the two forms)."""
    p = jnp.asarray(xy, jnp.float32)
    r = maze.radius
    for lo, hi in zip(maze.boxes_lo, maze.boxes_hi, strict=True):
        lo, hi = jnp.asarray(lo), jnp.asarray(hi)
        near = jnp.clip(p, lo, hi)
        v = p - near
        dist = jnp.linalg.norm(v, axis=-1, keepdims=True)
        out = near + v / jnp.maximum(dist, 1e-12) * r
        face = jnp.argmin(jnp.concatenate([p - lo, hi - p], axis=-1), axis=-1)
        exit_pt = jnp.stack(
            [
                jnp.where(face == 0, lo[0] - r, jnp.where(face == 2, hi[0] + r, p[..., 0])),
                jnp.where(face == 1, lo[1] - r, jnp.where(face == 3, hi[1] + r, p[..., 1])),
            ],
            axis=-1,
        )
        p = jnp.where(dist < r, jnp.where(dist > 0, out, exit_pt), p)
    return p


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_push_out_equals_its_vector_form(name):
    # Points near and inside walls (centres inside boxes, and corners: ties between faces).
    maze = Maze.from_layout(name)
    (x0, y0), (x1, y1) = maze.bounds
    key = jax.random.PRNGKey(7)
    p = jax.random.uniform(
        key, (20000, 2), minval=jnp.array([x0 - 1, y0 - 1]), maxval=jnp.array([x1 + 1, y1 + 1])
    )
    centres = jnp.asarray((maze.boxes_lo + maze.boxes_hi) / 2)
    p = jnp.concatenate([p, centres, jnp.asarray(maze.boxes_lo), jnp.asarray(maze.boxes_hi)])
    got = np.asarray(jax.jit(maze.push_out)(p))
    want = np.asarray(jax.jit(lambda q: _push_out_vector_form(maze, q))(p))
    moved = (got != np.asarray(p)).any(axis=-1)
    assert moved.sum() > 1000  # the comparison covers real pushes
    inside = np.asarray(maze.sdf(p)) < 0
    assert inside.sum() > 1000  # and the exit-by-nearest-face branch
    np.testing.assert_allclose(got, want, rtol=2.5e-7, atol=0)  # within 2 ulp
    assert (got == want).all(axis=-1).mean() > 0.999


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_every_layout_builds_a_valid_mujoco_model(name):
    maze = Maze.from_layout(name)
    model = mujoco.MjModel.from_xml_string(maze.to_mjcf(walls="contact"))
    assert model.ngeom == maze.num_boxes + 1
    assert model.nsensor == 8 and model.nmat >= 1
    assert (model.geom_rgba[:, 3] > 0).all()  # MJX rays skip invisible geoms
    assert model.opt.iterations == 1 and model.opt.ls_iterations == 4
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    assert bool(maze.is_free(jnp.asarray(maze.start), margin=1.0))
    # HIGL's physics: floor + walls + sphere + arrow, RK4, default solver, HIGL's body mass.
    higl = mujoco.MjModel.from_xml_string(maze.to_mjcf(walls="higl", physics="exact"))
    # HIGL's model: a box per wall cell, the floor, the sphere and the arrow
    assert higl.ngeom == int(maze.walls.sum()) + 3 and higl.nsensor == 8
    assert (higl.geom_rgba[:, 3] > 0).all()
    assert higl.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert higl.opt.iterations == 100 and higl.opt.timestep == 0.02
    np.testing.assert_allclose(higl.body_mass[1], 56.36, atol=0.01)  # HIGL: sphere + arrow
    with pytest.raises(ValueError, match="unknown walls"):
        maze.to_mjcf(walls="soft")


def test_s_maze_is_a_different_connected_layout():
    s = Maze.from_layout("s_maze")
    assert s.bounds == ((-2.0, -2.0), (18.0, 18.0))
    # The corridor's far end at (16, 0) and the last corridor (0, 16) are free; the walls between are not.
    assert bool(s.is_free(jnp.array([16.0, 0.0]))) and bool(s.is_free(jnp.array([16.0, 16.0])))
    assert not bool(s.is_free(jnp.array([8.0, 4.0])))


@pytest.mark.parametrize(
    "grid, message",
    [
        (("111", "1r1", "11"), "length"),
        (("1111", "1rx1", "1111"), "unknown cell"),
        (("1111", "1001", "1111"), "exactly one start"),
        (("1111", "1rr1", "1111"), "exactly one start"),
        (("1111", "1r00", "1111"), "border"),
        (("11111", "1r101", "11111"), "not connected"),
        (("11",), "at least 3 rows"),
    ],
)
def test_malformed_grids_raise_clear_errors(grid, message):
    with pytest.raises(ValueError, match=message):
        Maze.from_layout(grid)


def test_unknown_layout_and_bad_scale_raise():
    with pytest.raises(ValueError, match="unknown maze layout"):
        Maze.from_layout("four_roomz")
    with pytest.raises(ValueError, match="scale"):
        Maze.from_layout("u_maze", scale=0.5)
    with pytest.raises(TypeError):
        parse_grid("1r1")


def test_check_points_names_the_bad_point(u):
    np.testing.assert_allclose(u.check_points([[0.0, 8.0], [9.5, 9.5]]), [[0, 8], [9.5, 9.5]])
    with pytest.raises(ValueError, match=r"goal \[2.0, 4.0\] is inside a wall"):
        u.check_points([[0.0, 8.0], [2.0, 4.0]])
    with pytest.raises(ValueError, match="outside the maze"):
        u.check_points([11.0, 0.0])
    with pytest.raises(ValueError, match="not finite"):
        u.check_points([np.nan, 0.0])
    with pytest.raises(ValueError, match="shape"):
        u.check_points([1.0, 2.0, 3.0])
