"""The on-device circular replay buffer: uniform sampling, wrap-around, per-env order."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

from ebt_jax.rl import replay, td3


def _ids(n: int, start: int = 0) -> dict[str, jax.Array]:
    ids = jnp.arange(start, start + n, dtype=jnp.int32)
    return {"id": ids, "vec": jnp.stack([ids, -ids], axis=-1).astype(jnp.float32)}


EXAMPLE = {"id": jnp.zeros((), jnp.int32), "vec": jnp.zeros((2,), jnp.float32)}


def test_init_allocates_capacity_slots_per_leaf():
    buffer = replay.init(EXAMPLE, 7)
    assert buffer.data["id"].shape == (7,) and buffer.data["vec"].shape == (7, 2)
    assert buffer.data["id"].dtype == jnp.int32
    assert int(buffer.size) == 0 and int(buffer.position) == 0 and buffer.capacity == 7


def test_sampling_is_uniform_over_stored_items():
    # 37 of 50 slots filled: every stored item is equally likely, empty slots never appear.
    buffer = replay.add(replay.init(EXAMPLE, 50), _ids(37))
    draws = jax.jit(lambda k: replay.sample(buffer, k, 200_000))(jax.random.key(0))
    counts = np.bincount(np.asarray(draws["id"]), minlength=50)
    assert counts[37:].sum() == 0
    _, p = scipy.stats.chisquare(counts[:37])
    assert p > 1e-3, p
    np.testing.assert_array_equal(np.asarray(draws["vec"][:, 0]), np.asarray(draws["id"]))


def test_sampling_uniformity_check_detects_a_biased_sampler():
    # The chi-square check above can fail: the same draws restricted to a non-uniform subset fail.
    buffer = replay.add(replay.init(EXAMPLE, 50), _ids(37))
    ids = np.asarray(replay.sample(buffer, jax.random.key(0), 200_000)["id"])
    biased = np.concatenate([ids, ids[ids < 5][:2000]])
    _, p = scipy.stats.chisquare(np.bincount(biased, minlength=37))
    assert p < 1e-3


def test_wrap_around_overwrites_the_oldest_items():
    buffer = replay.init(EXAMPLE, 10)
    for start in range(0, 24, 4):  # six inserts of 4 items: ids 0..23
        buffer = replay.add(buffer, _ids(4, start))
    assert int(buffer.size) == 10 and int(buffer.position) == 24 % 10
    stored = sorted(np.asarray(buffer.data["id"]).tolist())
    assert stored == list(range(14, 24))  # the 10 newest survive
    # slot layout: item j lives at j % capacity
    np.testing.assert_array_equal(np.asarray(buffer.data["id"]) % 10, np.arange(10))


def test_batched_inserts_from_n_envs_keep_per_env_order():
    num_envs, steps, capacity = 3, 5, 12  # 15 items into 12 slots: wraps once
    buffer = replay.init({"env": jnp.zeros((), jnp.int32), "t": jnp.zeros((), jnp.int32)}, capacity)
    add = jax.jit(replay.add)
    for t in range(steps):
        buffer = add(buffer, {"env": jnp.arange(num_envs), "t": jnp.full((num_envs,), t)})
    env, t = np.asarray(buffer.data["env"]), np.asarray(buffer.data["t"])
    # reading slots from the oldest (at `position`) onwards gives each env's steps in order
    order = (int(buffer.position) + np.arange(capacity)) % capacity
    for e in range(num_envs):
        times = t[order][env[order] == e]
        assert times.tolist() == list(range(steps - capacity // num_envs, steps))


def test_add_and_sample_run_under_jit_and_scan():
    def body(buffer, start):
        return replay.add(buffer, _ids(3, 0) | {"id": start + jnp.arange(3)}), None

    buffer, _ = jax.lax.scan(body, replay.init(EXAMPLE, 8), jnp.arange(0, 30, 3))
    assert int(buffer.size) == 8
    assert sorted(np.asarray(buffer.data["id"]).tolist()) == list(range(22, 30))


def test_segment_items_round_trip_and_become_high_level_transitions():
    k, obs_dim, low_obs, act = 10, 5, 4, 2
    example = replay.Segment(
        obs=jnp.zeros(obs_dim),
        goal=jnp.zeros(2),
        subgoal=jnp.zeros(2),
        reward=jnp.zeros(()),
        next_obs=jnp.zeros(obs_dim),
        done=jnp.zeros(()),
        obs_seq=jnp.zeros((k, low_obs)),
        action_seq=jnp.zeros((k, act)),
        ag_seq=jnp.zeros((k + 1, 2)),
    )
    buffer = replay.init(example, 16)
    n = 4
    ag_seq = jnp.arange(n * (k + 1) * 2, dtype=jnp.float32).reshape(n, k + 1, 2)
    items = jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + x.shape), example)._replace(
        ag_seq=ag_seq, subgoal=jnp.ones((n, 2)), reward=jnp.arange(n, dtype=jnp.float32)
    )
    buffer = replay.add(buffer, items)
    batch = replay.sample(buffer, jax.random.key(0), 32)
    assert isinstance(batch, replay.Segment)
    assert batch.obs_seq.shape == (32, k, low_obs) and batch.ag_seq.shape == (32, k + 1, 2)
    np.testing.assert_array_equal(batch.ag, batch.ag_seq[:, 0])
    np.testing.assert_array_equal(batch.next_ag, batch.ag_seq[:, -1])
    relabelled = jnp.full((32, 2), 3.0)
    tr = batch.to_transition(relabelled)
    assert isinstance(tr, td3.Transition)
    np.testing.assert_array_equal(tr.action, relabelled)
    np.testing.assert_array_equal(tr.next_goal, batch.goal)
    np.testing.assert_array_equal(batch.to_transition().action, batch.subgoal)


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(ValueError, match="capacity"):
        replay.init(EXAMPLE, 0)
    buffer = replay.init(EXAMPLE, 4)
    with pytest.raises(ValueError, match="capacity"):
        replay.add(buffer, _ids(5))
    with pytest.raises(ValueError, match="leading"):
        replay.add(buffer, {"id": jnp.arange(3), "vec": jnp.zeros((2, 2))})
    with pytest.raises(ValueError, match="shape"):
        replay.add(buffer, {"id": jnp.arange(3), "vec": jnp.zeros((3, 5))})
    with pytest.raises(TypeError, match="structure"):
        replay.add(buffer, {"id": jnp.arange(3)})
    with pytest.raises(ValueError, match="batch_size"):
        replay.sample(buffer, jax.random.key(0), 0)
