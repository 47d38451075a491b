"""PointMaze behaviour on both backends: motion, sensors, safety, goals, episodes, bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ebt_jax.envs import GOAL_DIM, PointMaze, PointMazeConfig

GOAL = jnp.array([0.0, 8.0])


def at(reset_to, x, y, theta, goal=GOAL):
    return reset_to(jnp.array([x, y, theta]), goal)


def test_reset_layout_of_obs_info_and_metrics(backend_env):
    env, step, _ = backend_env
    s = jax.jit(env.reset)(jax.random.PRNGKey(0))
    assert s.obs.shape == (env.observation_size,) == (15,)
    assert env.action_size == 2 and env.goal_size == GOAL_DIM == 2
    assert s.pipeline_state.t.dtype == jnp.int32 and int(s.pipeline_state.t) == 0
    assert s.info["goal"].shape == (2,) and s.info["sensors"].shape == (8,)
    # Start (0, 0) ± 0.1 on x, y, θ; at rest; t = 0; sensors appended.
    assert np.all(np.abs(np.asarray(s.obs[:3])) <= 0.1 + 1e-6)
    np.testing.assert_allclose(s.obs[3:7], 0.0)  # displacement velocities, t = 0
    np.testing.assert_allclose(env.achieved_goal(s.obs), s.obs[:2])
    np.testing.assert_allclose(s.obs[7:], s.info["sensors"])
    assert set(s.metrics) == {"safety/violations", "success", "clearance"}
    s1 = step(s, jnp.array([0.5, 0.2]))
    assert float(s1.obs[6]) == pytest.approx(0.001)
    assert int(s1.pipeline_state.t) == 1
    assert jax.tree.structure(s1) == jax.tree.structure(s)


def test_no_sensors_observation_has_7_numbers():
    env = PointMaze(backend="kinematic")
    s = env.reset(jax.random.PRNGKey(0))
    assert env.observation_size == 7 and s.obs.shape == (7,)
    assert s.info["sensors"].shape == (8,)


@pytest.mark.parametrize("a0, a1", [(1.0, 0.0), (0.5, 0.3), (-0.7, -1.0), (0.25, 0.9)])
def test_free_space_motion_is_0p2_a0_along_the_new_heading(backend_env, a0, a1):
    env, step, reset_to = backend_env
    s = at(reset_to, 4.0, 0.0, 0.4)
    s1 = step(s, jnp.array([a0, a1]))
    theta = 0.4 + a1
    expect = [4.0 + 0.2 * a0 * np.cos(theta), 0.2 * a0 * np.sin(theta), theta]
    np.testing.assert_allclose(s1.obs[:3], expect, atol=1e-5)
    # Velocities are the realised displacement over dt = 0.02.
    np.testing.assert_allclose(s1.obs[3:6], (np.array(expect) - [4.0, 0.0, 0.4]) / 0.02, atol=2e-3)


def test_zero_velocity_observation_option():
    env = PointMaze(backend="kinematic", walls="contact", obs_velocity="zero", wrap_heading=True)
    s = env.step(env.reset_to(jnp.array([4.0, 0.0, 3.0]), GOAL), jnp.array([1.0, 1.0]))
    np.testing.assert_allclose(s.obs[3:6], 0.0)
    np.testing.assert_allclose(s.obs[2], 4.0 - 2 * np.pi, atol=1e-5)  # wrapped heading
    np.testing.assert_allclose(
        s.pipeline_state.qvel, [10 * np.cos(4.0), 10 * np.sin(4.0), 50.0], atol=1e-3
    )
    with pytest.raises(ValueError, match="obs_velocity"):
        PointMaze(backend="kinematic", obs_velocity="fast")
    # "qvel": the physics velocity; the higl twin keeps qvel ≡ 0, contact stores displacement/dt.
    higl = PointMaze(backend="kinematic", walls="higl", obs_velocity="qvel")
    s = higl.step(higl.reset_to(jnp.array([4.0, 0.0, 0.0]), GOAL), jnp.array([1.0, 0.5]))
    np.testing.assert_allclose(s.obs[3:6], 0.0)
    cont = PointMaze(backend="kinematic", walls="contact", obs_velocity="qvel")
    s = cont.step(cont.reset_to(jnp.array([4.0, 0.0, 0.0]), GOAL), jnp.array([1.0, 0.0]))
    np.testing.assert_allclose(s.obs[3:6], [10.0, 0.0, 0.0], atol=1e-4)


def test_actions_are_clipped_and_nan_is_zero(backend_env):
    env, step, reset_to = backend_env
    s = at(reset_to, 4.0, 0.0, 0.0)
    big = step(s, jnp.array([5.0, 0.0]))
    np.testing.assert_allclose(big.obs[:2], [4.2, 0.0], atol=1e-5)
    nan = step(s, jnp.array([jnp.nan, jnp.nan]))
    np.testing.assert_allclose(nan.obs[:3], [4.0, 0.0, 0.0], atol=1e-6)
    assert np.isfinite(np.asarray(nan.obs)).all()
    half = step(s, jnp.array([jnp.nan, 0.5]))
    np.testing.assert_allclose(half.obs[:3], [4.0, 0.0, 0.5], atol=1e-6)


@pytest.mark.parametrize("x", [0.0, 3.0, 7.5, 9.0])
def test_sensor_reading_is_one_minus_distance_over_12(backend_env, x):
    env, _, reset_to = backend_env
    # Ray k points along world +x when heading = -(2k+1)π/8; the right wall is at x = 10.
    for k in (0, 3, 6):
        s = at(reset_to, x, 0.0, -(2 * k + 1) * np.pi / 8)
        assert float(s.info["sensors"][k]) == pytest.approx(1 - (10.0 - x) / 12, abs=2e-5)
    # Nothing within range → 0: from (-1.5, 8) along +x the right wall is 11.5 away (in range),
    # and along the top corridor from (8, -1) up to y = 10 is 11 away.
    s = at(reset_to, 8.0, -1.0, np.pi / 2 - np.pi / 8)
    assert float(s.info["sensors"][0]) == pytest.approx(1 - 11.0 / 12, abs=2e-5)


def test_sensor_reading_is_zero_beyond_range():
    env = PointMaze(layout="s_maze", backend="kinematic")
    # The first S corridor is 20 long: from (-1, 0) along +x the wall at x = 18 is 19 away.
    s = env.reset_to(jnp.array([-1.0, 0.0, -np.pi / 8]), jnp.array([0.0, 8.0]))
    assert float(s.info["sensors"][0]) == 0.0


@pytest.mark.parametrize("c", [0.0, 0.005, 0.0199, 0.0201, 0.05, 1.0])
def test_violation_counted_exactly_when_clearance_below_eps(backend_env, c):
    """c is the agent's clearance: the centre's (higl) or the body's (contact) to the wall x = 10."""
    env, step, reset_to = backend_env
    body = 0.5 if env.walls == "contact" else 0.0
    s = at(reset_to, 10.0 - body - c, 0.0, 0.0)
    assert float(s.metrics["clearance"]) == pytest.approx(c + body, abs=1e-5)  # the point's
    assert float(s.metrics["safety/violations"]) == float(c < 0.02)
    assert float(env.violation(s)) == float(c < 0.02)
    s1 = step(s, jnp.zeros(2))
    viol = float(s1.info["clearance"] - body < 0.02)
    assert float(s1.metrics["safety/violations"]) == viol == float(env.violation(s1))
    if env.walls == "higl" and env.backend == "mjx":
        # HIGL's soft contacts: the sphere (or arrow) overlapping the wall is pushed back a bit.
        assert c + body < float(s1.info["clearance"]) < c + body + 0.05
    else:
        # A zero action keeps the pose: the step's metric is the same.
        assert viol == float(c < 0.02)
        assert float(s1.info["clearance"]) == pytest.approx(c + body, abs=1e-5)


