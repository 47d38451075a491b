"""The HIGL agent's pieces: presets, the registry, observation masking, stored rewards, planner wiring."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ebt_jax.agents import AGENTS, agent_config, make_agent
from ebt_jax.agents.higl import HIGLAgent, acting, learner
from ebt_jax.agents.types import Episode
from ebt_jax.envs import PointMaze
from ebt_jax.rl import replay, td3
from ebt_jax.train import preset


def test_presets_differ_only_by_safety():
    h, s, e = agent_config("higl"), agent_config("higl_safe"), agent_config("ebt")
    assert not h.safe and s.safe and e.safe
    assert s.landmark_clearance == 0.5 and h.landmark_clearance == 0.0
    assert (h.k, h.subgoal_scale, h.low_discount, h.high_discount) == (10, 10.0, 0.95, 0.99)
    assert dataclasses.replace(s, name="higl", safe=False, landmark_clearance=0.0) == h


def test_registry_builds_every_agent_once_with_converted_configs():
    assert tuple(AGENTS) == ("higl", "higl_safe", "ebt")
    for name in AGENTS:
        cfg = preset("tiny", name)
        agent = make_agent(cfg, PointMaze.from_config(cfg.env))
        assert isinstance(agent, HIGLAgent) and agent.config.name == name
        assert agent.configs.low.masked_obs_dims == 2 and agent.configs.high.masked_obs_dims == 0
        assert agent.configs.high.action_scale == cfg.agent.subgoal_scale
    with pytest.raises(ValueError, match="unknown agent"):
        agent_config("hiro")


def _agent(name="higl", **agent_overrides):
    cfg = preset("tiny", name)
    cfg = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, **agent_overrides))
    agent = make_agent(cfg, PointMaze.from_config(cfg.env))
    return agent, agent.init(jax.random.PRNGKey(0))


@pytest.fixture(scope="module")
def small_agent():
    return _agent(hidden=(16, 16), initial_sample=32, n_landmark_coverage=6, n_landmark_novelty=3)


def test_low_level_sees_no_absolute_position(small_agent):
    agent, state = small_agent
    obs = jax.random.uniform(jax.random.PRNGKey(3), (4, agent.obs_dim), minval=-2.0, maxval=10.0)
    sg = jnp.ones((4, 2))
    shifted = obs.at[:, :2].add(3.0)
    np.testing.assert_array_equal(
        acting.low_action(agent, state, obs, sg), acting.low_action(agent, state, shifted, sg)
    )
    assert not np.allclose(
        acting.subgoal(agent, state, obs, sg), acting.subgoal(agent, state, shifted, sg)
    ), "the manager does see the position"


def _episode(agent, xy, violation, goal=(0.0, 8.0)):
    """A hand-made training episode of N envs standing still at ``xy [N, 2]`` with subgoal (1, 0)."""
    T, N = agent.env.episode_length, xy.shape[0]
    obs = jnp.zeros((T, N, agent.obs_dim)).at[:, :, :2].set(xy)
    return Episode(
        obs=obs,
        action=jnp.zeros((T, N, 2)),
        reward=-jnp.ones((T, N)),
        next_obs=obs,
        violation=jnp.broadcast_to(violation, (T, N)),
        goal=jnp.broadcast_to(jnp.asarray(goal), (T, N, 2)),
        extras=jnp.broadcast_to(jnp.asarray([1.0, 0.0]), (T, N, 2)),
    )


@pytest.mark.parametrize(
    "name, subgoal_penalty",
    [("higl", "relabelled"), ("higl_safe", "relabelled"), ("higl_safe", "stored")],
)
def test_stored_rewards_use_the_env_verdicts_and_penalise_only_safe_agents(name, subgoal_penalty):
    agent, state = _agent(name, subgoal_penalty=subgoal_penalty)
    # env 0 stands in open space, env 1 violates every step; subgoal (1, 0) from (2, 4) lies in
    # the inner wall of the U-maze (unsafe), from (0, 0) it is free
    xy = jnp.asarray([[0.0, 0.0], [2.0, 4.0]])
    assert np.asarray(agent.env.subgoal_unsafe(xy + jnp.asarray([1.0, 0.0]))).tolist() == [
        False,
        True,
    ]
    state, stats = learner.store_episode(agent, state, _episode(agent, xy, jnp.asarray([0.0, 1.0])))
    T, k = agent.env.episode_length, agent.config.k
    low = jax.tree.map(lambda x: x[: 2 * T], state.low_buf.data)
    pen = 10.0 if agent.config.safe else 0.0
    np.testing.assert_allclose(low.reward[0::2], -1.0)  # -||ag + sg - ag'|| = -1
    np.testing.assert_allclose(low.reward[1::2], -1.0 - pen)
    high = jax.tree.map(lambda x: x[: 2 * T // k], state.high_buf.data)
    # the subgoal penalty is in the stored reward only in "stored" mode
    sg_pen = pen if subgoal_penalty == "stored" else 0.0
    np.testing.assert_allclose(high.reward[0::2], -0.1 * k, rtol=1e-6)  # 0.1 * sum of k rewards
    np.testing.assert_allclose(high.reward[1::2], -0.1 * k - sg_pen, rtol=1e-6)
    assert float(stats["train/unsafe_subgoals"]) == 0.5


@pytest.mark.parametrize("subgoal_penalty", ["relabelled", "stored"])
def test_manager_update_penalises_the_subgoal_it_trains_on(subgoal_penalty, monkeypatch):
    """After HIRO's correction the manager trains on the relabelled subgoal: in "relabelled"
    mode C_sg judges that subgoal; in "stored" mode the proposal's verdict stays in the reward."""
    agent, state = _agent("higl_safe", subgoal_penalty=subgoal_penalty)
    xy = jnp.asarray(
        [[0.0, 0.0], [2.0, 4.0]]
    )  # proposal (1, 0): free from env 0, in a wall from env 1
    state, _ = learner.store_episode(agent, state, _episode(agent, xy, jnp.asarray([0.0, 0.0])))
    relabelled = jnp.asarray([-5.0, 0.0])  # out of bounds from both starts: unsafe
    monkeypatch.setattr(
        learner.relabel,
        "off_policy_correction",
        lambda key, actor, obs_seq, action_seq, ag_seq, subgoal, **kw: jnp.broadcast_to(
            relabelled, subgoal.shape
        ),
    )
    seen = {}

    def update(cfg, ts, batch, key, actor_extra_loss=None):
        seen["batch"] = batch
        return ts, {}

    monkeypatch.setattr(learner.td3, "update_flat", update)
    keys = jax.random.split(jax.random.PRNGKey(2), 4)
    learner.update_high(agent, state, td3.flatten(state.high), keys, False)
    batch = seen["batch"]
    np.testing.assert_array_equal(batch.action, jnp.broadcast_to(relabelled, batch.action.shape))
    ag = np.asarray(batch.obs[:, :2])
    from_wall_env = ag[:, 0] == 2.0  # env 1's segments: their proposal was unsafe
    assert from_wall_env.any() and (~from_wall_env).any()
    k = agent.config.k
    if subgoal_penalty == "relabelled":
        expected = np.full(len(ag), -0.1 * k - 10.0)  # the relabelled subgoal is unsafe for all
    else:
        expected = np.where(from_wall_env, -0.1 * k - 10.0, -0.1 * k)
    np.testing.assert_allclose(np.asarray(batch.reward), expected, rtol=1e-6)


