"""The safety shield: zero violations on the kinematic twin by construction (property test over
random states and actions), the least change, batched execution with it, bad settings refused."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ebt_jax.agents import ebt
from ebt_jax.agents.ebt.scripted import scripted_components
from ebt_jax.agents.ebt.shield import Shield, ShieldConfig
from ebt_jax.envs import PointMaze

N = 4096


@functools.cache
def _env():
    return PointMaze(backend="kinematic", sensors=True, episode_length=200)


def _random_states(env, key, n, margin):
    k_xy, k_th, k_a = jax.random.split(key, 3)
    pool = np.asarray(env.maze.sample_free(k_xy, (20 * n,), margin))
    # three quarters within one move (0.2) of the margin: the states where a step can violate
    near = pool[np.asarray(env.clearance(jnp.asarray(pool))) < margin + 0.2]
    xy = jnp.asarray(np.concatenate([near[: 3 * n // 4], pool[: n - 3 * n // 4]]))
    theta = jax.random.uniform(k_th, (n,), minval=-np.pi, maxval=np.pi)
    qpos = jnp.concatenate([xy, theta[:, None]], axis=1)
    states = jax.vmap(lambda q: env.reset_to(q, jnp.zeros(2)))(qpos)
    # forward commands beyond the clip range too (the env clips them)
    actions = jax.random.uniform(k_a, (n, 2), minval=-1.5, maxval=1.5)
    return states, actions


@pytest.mark.parametrize("margin", [None, 0.3])
def test_shielded_steps_are_never_violations_on_the_twin(margin):
    env = _env()
    shield = Shield(env, ShieldConfig(margin=margin))
    m = shield.margin
    # start anywhere at least `m` from the walls, most of them close to one (the hard cases)
    states, actions = _random_states(env, jax.random.PRNGKey(0), N, m)

    @jax.jit
    def check(states, actions):
        iv = jax.vmap(shield)(states, actions)
        raw_next = jax.vmap(env.step)(states, actions)
        nxt = jax.vmap(env.step)(states, iv.action)
        up = jnp.minimum(iv.scale + 1.0 / shield.config.grid, 1.0)
        bigger = jax.vmap(lambda s, a, u: env.step(s, a.at[0].multiply(u)))(
            states, jnp.clip(actions, -1, 1), up
        )
        return iv, raw_next, nxt, bigger

    iv, raw_next, nxt, bigger = jax.device_get(check(states, actions))
    clear = np.asarray(env.clearance(jnp.asarray(nxt.pipeline_state.qpos[:, :2])))
    # the guarantee: exactly zero violations, every next clearance at least the margin
    assert np.sum(np.asarray(nxt.metrics["safety/violations"])) == 0
    assert (clear >= m).all()
    np.testing.assert_allclose(iv.clearance, clear, rtol=0, atol=0)
    raw_clear = np.asarray(env.clearance(jnp.asarray(raw_next.pipeline_state.qpos[:, :2])))
    unsafe = raw_clear < m
    assert unsafe.sum() > N // 40  # the sample has real work for the shield
    # safe actions pass unchanged; unsafe ones keep their turn and shrink the forward command
    np.testing.assert_array_equal(iv.action[~unsafe], np.asarray(actions)[~unsafe])
    assert (iv.scale[unsafe] < 1).all() and (iv.scale[~unsafe] == 1).all()
    a = np.clip(np.asarray(actions), -1, 1)
    np.testing.assert_allclose(iv.action[unsafe, 1], a[unsafe, 1])
    np.testing.assert_allclose(iv.action[unsafe, 0], iv.scale[unsafe] * a[unsafe, 0], rtol=1e-6)
    # the least change on the grid: the next grid scale up is unsafe (when it is not the refined)
    big_clear = np.asarray(env.clearance(jnp.asarray(bigger.pipeline_state.qpos[:, :2])))
    coarse = unsafe & (iv.scale * ShieldConfig().grid % 1 == 0)
    assert (big_clear[coarse] < m).all()


def test_shielded_episodes_have_zero_violations_and_record_interventions():
    env = _env()
    # a controller that drives straight into walls: without the shield it violates
    comp = scripted_components(env, [(4.0, 0.0), (8.0, 0.0), (8.0, 4.0), (8.0, 8.0), (4.0, 8.0)])
    comp = comp.replace(low_action_fn=lambda p, obs, sg: jnp.stack(
        [jnp.ones(obs.shape[:-1]), 0.3 * jnp.sin(7.0 * obs[..., 0] + obs[..., 1])], -1))  # fmt: skip
    key = jax.random.PRNGKey(3)
    config = ebt.ExecConfig(shield=ShieldConfig())
    for executor in ("tree", "policy"):
        plain = jax.device_get(ebt.run(executor, comp, env, (0.0, 8.0), key, 8, record=True))
        safe = jax.device_get(
            ebt.run(executor, comp, env, (0.0, 8.0), key, 8, config=config, record=True)
        )
        assert plain.stats["violations"].sum() > 0
        assert safe.stats["violations"].sum() == 0
        r = safe.records
        cut = r.valid & (r.shield_scale < 1)
        assert cut.sum() > 0
        np.testing.assert_allclose(r.action[cut][:, 0], r.shield_scale[cut] * r.raw_action[cut][:, 0],
                                   rtol=1e-6)  # fmt: skip
        same = r.valid & (r.shield_scale == 1)
        np.testing.assert_array_equal(r.action[same], r.raw_action[same])


def test_bad_shield_settings_are_refused():
    with pytest.raises(ValueError, match="grid"):
        ShieldConfig(grid=0)
    with pytest.raises(ValueError, match="margin"):
        ShieldConfig(margin=-1.0)
    with pytest.raises(ValueError, match="below the env's violation eps"):
        Shield(_env(), ShieldConfig(margin=0.001))