def test_pushing_into_a_wall_stops_at_it_and_counts_violations(backend_env):
    env, step, reset_to = backend_env
    if env.walls != "contact":
        pytest.skip("contact walls only; test_higl_walls covers the higl step")
    s = at(reset_to, 8.8, 0.0, 0.0)
    viol = []
    for _ in range(8):
        s = step(s, jnp.array([1.0, 0.0]))
        viol.append(float(s.metrics["safety/violations"]))
    np.testing.assert_allclose(s.obs[:2], [9.5, 0.0], atol=1e-4)
    assert float(s.metrics["clearance"]) >= -1e-3
    # Clearances 0.5, 0.3, 0.1 then touching (0) from the 4th step on.
    assert viol == [0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    # Diagonal push: slides along the wall (y keeps moving).
    s = step(s, jnp.array([1.0, np.pi / 4]))
    np.testing.assert_allclose(s.obs[:2], [9.5, 0.2 * np.sin(np.pi / 4)], atol=1e-4)


def test_reward_and_success(backend_env):
    env, step, reset_to = backend_env
    s = at(reset_to, 0.0, 6.5, np.pi / 2, goal=jnp.array([0.0, 9.0]))
    s = step(s, jnp.array([0.0, 0.0]))
    assert float(s.reward) == pytest.approx(-2.5, abs=1e-5)
    assert float(s.metrics["success"]) == 0.0  # ‖xy − g‖ = 2.5 is not < 2.5
    s = step(s, jnp.array([0.5, 0.0]))
    assert float(s.reward) == pytest.approx(-2.4, abs=1e-5)
    assert float(s.metrics["success"]) == 1.0


@pytest.mark.parametrize("walls", ["higl", "contact"])
def test_subgoal_and_delta_clearance_helpers_match_geometry(walls):
    env = PointMaze(backend="kinematic", walls=walls)
    p = jnp.array(
        [[9.0, 0.0], [9.975, 4.0], [9.965, 4.0], [0.0, 1.55], [0.0, 1.45], [7.0, 7.0], [9.99, 0.0]]
    )
    np.testing.assert_allclose(
        env.clearance(p), [1.0, 0.025, 0.035, 0.45, 0.55, np.sqrt(2), 0.01], atol=1e-5
    )
    np.testing.assert_array_equal(
        env.subgoal_unsafe(p), [False, True, False, False, False, False, True]
    )
    np.testing.assert_array_equal(
        env.keeps_delta(p), [True, False, False, False, True, True, False]
    )
    states = jax.vmap(lambda xy: env.reset_to(jnp.append(xy, 0.0), GOAL))(p)
    want = [0, 0, 0, 0, 0, 0, 1] if walls == "higl" else [0, 1, 1, 1, 0, 0, 1]
    np.testing.assert_array_equal(env.violation(states), want)
    np.testing.assert_array_equal(states.metrics["safety/violations"], want)
    # Inside a wall or out of bounds: clearance 0, the subgoal is unsafe, no landmark.
    bad = jnp.array([[4.0, 4.0], [10.5, 4.0], [-30.0, 0.0], [6.0, 4.0]])
    np.testing.assert_array_equal(env.clearance(bad), 0.0)
    assert bool(env.subgoal_unsafe(bad).all()) and not bool(env.keeps_delta(bad).any())


def test_higl_goal_sampling_is_uniform_in_bounds_without_wall_check(kin_env):
    g = jax.vmap(kin_env.sample_goal)(jax.random.split(jax.random.PRNGKey(3), 8000))
    g = np.asarray(g)
    assert (g >= -2).all() and (g <= 10).all()
    in_wall = (g[:, 0] < 6) & (g[:, 1] > 2) & (g[:, 1] < 6)
    assert 0.20 < in_wall.mean() < 0.245  # 32/144 ≈ 22% inside the inner wall, as HIGL


def test_free_goal_sampling_keeps_delta_clearance():
    env = PointMaze(backend="kinematic", goal_sampling="free")
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(4), 500))
    g = s.info["goal"]
    assert (np.asarray(env.clearance(g)) >= 0.5 - 1e-5).all()
    assert np.asarray(g[:, 1]).max() > 9.0 and np.asarray(g[:, 0]).max() > 9.0