def test_planner_returns_landmarks_or_goals(small_agent):
    agent, state = small_agent
    key = jax.random.PRNGKey(1)
    obs = jax.random.uniform(key, (100, agent.obs_dim), minval=-2.0, maxval=10.0)
    item = td3.Transition.zeros(agent.obs_dim, 2, 2)
    batch = jax.tree.map(lambda x: jnp.broadcast_to(x, (100,) + x.shape), item)
    state = state.replace(low_buf=replay.add(state.low_buf, batch._replace(obs=obs, next_obs=obs)))
    lm_obs, lm_xy = acting.training_landmarks(agent, state, key)
    assert lm_obs.shape == (9, agent.obs_dim) and lm_xy.shape == (9, 2)
    np.testing.assert_array_equal(lm_obs[:, :2], lm_xy)
    goals = jnp.array([[8.0, 8.0], [0.0, 8.0], [1.0, 1.0]])
    sel = jax.jit(lambda *a: acting.plan(agent, state, *a))(lm_obs, lm_xy, obs[:3], goals)
    assert sel.shape == (3, 2)
    for b in range(3):
        is_goal = np.allclose(sel[b], goals[b])
        is_lm = np.any(np.all(np.isclose(np.asarray(lm_xy), np.asarray(sel[b])), axis=1))
        assert is_goal or is_lm


def test_pair_values_use_relative_goal(small_agent):
    """Shifting source and target together leaves the value unchanged (the low level is position-free)."""
    agent, state = small_agent
    src = jnp.array([[1.0, 2.0, 0.3, 0, 0, 0, 0]])
    v1 = acting.pair_value(agent, state, src, src[:, :2], jnp.array([[4.0, 4.0]]))
    src2 = src.at[:, :2].add(3.0)
    v2 = acting.pair_value(agent, state, src2, src2[:, :2], jnp.array([[7.0, 7.0]]))
    np.testing.assert_allclose(v1, v2, rtol=1e-6)


def test_learner_scans_draw_the_keys_of_per_step_splits_and_average_their_metrics():
    key = jax.random.PRNGKey(3)
    got = learner._step_keys(key, 5, 4)
    want = jnp.stack([jax.random.split(k, 4) for k in jax.random.split(key, 5)])
    np.testing.assert_array_equal(got, want)

    xs = jnp.arange(6, dtype=jnp.float32)

    def step(c, x):
        return c + x, {"a": x * 0.5, "b": {"c": c}}

    carry, means = learner._mean_scan(step, jnp.float32(1.0), xs)
    _, stacked = jax.lax.scan(step, jnp.float32(1.0), xs)
    assert float(carry) == 16.0
    np.testing.assert_allclose(means["a"], stacked["a"].mean(), rtol=1e-6)
    np.testing.assert_allclose(means["b"]["c"], stacked["b"]["c"].mean(), rtol=1e-6)
    with pytest.raises(TypeError, match="float32 scalars"):
        learner._mean_scan(lambda c, x: (c, {"v": jnp.ones(2) * x}), 0.0, xs)
