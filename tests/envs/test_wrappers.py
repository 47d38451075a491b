"""Wrappers: vmap, auto-reset with fresh goals, evaluation episodes that end on success."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ebt_jax.envs import PointMaze
from ebt_jax.envs.wrappers import AutoResetWrapper, EvalWrapper, VmapWrapper


@pytest.fixture(scope="module")
def short_env():
    return PointMaze(backend="kinematic", episode_length=4)


def test_vmap_wrapper_batches_reset_and_step(short_env):
    env = VmapWrapper(short_env)
    s = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(0), 5))
    assert s.obs.shape == (5, 7) and s.info["goal"].shape == (5, 2)
    s = jax.jit(env.step)(s, jnp.ones((5, 2)))
    assert s.reward.shape == (5,) and env.observation_size == 7
    goals = jnp.tile(jnp.array([[0.0, 8.0]]), (5, 1))
    g = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(0), 5), goals)
    np.testing.assert_allclose(g.info["goal"], goals)


def test_auto_reset_starts_a_new_episode_with_a_new_goal(short_env):
    env = AutoResetWrapper(short_env)
    step = jax.jit(env.step)
    s = env.reset(jax.random.PRNGKey(1))
    goals, steps, dones = [s.info["goal"]], [], []
    for _ in range(9):
        prev = s
        s = step(s, jnp.array([1.0, 0.0]))
        goals.append(s.info["goal"])
        steps.append(int(s.info["steps"]))
        dones.append(float(s.done))
        # final_obs is the observation the step produced, before any reset.
        if s.done:
            assert float(s.info["final_obs"][6]) == pytest.approx(0.004)
            np.testing.assert_allclose(s.info["final_goal"], prev.info["goal"])
            assert float(s.obs[6]) == 0.0 and np.abs(np.asarray(s.obs[:2])).max() <= 0.1 + 1e-6
        else:
            np.testing.assert_array_equal(s.info["final_obs"], s.obs)
    assert dones == [0, 0, 0, 1, 0, 0, 0, 1, 0]
    assert steps == [1, 2, 3, 0, 1, 2, 3, 0, 1]
    assert not np.allclose(goals[3], goals[4]) and not np.allclose(goals[7], goals[8])
    np.testing.assert_allclose(goals[1], goals[3])
    assert jax.tree.structure(s) == jax.tree.structure(env.reset(jax.random.PRNGKey(2)))


def test_eval_wrapper_ends_on_success_and_freezes():
    env = EvalWrapper(PointMaze(backend="kinematic"))
    step = jax.jit(env.step)
    # Goal 3 ahead: success (< 2.5) after 3 full-speed steps (distance 2.4).
    s = env.reset(jax.random.PRNGKey(3), goal=jnp.array([3.0, 0.0]))
    s = s.replace(pipeline_state=s.pipeline_state.replace(qpos=jnp.zeros(3)))
    done, viol, steps = [], [], []
    for _ in range(6):
        s = step(s, jnp.array([1.0, 0.0]))
        done.append(float(s.done))
        steps.append(int(s.info["steps"]))
        viol.append(float(s.metrics["safety/violations"]))
    assert done == [0, 0, 1, 1, 1, 1]
    assert steps == [1, 2, 3, 3, 3, 3]  # timesteps to goal stays readable
    np.testing.assert_allclose(s.obs[:2], [0.6, 0.0], atol=1e-5)
    assert float(s.reward) == 0.0 and sum(viol) == 0.0
