"""The batched twin critic and flat Adam/Polyak give the numbers of the separate-head TD3."""

from __future__ import annotations

import dataclasses

import _td3_reference as ref
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

from ebt_jax.rl import networks, td3

OBS, GOAL, ACT, B = 5, 2, 2, 32


def _batch(key):
    k = jax.random.split(key, 6)
    return td3.Transition(
        obs=jax.random.normal(k[0], (B, OBS)),
        goal=jax.random.normal(k[1], (B, GOAL)),
        action=jnp.tanh(jax.random.normal(k[2], (B, ACT))),
        reward=jax.random.normal(k[3], (B,)),
        next_obs=jax.random.normal(k[4], (B, OBS)),
        next_goal=jax.random.normal(k[5], (B, GOAL)),
        done=(jnp.arange(B) % 7 == 0).astype(jnp.float32),
    )


def _ref_config(config: td3.TD3Config) -> ref.TD3Config:
    return ref.TD3Config(**dataclasses.asdict(config))


def test_twin_q_equals_two_separate_heads():
    critic = networks.TwinCritic(hidden=(16, 8))
    x = [jnp.ones((1, OBS)), jnp.ones((1, GOAL)), jnp.ones((1, ACT))]
    params = critic.init(jax.random.key(0), *x)
    obs, goal, act = (
        jax.random.normal(jax.random.key(i), (3, 4, d)) for i, d in enumerate((OBS, GOAL, ACT))
    )
    q1, q2 = critic.apply(params, obs, goal, act)
    q = networks.twin_q(networks.stack_twin(params), jnp.concatenate([obs, goal, act], -1))
    assert q.shape == (2, 3, 4)
    np.testing.assert_allclose(q[0], q1, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(q[1], q2, rtol=1e-6, atol=1e-6)
    back = networks.unstack_twin(networks.stack_twin(params))
    for a, b in zip(jax.tree.leaves(back), jax.tree.leaves(params), strict=True):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="heads q1, q2"):
        networks.stack_twin({"params": {"q1": {}}})


@pytest.mark.parametrize("policy_freq", [1, 2])
def test_updates_match_the_separate_head_per_leaf_reference(policy_freq):
    config = td3.TD3Config(hidden=(32, 16), policy_freq=policy_freq, masked_obs_dims=2)
    rconfig = _ref_config(config)
    key = jax.random.key(3)
    new = td3.init(key, config, OBS, GOAL, ACT)
    old = ref.init(key, rconfig, OBS, GOAL, ACT)
    # same initial numbers: the stacked critic is the two heads of the reference
    for a, b in zip(
        jax.tree.leaves(networks.unstack_twin(new.critic_params)),
        jax.tree.leaves(old.critic_params),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)

    def extra(a):
        return 0.3 * jnp.mean(jnp.square(a - 0.5))

    upd_new = jax.jit(lambda s, b, k: td3.update(config, s, b, k, actor_extra_loss=extra))
    upd_old = jax.jit(lambda s, b, k: ref.update(rconfig, s, b, k, actor_extra_loss=extra))
    for i in range(6):
        kb, ku = jax.random.split(jax.random.fold_in(key, i))
        batch = _batch(kb)
        new, m_new = upd_new(new, batch, ku)
        old, m_old = upd_old(old, ref.Transition(*batch), ku)
        for name in m_old:
            np.testing.assert_allclose(m_new[name], m_old[name], rtol=1e-5, atol=1e-6)
    pairs = [
        (new.actor_params, old.actor_params),
        (new.target_actor_params, old.target_actor_params),
        (networks.unstack_twin(new.critic_params), old.critic_params),
        (networks.unstack_twin(new.target_critic_params), old.target_critic_params),
    ]
    for got, want in pairs:
        for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    # Adam moments: flat vectors over the same parameters (critic in stacked order)
    np.testing.assert_allclose(
        new.actor_opt_state.mu, ravel_pytree(old.actor_opt_state.mu)[0], rtol=1e-5, atol=1e-7
    )
    want_nu = ravel_pytree(networks.stack_twin(old.critic_opt_state.nu))[0]
    np.testing.assert_allclose(new.critic_opt_state.nu, want_nu, rtol=1e-5, atol=1e-9)
    # the updates really moved the parameters (otherwise the comparison proves little)
    first = td3.init(key, config, OBS, GOAL, ACT)
    assert not np.allclose(ravel_pytree(first.critic_params)[0], ravel_pytree(new.critic_params)[0])


@pytest.mark.parametrize("policy_freq", [1, 2])
def test_a_scan_carrying_the_flat_state_equals_repeated_updates_bit_for_bit(policy_freq):
    config = td3.TD3Config(hidden=(16, 8), policy_freq=policy_freq, masked_obs_dims=1)
    state = td3.init(jax.random.key(0), config, OBS, GOAL, ACT)
    keys = jax.random.split(jax.random.key(1), 4)

    def extra(actions):
        return 0.1 * jnp.mean(actions**2)

    def per_update(s, k):
        s, m = td3.update(config, s, _batch(k), jax.random.fold_in(k, 1), extra)
        return s, m

    def flat_scan(s, k):
        return td3.update_flat(config, s, _batch(k), jax.random.fold_in(k, 1), extra)

    want, want_m = jax.jit(lambda s: jax.lax.scan(per_update, s, keys))(state)
    flat, got_m = jax.jit(lambda s: jax.lax.scan(flat_scan, td3.flatten(s), keys))(state)
    got = td3.unflatten(flat)
    assert jax.tree.structure(got) == jax.tree.structure(want)
    for a, b in zip(jax.tree.leaves((got, got_m)), jax.tree.leaves((want, want_m)), strict=True):
        np.testing.assert_array_equal(a, b)
    # the round trip is exact and the flat vectors are ravel_pytree's
    back = td3.unflatten(td3.flatten(state))
    for a, b in zip(jax.tree.leaves(back), jax.tree.leaves(state), strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(td3.flatten(state).critic, ravel_pytree(state.critic_params)[0])
