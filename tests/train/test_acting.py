"""The evaluation unroll (brax's EvalWrapper under the agent interface): per-episode records agree
with the trajectories they come from."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ebt_jax.agents import make_agent
from ebt_jax.envs import PointMaze
from ebt_jax.train import preset
from ebt_jax.train.acting import evaluation_env, evaluation_unroll, scan_records, training_unroll


@pytest.fixture(scope="module")
def setup():
    cfg = preset("tiny", "higl_safe")
    env = PointMaze.from_config(cfg.env)
    agent = make_agent(cfg, env)
    return env, agent, agent.init(jax.random.PRNGKey(0))


def _violation_at(env, xy):
    """The env's verdict (``env.violation``) on states with the agent at ``xy [..., 2]``."""
    flat = jnp.asarray(xy).reshape(-1, 2)
    goal = jnp.zeros(2)
    states = jax.vmap(lambda p: env.reset_to(jnp.append(p, 0.0), goal))(flat)
    return np.asarray(env.violation(states)).reshape(np.shape(xy)[:-1])


def _evaluate(env, agent, state, goal, n=6):
    run = jax.jit(lambda s, k, g: evaluation_unroll(agent, evaluation_env(env), s, k, g, n))
    return jax.device_get(run(state, jax.random.PRNGKey(1), jnp.asarray(goal, jnp.float32)))


def test_goal_next_to_the_start_succeeds_on_the_first_step(setup):
    env, agent, state = setup
    episodes, traj = _evaluate(env, agent, state, (0.0, 2.0))  # within the success radius 2.5
    np.testing.assert_array_equal(episodes["success"], 1.0)
    np.testing.assert_array_equal(episodes["steps"], 1.0)
    np.testing.assert_array_equal(traj["active"][:, 0], 1.0)
    np.testing.assert_array_equal(traj["active"][:, 1:], 0.0)


def test_episode_records_match_their_trajectories(setup):
    env, agent, state = setup
    episodes, traj = _evaluate(env, agent, state, (8.0, 4.0))
    T = env.episode_length
    assert traj["xy"].shape == (6, T + 1, 2) and traj["subgoal"].shape == (6, T, 2)
    np.testing.assert_array_equal(episodes["steps"], traj["active"].sum(1))
    dist = np.linalg.norm(traj["xy"][:, 1:] - np.asarray([8.0, 4.0]), axis=-1)
    reached = (dist < env.config.success_radius) & (traj["active"] > 0)
    np.testing.assert_array_equal(episodes["success"], reached.any(1).astype(np.float32))
    # violations are counted on the active steps only, from the env's own verdict
    viol = _violation_at(env, traj["xy"][:, 1:])
    np.testing.assert_array_equal(episodes["violations"], (viol * traj["active"]).sum(1))


def test_training_unroll_records_the_env_verdicts(setup):
    env, agent, state = setup
    ep = jax.jit(lambda s, k: training_unroll(agent, env, s, k, 3))(state, jax.random.PRNGKey(2))
    T = env.episode_length
    assert ep.obs.shape == (T, 3, env.observation_size) and ep.extras.shape == (T, 3, 2)
    np.testing.assert_array_equal(ep.obs[1:], ep.next_obs[:-1])  # one continuing episode
    viol = _violation_at(env, env.achieved_goal(ep.next_obs))
    np.testing.assert_array_equal(ep.violation, viol)


def test_scan_records_returns_the_records_of_a_plain_scan_bit_for_bit():
    """The float32 records travel as one bit-joined row per step: every bit comes back (-0.0,
    NaN, inf, subnormals), other dtypes and the carry are untouched, and shapes are kept."""
    special = jnp.array([-0.0, jnp.nan, jnp.inf, 1e-45], jnp.float32)

    def step(c, x):
        c = c * 1.5 + x
        records = {
            "a": (c * special[0])[:, None],  # [N, 1]: -0.0 where c > 0
            "b": jnp.stack([c, -c, jnp.full_like(c, special[1])], -1),  # [N, 3] with NaN
            "flag": c > 0,  # bool stays as it is
            "count": jnp.full((3,), 7, jnp.int32),
            "tail": c[:, None, None] * special[2:, None] * jnp.ones((2,)),  # [N, 2, 2]: inf
        }
        return c, records

    carry = jnp.array([1.0, -2.0, 0.5], jnp.float32)
    xs = jnp.linspace(-1, 1, 4)[:, None] * jnp.ones((4, 3), jnp.float32)
    want = jax.jit(lambda c: jax.lax.scan(step, c, xs))(carry)
    got = jax.jit(lambda c: scan_records(step, c, xs, lead=1))(carry)
    assert jax.tree.structure(got) == jax.tree.structure(want)
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        assert a.shape == b.shape and a.dtype == b.dtype
        np.testing.assert_array_equal(np.asarray(a).view(np.uint8), np.asarray(b).view(np.uint8))
    assert np.isnan(np.asarray(got[1]["b"])[..., 2]).all() and np.signbit(got[1]["a"]).any()

    with pytest.raises(ValueError, match="share their first 1 axes"):
        scan_records(lambda c, x: (c, {"a": c, "b": c[:2]}), carry, xs, lead=1)
