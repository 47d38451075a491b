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
    fields = dataclasses.asdict(config)
    fields.pop("paired_passes")  # performance only: the reference has separate passes
    return ref.TD3Config(**fields)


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


@pytest.mark.parametrize("paired", [False, True])
@pytest.mark.parametrize("policy_freq", [1, 2])
def test_updates_match_the_separate_head_per_leaf_reference(policy_freq, paired):
    config = td3.TD3Config(
        hidden=(32, 16), policy_freq=policy_freq, masked_obs_dims=2, paired_passes=paired
    )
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


@pytest.mark.parametrize("policy_freq", [1, 2])
def test_paired_passes_give_the_separate_passes_numbers(policy_freq):
    """``paired_passes`` (online and target networks as one batched pass, the GPU's form) is a
    performance choice: vmapped over seeds as the trainer runs it, a scan of updates with the
    landmark-style extra loss gives the same parameters, optimizer states and metrics, up to
    the last bits of a batched matmul (XLA:CPU may pick another kernel for the pair)."""
    configs = {
        p: td3.TD3Config(
            hidden=(16, 8), policy_freq=policy_freq, masked_obs_dims=1, paired_passes=p
        )
        for p in (False, True)
    }
    seeds = jax.random.split(jax.random.key(5), 3)

    def extra(actions):
        return 0.2 * jnp.mean(jnp.abs(actions - 0.1))

    def run(config, seed):
        state = td3.flatten(td3.init(seed, config, OBS, GOAL, ACT))

        def body(s, k):
            return td3.update_flat(config, s, _batch(k), jax.random.fold_in(k, 1), extra)

        return jax.lax.scan(body, state, jax.random.split(seed, 5))

    out = {p: jax.jit(jax.vmap(lambda k, c=c: run(c, k)))(seeds) for p, c in configs.items()}
    for a, b in zip(jax.tree.leaves(out[True]), jax.tree.leaves(out[False]), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)
    # the updates moved the parameters and the actor loss is not trivially zero
    assert not np.allclose(out[True][0].actor[:, :5], out[True][0].target_actor[:, :5], atol=0)
    assert np.all(np.abs(out[True][1]["actor_loss"]).max(axis=1) > 0)


def test_paired_passes_must_be_true_false_or_auto():
    with pytest.raises(ValueError, match="paired_passes must be True, False or 'auto'"):
        td3.TD3Config(paired_passes="yes")
    with pytest.raises(ValueError, match="paired_passes"):
        td3.TD3Config(paired_passes=1)
    from ebt_jax.agents.config import PerfConfig

    with pytest.raises(ValueError, match="paired_passes"):
        PerfConfig(paired_passes=None)
    # "auto" follows the backend traced for: separate passes on this CPU
    assert networks.resolve_paired("auto") is (jax.default_backend() != "cpu")
