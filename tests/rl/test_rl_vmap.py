"""TD3 + replay under ``jax.jit(jax.vmap(...))`` over seeds equals per-seed runs, bit for bit."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ebt_jax.rl import replay, td3

OBS, GOAL, ACT, ENVS, STEPS = 3, 2, 2, 4, 25


def run(config: td3.TD3Config, key: jax.Array):
    """A seed's whole learner loop: fill a buffer from random data, sample, update."""
    init_key, loop_key = jax.random.split(key)
    state = td3.init(init_key, config, OBS, GOAL, ACT)
    example = td3.Transition(
        obs=jnp.zeros(OBS),
        goal=jnp.zeros(GOAL),
        action=jnp.zeros(ACT),
        reward=jnp.zeros(()),
        next_obs=jnp.zeros(OBS),
        next_goal=jnp.zeros(GOAL),
        done=jnp.zeros(()),
    )
    buffer = replay.init(example, capacity=64)  # wraps after 16 iterations

    def body(carry, key):
        state, buffer = carry
        data_key, explore_key, sample_key, update_key = jax.random.split(key, 4)
        k = jax.random.split(data_key, 4)
        obs = jax.random.normal(k[0], (ENVS, OBS))
        goal = jax.random.normal(k[1], (ENVS, GOAL))
        action = td3.explore(config, state.actor_params, obs, goal, explore_key, 1.0)
        items = td3.Transition(
            obs=obs,
            goal=goal,
            action=action,
            reward=jax.random.normal(k[2], (ENVS,)),
            next_obs=obs + 0.1,
            next_goal=goal,
            done=(jax.random.uniform(k[3], (ENVS,)) < 0.1).astype(jnp.float32),
        )
        buffer = replay.add(buffer, items)
        batch = replay.sample(buffer, sample_key, 16)
        state, metrics = td3.update(
            config,
            state,
            batch,
            update_key,
            actor_extra_loss=lambda a: 0.1 * jnp.mean(jnp.square(a - batch.goal)),
        )
        return (state, buffer), metrics

    (state, buffer), metrics = jax.lax.scan(
        body, (state, buffer), jax.random.split(loop_key, STEPS)
    )
    return state, buffer, metrics


@pytest.mark.parametrize("policy_freq", [1, 2])
def test_vmapped_seeds_are_bit_identical_to_per_seed_runs(policy_freq):
    config = td3.TD3Config(hidden=(32, 32), policy_freq=policy_freq)
    keys = jax.random.split(jax.random.key(7), 3)
    batched = jax.jit(jax.vmap(functools.partial(run, config)))(keys)
    single = jax.jit(functools.partial(run, config))
    for i in range(3):
        alone = single(keys[i])
        for got, want in zip(jax.tree.leaves(batched), jax.tree.leaves(alone), strict=True):
            np.testing.assert_array_equal(np.asarray(got)[i], np.asarray(want))
    # the seeds really differ (otherwise the comparison proves little)
    leaf = np.asarray(jax.tree.leaves(batched[0].actor_params)[0])
    assert not np.array_equal(leaf[0], leaf[1])
