"""The env is a real brax env: registry, brax's own wrappers and one of brax's trainers run on it."""

import brax.envs
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.wrappers import training as brax_training

from ebt_jax.envs import BRAX_NAME, PointMaze, State


@pytest.fixture(scope="module")
def short_env():
    return PointMaze(backend="kinematic", episode_length=4)


def test_env_is_a_registered_brax_env_returning_brax_state(short_env):
    assert isinstance(short_env, brax.envs.Env)
    assert not isinstance(short_env, brax.envs.PipelineEnv)
    assert State is brax.envs.State
    s = short_env.reset(jax.random.PRNGKey(0))
    assert isinstance(s, brax.envs.State)
    made = brax.envs.get_environment(BRAX_NAME, backend="kinematic", walls="contact")
    assert isinstance(made, PointMaze) and made.walls == "contact"


def test_brax_training_wrappers_episode_and_auto_reset(short_env):
    """brax's VmapWrapper + EpisodeWrapper + AutoResetWrapper: done every 4 steps, then the
    episode restarts from the first state (brax's AutoReset restores the first pipeline state)."""
    env = brax_training.wrap(short_env, episode_length=4)
    s0 = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(1), 3))
    assert s0.obs.shape == (3, 7)
    step = jax.jit(env.step)
    s, dones, ts = s0, [], []
    for _ in range(9):
        s = step(s, jnp.ones((3, 2)))
        dones.append(np.asarray(s.done).tolist())
        ts.append(np.asarray(s.pipeline_state.t).tolist())
    assert [d[0] for d in dones] == [0, 0, 0, 1, 0, 0, 0, 1, 0]
    assert [t[0] for t in ts] == [1, 2, 3, 0, 1, 2, 3, 0, 1]  # the env's own clock is reset too
    assert [int(x) for x in np.asarray(s.info["steps"])] == [1, 1, 1]
    # After the reset the observation is the first one again (same start, t = 0).
    s4 = s0
    for _ in range(4):
        s4 = step(s4, jnp.ones((3, 2)))
    np.testing.assert_array_equal(s4.obs, s0.obs)
    np.testing.assert_array_equal(s4.pipeline_state.qpos, s0.pipeline_state.qpos)
    # brax's episode metrics aggregate the env's metrics (violations per episode).
    assert "safety/violations" in s.info["episode_metrics"]


def test_brax_eval_wrapper_counts_steps_to_goal_and_stops_on_success():
    env = PointMaze(backend="kinematic", terminate_on_success=True)
    ev = brax_training.EvalWrapper(brax_training.wrap(env, episode_length=env.episode_length))
    s = ev.reset(jax.random.split(jax.random.PRNGKey(3), 2))
    # Goal 3 ahead of env 0, far for env 1: env 0 succeeds (< 2.5) after 3 full-speed steps.
    goal = jnp.array([[3.0, 0.0], [0.0, 8.0]])
    qpos = jnp.zeros((2, 3))
    s = s.replace(pipeline_state=s.pipeline_state.replace(qpos=qpos), info=dict(s.info, goal=goal))
    step = jax.jit(ev.step)
    for _ in range(6):
        s = step(s, jnp.array([[1.0, 0.0], [0.0, 0.0]]))
    m = s.info["eval_metrics"]
    np.testing.assert_array_equal(m.active_episodes, [0.0, 1.0])
    np.testing.assert_array_equal(m.episode_steps, [3, 6])
    assert float(m.episode_metrics["success"][0]) == 1.0
    assert float(m.episode_metrics["safety/violations"].sum()) == 0.0


def _device_put_replicated(x, devices):
    """JAX's documented drop-in for ``jax.device_put_replicated`` (migrate_pmap.html)."""
    mesh = jax.sharding.Mesh(np.array(devices), ("d",))
    sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("d"))
    stacked = jax.tree.map(lambda a: jnp.stack([jnp.asarray(a)] * len(devices)), x)
    return jax.device_put(stacked, sharding)


def test_brax_ppo_trains_on_the_maze_end_to_end(monkeypatch):
    """brax's own PPO trainer, tiny budget, kinematic backend: proof it is a real brax env.

    brax 0.14.2's trainers call ``jax.device_put_replicated``, which JAX 0.10 removed (it raises
    AttributeError); the test puts JAX's documented replacement back for the trainer's run.
    That is a brax/JAX version gap, not an env one: the env itself needs nothing from it.
    """
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo

    if not hasattr(jax, "device_put_replicated"):
        monkeypatch.setattr(jax, "device_put_replicated", _device_put_replicated, raising=False)

    env = PointMaze(backend="kinematic", sensors=True, episode_length=20)
    seen = []
    make_inference, params, metrics = ppo.train(
        environment=env,
        num_timesteps=640,
        episode_length=20,
        num_envs=4,
        num_eval_envs=4,
        unroll_length=5,
        batch_size=4,
        num_minibatches=2,
        num_updates_per_batch=1,
        num_evals=2,
        seed=0,
        network_factory=lambda *a, **k: ppo_networks.make_ppo_networks(
            *a, **k, policy_hidden_layer_sizes=(8,), value_hidden_layer_sizes=(8,)
        ),
        progress_fn=lambda step, m: seen.append((step, m)),
    )
    assert len(seen) == 2 and seen[-1][0] >= 640
    last = seen[-1][1]
    assert np.isfinite(last["eval/episode_reward"]) and last["eval/episode_reward"] < 0
    assert "eval/episode_safety/violations" in last
    policy = make_inference(params, deterministic=True)
    s = env.reset(jax.random.PRNGKey(0))
    a, _ = policy(s.obs, jax.random.PRNGKey(1))
    assert a.shape == (2,) and bool(jnp.all(jnp.abs(a) <= 1.0))
