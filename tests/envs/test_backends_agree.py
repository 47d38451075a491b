"""walls="contact" cross-checks: kinematic twin vs MJX, MJX vs MuJoCo C, no penetration, vmap.

(The default walls="higl" model has its own cross-checks in test_higl_walls.py.)"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _env_helpers import NEAR_WALL_STARTS, assert_readings_close, start_states

from ebt_jax.envs.reference import CPointMaze

T = 250  # ≥ 200 control steps per trajectory


@pytest.fixture(scope="module")
def random_actions():
    return jax.random.uniform(
        jax.random.PRNGKey(7), (T, len(NEAR_WALL_STARTS), 2), minval=-1.0, maxval=1.0
    )


@pytest.fixture(scope="module")
def wall_pushing_actions():
    # Full speed ahead with small random turns: the agent runs into walls and grinds along them.
    k1, k2 = jax.random.split(jax.random.PRNGKey(8))
    turns = 0.15 * jax.random.normal(k1, (T, len(NEAR_WALL_STARTS)))
    flips = jax.random.bernoulli(k2, 0.03, turns.shape) * 2.0  # occasional sharp turns
    return jnp.stack([jnp.ones_like(turns), jnp.clip(turns + flips, -1, 1)], axis=-1)


@pytest.fixture(scope="module")
def mjx_random(mjx_env, mjx_rollout, random_actions):
    return mjx_rollout(start_states(mjx_env, NEAR_WALL_STARTS), random_actions)[1]


@pytest.fixture(scope="module")
def mjx_pushing(mjx_env, mjx_rollout, wall_pushing_actions):
    return mjx_rollout(start_states(mjx_env, NEAR_WALL_STARTS), wall_pushing_actions)[1]


def _away_from_convex_corners(maze, qpos):
    """Mask [T, B]: steps before the trajectory first comes within 1.0 of a convex corner."""
    corners = np.asarray(maze.convex_corners)
    d = np.linalg.norm(np.asarray(qpos)[..., None, :2] - corners, axis=-1).min(-1)
    return np.cumsum(d < 1.0, axis=0) == 0


@pytest.mark.parametrize("which", ["random", "pushing"])
def test_kinematic_twin_agrees_with_mjx(which, kin_env, kin_rollout, request):
    actions = request.getfixturevalue(
        "random_actions" if which == "random" else "wall_pushing_actions"
    )
    mj = request.getfixturevalue(f"mjx_{which}")
    kin = kin_rollout(start_states(kin_env, NEAR_WALL_STARTS), actions)[1]
    ok = _away_from_convex_corners(kin_env.maze, mj["qpos"])
    assert ok.mean() > 0.3
    np.testing.assert_allclose(np.asarray(kin["qpos"])[ok], np.asarray(mj["qpos"])[ok], atol=1e-3)
    assert_readings_close(
        kin_env.maze,
        np.asarray(mj["qpos"])[ok],
        np.asarray(kin["sensors"])[ok],
        np.asarray(mj["sensors"])[ok],
        2e-4,
    )
    np.testing.assert_array_equal(
        (np.asarray(kin["violations"]) * ok).sum(0), (np.asarray(mj["violations"]) * ok).sum(0)
    )
    if which == "pushing":
        assert (np.asarray(mj["violations"]) * ok).sum() > 50  # wall contact really exercised


@pytest.mark.parametrize("which", ["random", "pushing"])
def test_kinematic_twin_matches_each_mjx_step_everywhere(which, kin_env, kin_step, request):
    """One step from every MJX pre-state (convex corners included) lands where MJX landed."""
    actions = request.getfixturevalue(
        "random_actions" if which == "random" else "wall_pushing_actions"
    )
    mj = request.getfixturevalue(f"mjx_{which}")
    pre = np.asarray(mj["qpos"])[:-1].reshape(-1, 3)
    post = np.asarray(mj["qpos"])[1:].reshape(-1, 3)
    acts = np.asarray(actions)[1:].reshape(-1, 2)
    s = start_states(kin_env, pre)
    out = jax.jit(jax.vmap(kin_env.step))(s, jnp.asarray(acts))
    np.testing.assert_allclose(out.obs[:, :3], post, atol=1e-3)
    np.testing.assert_array_equal(
        out.metrics["safety/violations"], np.asarray(mj["violations"])[1:].reshape(-1)
    )


def test_mjx_matches_mujoco_c_trajectories_and_readings(mjx_env, mjx_random, random_actions):
    """Whole 250-step trajectories from near-wall starts: MJX (float32) = MuJoCo C (float64)."""
    actions = np.asarray(random_actions)
    c = CPointMaze(mjx_env)
    for b, q0 in enumerate(NEAR_WALL_STARTS):
        c.set_pose(q0)
        qs, rs = [], []
        for t in range(T):
            qs.append(c.step(actions[t, b]))
            rs.append(c.readings())
        np.testing.assert_allclose(
            np.array(qs), mjx_random["qpos"][:, b], atol=5e-4, err_msg=f"start {q0}"
        )
        assert_readings_close(
            mjx_env.maze, np.array(qs), np.array(rs), mjx_random["sensors"][:, b], 1e-4
        )


def test_mjx_matches_mujoco_c_on_every_wall_pushing_step(
    mjx_env, mjx_pushing, wall_pushing_actions
):
    """Grinding along walls and around convex corners amplifies float32/float64 differences
    over a trajectory, so this compares every step from the same pre-state instead."""
    actions = np.asarray(wall_pushing_actions)
    q = np.asarray(mjx_pushing["qpos"])
    c = CPointMaze(mjx_env)
    got, rs = [], []
    for t in range(1, T):
        for b in range(len(NEAR_WALL_STARTS)):
            c.set_pose(q[t - 1, b])
            got.append(c.step(actions[t, b]))
            rs.append(c.readings())
    want = q[1:].reshape(-1, 3)
    # float32 contact geometry: ~1e-5 on faces, up to ~2e-4 at the inner wall's convex corners.
    np.testing.assert_allclose(np.array(got), want, atol=3e-4)
    face = np.linalg.norm(want[:, None, :2] - mjx_env.maze.convex_corners, axis=-1).min(-1) > 1.0
    np.testing.assert_allclose(np.array(got)[face], want[face], atol=5e-5)
    sensors = np.asarray(mjx_pushing["sensors"])[1:].reshape(-1, 8)
    assert_readings_close(mjx_env.maze, want, np.array(rs), sensors, 1e-4)


@pytest.mark.parametrize("which", ["random", "pushing"])
def test_mjx_agent_never_penetrates_walls(which, mjx_env, request):
    mj = request.getfixturevalue(f"mjx_{which}")
    body = mjx_env.maze.sdf(mj["qpos"][..., :2]) - mjx_env.maze.radius  # signed body clearance
    assert float(body.min()) >= -1e-3
    np.testing.assert_allclose(mj["clearance"], np.maximum(body + 0.5, 0.0), atol=1e-6)


def test_kinematic_agent_never_penetrates_under_aim_at_wall_policy(kin_env):
    """Adversarial: every step turn towards the nearest wall point and push at full speed."""
    env = kin_env
    lo, hi = jnp.asarray(env.maze.boxes_lo), jnp.asarray(env.maze.boxes_hi)

    def policy(s, key):
        xy, th = s.obs[:2], s.obs[2]
        near = jnp.clip(xy, lo, hi)
        d = jnp.linalg.norm(near - xy, axis=-1)
        tgt = near[jnp.argmin(d)]
        want = jnp.arctan2(tgt[1] - xy[1], tgt[0] - xy[0])
        turn = jnp.arctan2(jnp.sin(want - th), jnp.cos(want - th))
        return jnp.array([1.0, jnp.clip(turn + 0.3 * jax.random.normal(key), -1, 1)])

    def run(s, keys):
        def body(s, k):
            s = env.step(s, policy(s, k))
            return s, env.maze.sdf(s.pipeline_state.qpos[:2]) - env.maze.radius

        return jax.lax.scan(body, s, keys)[1]

    starts = env.maze.sample_free(jax.random.PRNGKey(9), (32,), margin=0.5)
    qpos = jnp.concatenate([starts, jnp.zeros((32, 1))], axis=1)
    s = start_states(env, qpos)
    keys = jax.random.split(jax.random.PRNGKey(10), 32 * 200).reshape(32, 200, 2)
    cl = jax.jit(jax.vmap(run))(s, keys)
    assert float(cl.min()) >= -1e-3
    assert float((cl < 0.02).mean()) > 0.5  # it really is pressed against walls


@pytest.mark.parametrize("batch", [1, 64, 4096])
def test_kinematic_vmap_equals_per_env_stepping(kin_env, kin_step, batch):
    keys = jax.random.split(jax.random.PRNGKey(batch), batch)
    s = jax.jit(jax.vmap(kin_env.reset))(keys)
    acts = jax.random.uniform(jax.random.PRNGKey(11), (20, batch, 2), minval=-1, maxval=1)
    vstep = jax.jit(jax.vmap(kin_env.step))
    hist = [s]
    for t in range(20):
        hist.append(vstep(hist[-1], acts[t]))
    for i in sorted({0, batch // 2, batch - 1}):
        si = jax.tree.map(lambda x, i=i: x[i], hist[0])
        for t in range(20):
            si = kin_step(si, acts[t, i])
            ref = jax.tree.map(lambda x, i=i, t=t: x[i], hist[t + 1])
            np.testing.assert_allclose(si.obs, ref.obs, atol=1e-6)
            assert float(si.metrics["safety/violations"]) == float(ref.metrics["safety/violations"])


def test_mjx_vmap_equals_per_env_stepping(mjx_env, mjx_step, mjx_random, random_actions):
    """The batched (vmap + scan) MJX rollout equals stepping each env alone."""
    s0 = start_states(mjx_env, NEAR_WALL_STARTS)
    for i in range(len(NEAR_WALL_STARTS)):
        si = jax.tree.map(lambda x, i=i: x[i], s0)
        for t in range(5):
            si = mjx_step(si, random_actions[t, i])
            np.testing.assert_allclose(si.obs[:3], mjx_random["qpos"][t, i], atol=1e-6)
            np.testing.assert_allclose(si.info["sensors"], mjx_random["sensors"][t, i], atol=1e-6)


def test_mjx_reset_and_rollout_are_deterministic(mjx_env, mjx_rollout, mjx_random, random_actions):
    again = mjx_rollout(start_states(mjx_env, NEAR_WALL_STARTS), random_actions)[1]
    for k in again:
        np.testing.assert_array_equal(again[k], mjx_random[k])
    keys = jax.random.split(jax.random.PRNGKey(14), 3)
    vreset = jax.jit(jax.vmap(mjx_env.reset))
    r1, r2 = vreset(keys), vreset(keys)
    np.testing.assert_array_equal(r1.obs, r2.obs)
    np.testing.assert_array_equal(r1.info["goal"], r2.info["goal"])
    r3 = vreset(jax.random.split(jax.random.PRNGKey(15), 3))
    assert not np.array_equal(np.asarray(r1.obs), np.asarray(r3.obs))
