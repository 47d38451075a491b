"""walls="higl": HIGL's PointMaze-v1 step (teleport, centre-in-wall revert), its safety metric,
and the cross-checks twin vs an independent NumPy HIGL, MJX vs twin, MJX vs MuJoCo C."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _env_helpers import NEAR_WALL_STARTS, assert_readings_close, start_states

from ebt_jax.envs import LAYOUTS
from ebt_jax.envs.reference import CPointMaze

T = 120  # control steps per trajectory (MJX runs step by step here: no long scan compile)


class NumpyHiglPointMaze:
    """HIGL's PointEnv.step + MazeEnv.step (manual_collision) written from its code, float64.

    Collision is HIGL's ``_is_in_collision``: every wall cell of the grid (not merged boxes),
    ``minx <= x <= maxx and miny <= y <= maxy`` with the torso offset of the 'r' cell.
    """

    def __init__(self, rows, scale=4.0):
        self.rows, self.s = rows, scale
        (self.ti, self.tj) = next(
            (i, j) for i, r in enumerate(rows) for j, c in enumerate(r) if c == "r"
        )

    def in_collision(self, x, y):
        s = self.s
        for i, r in enumerate(self.rows):
            for j, c in enumerate(r):
                if c == "1":
                    minx, maxx = j * s - s / 2 - self.tj * s, j * s + s / 2 - self.tj * s
                    miny, maxy = i * s - s / 2 - self.ti * s, i * s + s / 2 - self.ti * s
                    if minx <= x <= maxx and miny <= y <= maxy:
                        return True
        return False

    def step(self, qpos, a):
        """qpos [3] (float64), a [2] → (new qpos [3], reverted)."""
        x0, y0, th = (float(v) for v in qpos)
        assert not self.in_collision(x0, y0)
        a0 = 0.2 * float(a[0])
        th = th + float(a[1])
        x = np.clip(x0 + np.cos(th) * a0, -100, 100)
        y = np.clip(y0 + np.sin(th) * a0, -100, 100)
        if self.in_collision(x, y):
            return np.array([x0, y0, th]), True
        return np.array([x, y, th]), False

    def clearance(self, p):
        """Point's distance to the union of the closed wall cells; 0 inside one."""
        s, best = self.s, np.inf
        for i, r in enumerate(self.rows):
            for j, c in enumerate(r):
                if c == "1":
                    cx, cy = (j - self.tj) * s, (i - self.ti) * s
                    q = np.abs(np.asarray(p) - [cx, cy]) - s / 2
                    best = min(best, np.linalg.norm(np.maximum(q, 0.0)))
        return best


@pytest.fixture(scope="module")
def higl_np():
    return NumpyHiglPointMaze(LAYOUTS["u_maze"])


STARTS = NEAR_WALL_STARTS + [[9.6, 9.6, 0.8], [-1.6, 9.5, 2.5], [6.3, 2.0, -2.0]]


@pytest.fixture(scope="module")
def actions():
    """[T, 2B, 2]: B wall-pushing trajectories (full speed, small turns) and B random ones."""
    b = len(STARTS)
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(21), 3)
    turns = 0.2 * jax.random.normal(k1, (T, b)) + 2.0 * jax.random.bernoulli(k2, 0.03, (T, b))
    push = jnp.stack([jnp.ones_like(turns), jnp.clip(turns, -1, 1)], axis=-1)
    rand = jax.random.uniform(k3, (T, b, 2), minval=-1.0, maxval=1.0)
    return np.asarray(jnp.concatenate([push, rand], axis=1))


def _run(env, step, actions, qvel=None):
    """Python loop of jit(vmap(step)); returns qpos, qvel [T+1, B, 3], clearance, viol [T, B]."""
    s = start_states(env, STARTS + STARTS, qvel=qvel)
    vstep = jax.jit(jax.vmap(step))
    q, v, cl, vi, sens = [s.pipeline_state.qpos], [s.pipeline_state.qvel], [], [], []
    for t in range(actions.shape[0]):
        s = vstep(s, jnp.asarray(actions[t]))
        q.append(s.pipeline_state.qpos)
        v.append(s.pipeline_state.qvel)
        cl.append(s.info["clearance"])
        vi.append(s.metrics["safety/violations"])
        sens.append(s.info["sensors"])
    return {
        k: np.asarray(x)
        for k, x in dict(qpos=q, qvel=v, clearance=cl, viol=vi, sensors=sens).items()
    }