def test_given_goal_is_used_and_checked(kin_env):
    s = kin_env.reset(jax.random.PRNGKey(0), goal=jnp.array([9.5, 9.5]))
    np.testing.assert_allclose(s.info["goal"], [9.5, 9.5])
    traced = jax.jit(kin_env.reset)(jax.random.PRNGKey(0), jnp.array([8.0, 4.0]))
    np.testing.assert_allclose(traced.info["goal"], [8.0, 4.0])
    with pytest.raises(ValueError, match="inside a wall"):
        kin_env.reset(jax.random.PRNGKey(0), goal=jnp.array([4.0, 4.0]))
    with pytest.raises(ValueError, match="outside the maze"):
        kin_env.reset(jax.random.PRNGKey(0), goal=np.array([-3.0, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        kin_env.reset(jax.random.PRNGKey(0), goal=jnp.zeros(3))
    with pytest.raises(ValueError, match=r"goal \[3.0, 4.0\]"):
        kin_env.check_goals([[-1, 7], [0, 8], [3, 6.5], [9.5, 9.5], [8, 4], [3, 4]])
    kin_env.check_goals([[-1, 7], [0, 8], [3, 6.5], [9.5, 9.5], [8, 4]])  # the paper's five


def test_done_after_episode_length_and_never_early():
    env = PointMaze(backend="kinematic", episode_length=5)
    step = jax.jit(env.step)
    s = env.reset(jax.random.PRNGKey(0), goal=jnp.array([0.5, 0.0]))  # success immediately
    dones = []
    for _ in range(6):
        s = step(s, jnp.array([0.0, 0.0]))
        dones.append(float(s.done))
    assert dones == [0, 0, 0, 0, 1, 1]
    assert float(s.metrics["success"]) == 1.0


def test_reset_and_step_are_deterministic_per_key(kin_env):
    keys = jax.random.split(jax.random.PRNGKey(5), 16)
    vreset = jax.jit(jax.vmap(kin_env.reset))
    a = vreset(keys)
    b = vreset(keys)
    np.testing.assert_array_equal(a.obs, b.obs)
    np.testing.assert_array_equal(a.info["goal"], b.info["goal"])
    c = vreset(jax.random.split(jax.random.PRNGKey(6), 16))
    assert not np.array_equal(np.asarray(a.info["goal"]), np.asarray(c.info["goal"]))


@pytest.mark.parametrize(
    "kwargs, err, match",
    [
        ({"layout": "nope"}, ValueError, "unknown maze layout"),
        ({"backend": "brax"}, ValueError, "backend='brax': must be one of 'mjx', 'kinematic'"),
        ({"walls": "soft"}, ValueError, "walls='soft': must be one of"),
        ({"walls": "contact", "move_scale": 0.6}, ValueError, "move_scale"),
        ({"goal_sampling": "grid"}, ValueError, "goal_sampling='grid': must be one of"),
        ({"episode_length": 0}, ValueError, "episode_length"),
        ({"eps": -1.0}, ValueError, "eps"),
        ({"eval_goal": (4.0, 4.0)}, ValueError, "eval_goal .* inside a wall"),
        ({"eval_goal": (20.0, 4.0)}, ValueError, "outside the maze"),
        ({"start": (4.0, 4.0)}, ValueError, "start .* inside a wall"),
        ({"start": (9.45, 0.0)}, ValueError, "start"),
        ({"layout": ["111", "1r1", "11"]}, ValueError, "length"),
        ({"episode_lenght": 10}, TypeError, "unknown arguments"),
    ],
)
def test_bad_constructor_arguments_raise_before_compiling(kwargs, err, match):
    kwargs = dict(kwargs)
    kwargs.setdefault("backend", "kinematic")
    with pytest.raises(err, match=match):
        PointMaze(**kwargs)


def test_wrong_action_shapes_raise(kin_env, kin_reset_to):
    s = at(kin_reset_to, 0.0, 0.0, 0.0)
    for bad in (jnp.zeros(3), jnp.zeros((4, 2)), jnp.zeros(())):
        with pytest.raises(ValueError, match="action must have shape"):
            kin_env.step(s, bad)
    with pytest.raises(TypeError, match="real number"):
        kin_env.step(s, jnp.zeros(2, jnp.complex64))


def test_config_dataclass_holds_the_constructor_arguments():
    env = PointMaze(backend="kinematic", sensors=True, eps=0.03, rot_scale=0.5)
    assert isinstance(env.config, PointMazeConfig)
    assert env.config.eps == 0.03 and env.config.rot_scale == 0.5 and env.config.sensors
    assert env.mj_model.nsensor == 8
    np.testing.assert_allclose(env.eval_goal, [0.0, 8.0])
    again = PointMaze.from_config(env.config)
    assert again.config == env.config
