"""The evaluation unroll (brax's EvalWrapper under the agent interface): per-episode records agree
with the trajectories they come from."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ebt_jax.agents import make_agent
from ebt_jax.envs import PointMaze
from ebt_jax.train import preset
from ebt_jax.train.acting import evaluation_env, evaluation_unroll, training_unroll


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