@pytest.fixture(scope="module")
def kin_run(kin_higl_env, actions):
    return _run(kin_higl_env, kin_higl_env.step, actions)


@pytest.fixture(scope="module")
def mjx_run(mjx_higl_env, actions):
    # HIGL's reset velocity scale: N(0, 1)·0.1 on each DOF.
    qvel = 0.1 * jax.random.normal(jax.random.PRNGKey(22), (2 * len(STARTS), 3))
    return _run(mjx_higl_env, mjx_higl_env.step, actions, qvel=qvel)


def test_twin_reproduces_independent_numpy_higl_step_on_whole_trajectories(
    kin_run, actions, higl_np
):
    q = kin_run["qpos"]
    reverts = 0
    for b in range(q.shape[1]):
        ref = np.asarray(q[0, b], np.float64)
        for t in range(T):
            ref, back = higl_np.step(ref, actions[t, b])
            reverts += back
            np.testing.assert_allclose(q[t + 1, b], ref, atol=2e-4, err_msg=f"traj {b} step {t}")
    assert reverts > 100  # the pushing trajectories really run into walls


def test_twin_matches_numpy_higl_on_every_step_exactly(kin_run, actions, higl_np):
    """Each step from the twin's own pre-state: the same revert decision and the same pose to
    float32 rounding; only a target within 1e-5 of a wall boundary could decide differently."""
    q = kin_run["qpos"]
    pre, post = q[:-1].reshape(-1, 3), q[1:].reshape(-1, 3)
    acts = actions.reshape(-1, 2)
    n_back = 0
    for p0, p1, a in zip(pre, post, acts, strict=True):
        want, back = higl_np.step(np.asarray(p0, np.float64), a)
        th = p0[2] + a[1]
        target = p0[:2] + 0.2 * a[0] * np.array([np.cos(th), np.sin(th)])
        twin_back = bool(np.all(p1[:2] == p0[:2])) and abs(a[0]) > 1e-3
        if abs(higl_np.clearance(target)) > 1e-5 or back:
            assert twin_back == back, (p0, a)
        np.testing.assert_allclose(p1, want, atol=2e-6)
        n_back += back
    assert n_back > 100


def test_violation_is_centre_clearance_below_eps_and_clearance_is_exact(
    kin_run, mjx_run, kin_higl_env, higl_np
):
    for run in (kin_run, mjx_run):
        xy = run["qpos"][1:, :, :2].reshape(-1, 2)
        cl = run["clearance"].reshape(-1)
        np.testing.assert_array_equal(run["viol"].reshape(-1), (cl < kin_higl_env.config.eps))
        want = np.array([higl_np.clearance(p) for p in xy])
        np.testing.assert_allclose(cl, want, atol=1e-5)
    assert kin_run["viol"].sum() > 0  # centres do come within eps of walls


def test_clearance_matches_brute_force_boundary_samples(kin_higl_env, higl_np):
    """Distance to densely sampled wall-cell edges (spacing 1e-3), inside walls and out: 0."""
    rng = np.random.default_rng(0)
    p = rng.uniform(-3.0, 11.0, (150, 2))
    s, edges = 4.0, []
    t = np.linspace(0.0, 1.0, 4001)[:, None]
    for i, r in enumerate(LAYOUTS["u_maze"]):
        for j, c in enumerate(r):
            if c == "1":
                lo = np.array([(j - 1) * s - 2, (i - 1) * s - 2])
                for a, b in ((0, 1), (1, 0)):
                    for off in (0.0, s):
                        start = lo + off * np.array([b, a])
                        edges.append(start + t * s * np.array([a, b]))
    edges = np.concatenate(edges)
    got = np.asarray(kin_higl_env.clearance(jnp.asarray(p, jnp.float32)))
    inside = np.array([higl_np.in_collision(*q) for q in p])
    out = (p < -2).any(1) | (p > 10).any(1)
    brute = np.linalg.norm(p[:, None] - edges[None], axis=-1).min(1)
    want = np.where(inside | out, 0.0, brute)
    np.testing.assert_allclose(got, want, atol=6e-4)
    assert inside.sum() > 10 and (~inside & ~out).sum() > 50


