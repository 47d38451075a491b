"""The HIGL agent's pieces: presets, observation cleaning, rewards, planner wiring."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ebt_jax.agents import agent_config, higl
from ebt_jax.rl import replay


def test_presets_differ_only_by_safety():
    h, s, e = agent_config("higl"), agent_config("higl_safe"), agent_config("ebt")
    assert not h.safe and s.safe and e.safe
    assert s.landmark_clearance == 0.5 and h.landmark_clearance == 0.0
    assert (h.k, h.subgoal_scale, h.low_discount, h.high_discount) == (10, 10.0, 0.95, 0.99)


def test_low_level_sees_no_absolute_position():
    obs = jnp.arange(14.0).reshape(2, 7)
    out = higl.clean_obs(obs)
    np.testing.assert_array_equal(out[:, :2], 0.0)
    np.testing.assert_array_equal(out[:, 2:], obs[:, 2:])


@pytest.mark.parametrize("safe", [False, True])
def test_low_reward_penalises_only_safe_agents(safe):
    cfg = agent_config("higl_safe" if safe else "higl")
    ag, sg, nxt = (
        jnp.zeros((2, 2)),
        jnp.array([[1.0, 0.0], [1.0, 0.0]]),
        jnp.array([[0.5, 0.0], [1.0, 0.0]]),
    )
    clearance = jnp.array([0.01, 1.0])  # first step ends too close to a wall
    r = higl.low_reward(cfg, ag, sg, nxt, clearance)
    expected = np.array([-0.5 - (10.0 if safe else 0.0), 0.0])
    np.testing.assert_allclose(r, expected, atol=1e-6)


@pytest.fixture(scope="module")
def small_agent():
    cfg = agent_config(
        "higl", hidden=(16, 16), initial_sample=32, n_landmark_coverage=6, n_landmark_novelty=3
    )
    state = higl.init(jax.random.PRNGKey(0), cfg, 7, ((-2.0, -2.0), (10.0, 10.0)))
    return cfg, state


def test_planner_returns_landmarks_or_goals(small_agent):
    cfg, state = small_agent
    item = higl.LowItem(*(jnp.zeros(s) for s in [(7,), (2,), (), (7,), (2,), (2,), ()]))
    buf = replay.init(item, 256)
    key = jax.random.PRNGKey(1)
    obs = jax.random.uniform(key, (100, 7), minval=-2.0, maxval=10.0)
    buf = replay.add(buf, item._replace(obs=obs, next_obs=obs, action=jnp.zeros((100, 2)),
                                         reward=jnp.zeros(100), subgoal=jnp.zeros((100, 2)),
                                         next_subgoal=jnp.zeros((100, 2)), done=jnp.zeros(100)))  # fmt: skip
    lm_obs, lm_xy = higl.sample_landmarks(key, cfg, state, buf, lambda xy: jnp.ones(xy.shape[:-1]))
    assert lm_obs.shape == (9, 7) and lm_xy.shape == (9, 2)
    np.testing.assert_array_equal(lm_obs[:, :2], lm_xy)
    goals = jnp.array([[8.0, 8.0], [0.0, 8.0], [1.0, 1.0]])
    cur = obs[:3]
    sel = jax.jit(lambda *a: higl.plan(cfg, state, *a))(lm_obs, lm_xy, cur, goals)
    assert sel.shape == (3, 2)
    for b in range(3):
        is_goal = np.allclose(sel[b], goals[b])
        is_lm = np.any(np.all(np.isclose(np.asarray(lm_xy), np.asarray(sel[b])), axis=1))
        assert is_goal or is_lm


def test_pair_values_use_relative_goal(small_agent):
    """Shifting source and target together leaves the value unchanged (the low level is position-free)."""
    cfg, state = small_agent
    src = jnp.array([[1.0, 2.0, 0.3, 0, 0, 0, 0]])
    v1 = higl.pair_values(cfg, state, src[:, :2], jnp.array([[4.0, 4.0]]), src)
    src2 = src.at[:, :2].add(3.0)
    v2 = higl.pair_values(cfg, state, src2[:, :2], jnp.array([[7.0, 7.0]]), src2)
    np.testing.assert_allclose(v1, v2, rtol=1e-6)