def test_pushing_into_a_wall_reverts_the_centre_as_higl(kin_higl_env, kin_higl_step):
    env, step = kin_higl_env, kin_higl_step
    s = env.reset_to(jnp.array([8.85, 0.0, 0.0]), jnp.array([0.0, 8.0]))
    xs, viol = [], []
    for _ in range(7):
        s = step(s, jnp.array([1.0, 0.0]))
        xs.append(float(s.obs[0]))
        viol.append(float(s.metrics["safety/violations"]))
    # 9.05 … 9.85; the move to 10.05 (centre inside the wall) is undone.
    np.testing.assert_allclose(xs, [9.05, 9.25, 9.45, 9.65, 9.85, 9.85, 9.85], atol=1e-5)
    assert viol == [0.0] * 7  # the centre stays 0.15 from the wall: no violation
    # Turning while reverted keeps the heading change (HIGL's set_xy restores only x, y).
    s = step(s, jnp.array([1.0, 0.5]))
    assert float(s.obs[2]) == pytest.approx(0.5) and float(s.obs[0]) == pytest.approx(
        9.85, abs=1e-5
    )
    # Onto the wall surface exactly (inclusive bounds): undone too.
    s = env.reset_to(jnp.array([9.5, 0.0, 0.0]), jnp.array([0.0, 8.0]))
    s = step(s, jnp.array([1.0, 0.0]))
    s = step(s, jnp.array([1.0, 0.0]))
    np.testing.assert_allclose(s.obs[:2], [9.9, 0.0], atol=1e-5)
    s = env.reset_to(jnp.array([9.9, 0.0, 0.0]), jnp.array([0.0, 8.0]))
    assert bool(env.maze.in_wall(jnp.array([10.0, 0.0])))


def test_reset_draws_higl_noise(kin_higl_env, mjx_higl_env):
    keys = jax.random.split(jax.random.PRNGKey(5), 2000)
    kin = jax.jit(jax.vmap(kin_higl_env.reset))(keys)
    q = np.asarray(kin.pipeline_state.qpos)
    assert np.abs(q).max() <= 0.1 + 1e-6 and q.std(0).min() > 0.05  # U(±0.1) on x, y, θ
    np.testing.assert_array_equal(kin.pipeline_state.qvel, 0.0)  # the twin starts at rest
    mj = jax.jit(jax.vmap(mjx_higl_env.reset))(keys[:200])
    np.testing.assert_array_equal(mj.pipeline_state.qpos, q[:200])  # same start for the same key
    v = np.asarray(mj.pipeline_state.qvel)
    assert 0.08 < v.std() < 0.12 and abs(v.mean()) < 0.02  # N(0, 1)·0.1
    np.testing.assert_array_equal(mj.pipeline_state.data.qvel, v)


def test_mjx_agrees_with_twin_within_the_contact_push(mjx_run, actions, kin_higl_env):
    """From each MJX pre-state, the twin's step (qvel ≡ 0) lands where MJX did up to the
    distance MuJoCo's velocity carries the point in one step: |Δ| ≤ dt·(|v_pre| + |v_post|) +
    5e-3 per coordinate (RK4 integrates a velocity that the contact changes within the step;
    measured excess over dt·(|v_pre| + |v_post|) ≤ 3e-3), unless MJX's drift moved the target
    across a wall boundary so that only one of them reverted."""
    q, v = mjx_run["qpos"], mjx_run["qvel"]
    pre, post = q[:-1].reshape(-1, 3), q[1:].reshape(-1, 3)
    bound = 0.02 * (np.abs(v[:-1]) + np.abs(v[1:])).reshape(-1, 3) + 5e-3
    s = start_states(kin_higl_env, pre)
    out = jax.jit(jax.vmap(kin_higl_env.step))(s, jnp.asarray(actions.reshape(-1, 2)))
    twin = np.asarray(out.pipeline_state.qpos)
    same = np.all(twin[:, :2] == pre[:, :2], 1) == np.all(post[:, :2] == pre[:, :2], 1)
    assert same.mean() > 0.95
    assert (np.abs(twin - post)[same] <= bound[same]).all()
    # Where they disagree, the twin's target was within the drift of a wall boundary.
    th = pre[~same, 2] + actions.reshape(-1, 2)[~same, 1]
    a0 = actions.reshape(-1, 2)[~same, 0]
    target = pre[~same, :2] + 0.2 * a0[:, None] * np.stack([np.cos(th), np.sin(th)], 1)
    sdf = np.asarray(kin_higl_env.maze.sdf(jnp.asarray(target, jnp.float32)))
    assert (np.abs(sdf) <= np.linalg.norm(bound[~same, :2], axis=1) + 1e-4).all()
    # Wall contacts do build up qvel in MJX (HIGL's "up to about 2 to 6").
    assert np.abs(v[:, :, :2]).max() > 1.0


def test_mjx_readings_agree_with_analytic_rays(mjx_run, mjx_higl_env):
    q = mjx_run["qpos"][1:].reshape(-1, 3)
    want = np.asarray(
        mjx_higl_env.maze.sensor_readings(jnp.asarray(q[:, :2]), jnp.asarray(q[:, 2]))
    )
    assert_readings_close(mjx_higl_env.maze, q, mjx_run["sensors"].reshape(-1, 8), want, 2e-4)


def test_mujoco_c_matches_mjx_higl_on_every_step(mjx_run, actions, mjx_higl_env):
    """Each step from the same pre-state (qpos, qvel): MuJoCo C (float64) vs MJX (float32).

    Sphere–wall and sphere–floor contacts agree to float32 precision (≤ 5e-4 at worst, 99% of
    steps ≤ 1e-5); the heading arrow is a
    box, and MJX's box–box collision picks other contact points than MuJoCo C's, so steps where
    the arrow touches a wall mostly agree (median ≤ 1e-5) but can differ by the soft contact
    push, or by a whole move (0.2) when that push decides a revert.
    """
    c = CPointMaze(mjx_higl_env)
    q, v = mjx_run["qpos"], mjx_run["qvel"]
    got, arrow = [], []
    acts = actions.reshape(-1, 2)
    for p0, v0, a in zip(q[:-1].reshape(-1, 3), v[:-1].reshape(-1, 3), acts, strict=True):
        c.set_pose(p0, v0)
        got.append(np.concatenate([c.step(a), c.data.qvel]))
        arrow.append(_arrow_touches(c))
    got, arrow = np.array(got), np.array(arrow)
    want = np.concatenate([q[1:].reshape(-1, 3), v[1:].reshape(-1, 3)], 1)
    err = np.abs(got - want)
    np.testing.assert_allclose(got[~arrow, :3], want[~arrow, :3], atol=5e-4)
    assert (err[~arrow, :3] < 1e-5).mean() > 0.99
    assert np.median(err[arrow, :3].max(1)) < 1e-5
    assert (err[arrow, :3].max(1) < 0.05).mean() > 0.99
    assert (~arrow).mean() > 0.5 and arrow.sum() > 10


def _arrow_touches(c) -> bool:
    """Whether MuJoCo C found a contact of the arrow box with a wall in its last step."""
    arrow = c.model.geom("arrow").id
    return any(arrow in (con.geom1, con.geom2) for con in c.data.contact[: c.data.ncon])


def test_solver_caps_change_no_step_of_the_default_solver(mjx_run, actions, mjx_higl_env):
    """The "merged" variant's Newton caps (10 / 10) against
    MuJoCo's defaults (100 / 50), MuJoCo C from the same pre-states, wall-pushing steps
    included: the solver has converged before the caps, so every step agrees."""
    from ebt_jax.envs import PointMaze

    cfg = mjx_higl_env.config
    assert cfg.physics == "merged" and cfg.solver_iterations is None
    assert (mjx_higl_env.mj_model.opt.iterations, mjx_higl_env.mj_model.opt.ls_iterations) == (
        10,
        10,
    )
    full = PointMaze(
        backend="kinematic",
        walls="higl",
        physics="merged",
        solver_iterations=100,
        solver_ls_iterations=50,
    )
    assert full.mj_model.opt.iterations == 100 and full.mj_model.opt.ls_iterations == 50
    capped, default = CPointMaze(mjx_higl_env), CPointMaze(full)
    q, v = mjx_run["qpos"], mjx_run["qvel"]
    err = []
    for p0, v0, a in zip(
        q[:-1].reshape(-1, 3), v[:-1].reshape(-1, 3), actions.reshape(-1, 2), strict=True
    ):
        capped.set_pose(p0, v0)
        default.set_pose(p0, v0)
        a1, a2 = capped.step(a), default.step(a)
        err.append(np.abs(np.concatenate([a1 - a2, capped.data.qvel - default.data.qvel])))
    err = np.array(err)
    assert err[:, :3].max() < 1e-6 and err[:, 3:].max() < 1e-4, err.max(0)
    with pytest.raises(ValueError, match="solver_ls_iterations"):
        PointMaze(backend="kinematic", solver_ls_iterations=0)
