"""RND novelty learning and the novel-state store against a plain-Python reference."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ebt_jax.hrl.novelty import (
    RNDConfig,
    novel_store_init,
    novel_store_update,
    rnd_init,
    rnd_novelty,
    rnd_update,
)

CFG = RNDConfig()


def states(key, lo, hi, n):
    """7-d point-maze-like states with xy uniform in [lo, hi]^2."""
    k1, k2 = jax.random.split(key)
    xy = jax.random.uniform(k1, (n, 2), minval=lo, maxval=hi)
    return jnp.concatenate([xy, 0.3 * jax.random.normal(k2, (n, 5))], axis=-1)


@pytest.fixture(scope="module")
def trained():
    seen = states(jax.random.key(1), 0.0, 2.0, 2000)
    st0 = rnd_init(jax.random.key(0), CFG, 7)

    @jax.jit
    def train(st, key):
        def body(st, k):
            idx = jax.random.randint(k, (128,), 0, seen.shape[0])
            return rnd_update(CFG, st, seen[idx])

        return jax.lax.scan(body, st, jax.random.split(key, 300))

    st, metrics = train(st0, jax.random.key(3))
    return st0, st, seen, metrics


def test_rnd_novelty_of_visited_states_falls_and_unseen_stay_high(trained):
    st0, st, seen, metrics = trained
    unseen = states(jax.random.key(2), 8.0, 10.0, 500)
    fresh_seen = states(jax.random.key(4), 0.0, 2.0, 500)  # same region, new samples
    before = float(jnp.mean(rnd_novelty(CFG, st0, fresh_seen)))
    after = np.asarray(rnd_novelty(CFG, st, fresh_seen))
    after_unseen = np.asarray(rnd_novelty(CFG, st, unseen))
    assert after.mean() < before / 20
    assert after_unseen.mean() > 5 * after.mean()
    assert np.mean(after_unseen > np.percentile(after, 90)) > 0.9
    loss = np.asarray(metrics["rnd/loss"])
    assert loss[-1] < loss[0] / 20


def test_rnd_target_is_frozen_and_shapes_checked(trained):
    st0, st, _, _ = trained
    for a, b in zip(jax.tree.leaves(st0.target), jax.tree.leaves(st.target), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert rnd_novelty(CFG, st, jnp.zeros((3, 4, 7))).shape == (3, 4)
    with pytest.raises(ValueError):
        rnd_novelty(CFG, st, jnp.zeros((3, 6)))
    with pytest.raises(ValueError):
        rnd_init(jax.random.key(0), CFG, 0)


def store_reference(store, pts, obs, scores, n, thr):
    """Plain-Python HIGL PriorityQueue rule: list of (point, obs, score)."""
    kept = [e for e in store if all(np.linalg.norm(e[0] - p) >= thr for p in pts)]
    kept = kept + list(zip(pts, obs, scores, strict=True))
    kept.sort(key=lambda e: -e[2])  # stable: stored before new on ties
    return kept[:n]


def test_novel_store_equals_plain_python_reference():
    rng = np.random.default_rng(0)
    n, thr = 20, 0.2
    store = novel_store_init(n, 2, obs_dim=3)
    ref = []
    update = jax.jit(novel_store_update, static_argnames=())
    for episode in range(15):
        m = int(rng.integers(1, 60))
        # Revisit earlier regions often so the discard rule triggers.
        centre = rng.uniform(0, 3, size=2)
        pts = (centre + rng.normal(scale=0.3, size=(m, 2))).astype(np.float32)
        obs = rng.normal(size=(m, 3)).astype(np.float32)
        scores = rng.exponential(size=m).astype(np.float32)
        if episode == 7:
            scores[:5] = ref[0][2] if ref else 1.0  # exact ties with a stored entry
        # Static padding as the trainer would pass it: 64 slots, the rest masked.
        pad = 64 - m
        valid = np.r_[np.ones(m, bool), np.zeros(pad, bool)]
        store = update(
            store,
            jnp.asarray(np.r_[pts, np.full((pad, 2), 1.0, np.float32)]),
            jnp.asarray(np.r_[scores, np.full(pad, 99.0, np.float32)]),
            thr,
            new_obs=jnp.asarray(np.r_[obs, np.zeros((pad, 3), np.float32)]),
            new_valid=jnp.asarray(valid),
        )
        ref = store_reference(ref, pts, obs, scores, n, thr)
        count = int(store.count)
        assert count == len(ref)
        np.testing.assert_array_equal(
            np.asarray(store.points[:count]), np.stack([e[0] for e in ref])
        )
        np.testing.assert_array_equal(np.asarray(store.obs[:count]), np.stack([e[1] for e in ref]))
        np.testing.assert_array_equal(np.asarray(store.scores[:count]), [e[2] for e in ref])
        assert np.all(np.isneginf(np.asarray(store.scores[count:])))


def test_novel_store_validates_shapes():
    store = novel_store_init(4, 2, obs_dim=3)
    with pytest.raises(ValueError):
        novel_store_update(store, jnp.zeros((5, 3)), jnp.zeros(5), new_obs=jnp.zeros((5, 3)))
    with pytest.raises(ValueError):
        novel_store_update(store, jnp.zeros((5, 2)), jnp.zeros(5))  # states required


def test_rnd_and_store_vmap_over_seeds_matches_per_seed_runs():
    """Store contents are bit-identical given the scores; RND outputs agree to float32 rounding
    (XLA's batched matmul on CPU may sum in a different order than the unbatched one)."""

    def run(key):
        k0, k1, k2 = jax.random.split(key, 3)
        st = rnd_init(k0, CFG, 7)
        x = states(k1, 0.0, 10.0, 128)
        st, _ = rnd_update(CFG, st, x)
        st, _ = rnd_update(CFG, st, x)
        nov = rnd_novelty(CFG, st, x)
        store = novel_store_update(novel_store_init(20, 2, 7), x[:, :2], nov, new_obs=x)
        y = states(k2, 0.0, 10.0, 128)
        store = novel_store_update(store, y[:, :2], rnd_novelty(CFG, st, y), new_obs=y)
        return nov, store

    keys = jax.random.split(jax.random.key(7), 3)
    nov_b, store_b = jax.jit(jax.vmap(run))(keys)
    for i, k in enumerate(keys):
        nov, store = jax.jit(run)(k)
        np.testing.assert_allclose(np.asarray(nov_b[i]), np.asarray(nov), rtol=1e-5)
        np.testing.assert_allclose(
            np.asarray(store_b.scores[i]), np.asarray(store.scores), rtol=1e-5
        )
        np.testing.assert_array_equal(np.asarray(store_b.points[i]), np.asarray(store.points))
        np.testing.assert_array_equal(np.asarray(store_b.count[i]), np.asarray(store.count))

    # Given identical inputs the store update itself is exact under vmap.
    def upd(key):
        k1, k2 = jax.random.split(key)
        x = states(k1, 0.0, 3.0, 64)
        s = novel_store_update(novel_store_init(8, 2, 7), x[:, :2], x[:, 3] ** 2, new_obs=x)
        y = states(k2, 0.0, 3.0, 64)
        return novel_store_update(s, y[:, :2], y[:, 3] ** 2, new_obs=y)

    sb = jax.jit(jax.vmap(upd))(keys)
    for i, k in enumerate(keys):
        s = jax.jit(upd)(k)
        for a, b in zip(jax.tree.leaves(sb), jax.tree.leaves(s), strict=True):
            np.testing.assert_array_equal(np.asarray(a[i]), np.asarray(b))


def test_flat_adam_update_equals_per_leaf_adam():
    """rnd_update's Adam on the flat parameter vector equals optax.adam leaf by leaf."""
    import optax
    from jax.flatten_util import ravel_pytree

    from ebt_jax.rl.networks import MLP

    cfg = RNDConfig(hidden=(32, 16), out_dim=8)
    st = rnd_init(jax.random.key(0), cfg, 7)
    net = MLP(cfg.hidden, cfg.out_dim)
    pred, opt = st.predictor, optax.adam(cfg.lr).init(st.predictor)
    for i in range(4):
        x = states(jax.random.key(10 + i), 0.0, 3.0, 64)
        target = net.apply(st.target, x)

        def loss_fn(p, x=x, target=target):
            return jnp.mean((net.apply(p, x) - target) ** 2)

        want_loss, grads = jax.value_and_grad(loss_fn)(pred)
        upd, opt = optax.adam(cfg.lr).update(grads, opt, pred)
        pred = optax.apply_updates(pred, upd)
        st, m = rnd_update(cfg, st, x)
        np.testing.assert_allclose(m["rnd/loss"], want_loss, rtol=1e-6)
    for a, b in zip(jax.tree.leaves(st.predictor), jax.tree.leaves(pred), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(
        st.opt_state[0].nu, ravel_pytree(opt[0].nu)[0], rtol=1e-5, atol=1e-12
    )


def test_a_scan_carrying_the_flat_rnd_state_equals_repeated_updates_bit_for_bit():
    from ebt_jax.hrl.novelty import rnd_flatten, rnd_unflatten, rnd_update_flat

    cfg = RNDConfig(hidden=(16, 16), out_dim=8)
    state = rnd_init(jax.random.key(0), cfg, 3)
    xs = jax.random.normal(jax.random.key(1), (5, 32, 3))

    def per_update(s, x):
        s, m = rnd_update(cfg, s, x)
        return s, m["rnd/loss"]

    def flat_step(s, x):
        s, m = rnd_update_flat(cfg, s, x)
        return s, m["rnd/loss"]

    want, want_loss = jax.jit(lambda s: jax.lax.scan(per_update, s, xs))(state)
    flat, got_loss = jax.jit(lambda s: jax.lax.scan(flat_step, rnd_flatten(s), xs))(state)
    got = rnd_unflatten(flat)
    for a, b in zip(
        jax.tree.leaves((got, got_loss)), jax.tree.leaves((want, want_loss)), strict=True
    ):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="RND input"):
        rnd_update_flat(cfg, rnd_flatten(state), jnp.zeros((4, 5)))


def test_paired_rnd_passes_give_the_separate_passes_numbers():
    """``paired_passes`` (predictor and target as one batched pass, the GPU's form) is a
    performance choice: vmapped over seeds, a scan of updates gives the same predictor, Adam
    state and losses (up to the last bits of a batched matmul); the target stays frozen."""
    from ebt_jax.hrl.novelty import rnd_flatten, rnd_update_flat

    cfgs = {p: RNDConfig(hidden=(16, 16), out_dim=8, paired_passes=p) for p in (False, True)}
    seeds = jax.random.split(jax.random.key(2), 3)
    xs = jnp.tile(jax.random.normal(jax.random.key(3), (1, 32, 3)), (6, 1, 1))  # one batch

    def run(cfg, seed):
        def step(s, x):
            s, m = rnd_update_flat(cfg, s, x)
            return s, m["rnd/loss"]

        return jax.lax.scan(step, rnd_flatten(rnd_init(seed, cfg, 3)), xs)

    out = {p: jax.jit(jax.vmap(lambda k, c=c: run(c, k)))(seeds) for p, c in cfgs.items()}
    for a, b in zip(jax.tree.leaves(out[True]), jax.tree.leaves(out[False]), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)
    start = jax.vmap(lambda k: rnd_flatten(rnd_init(k, cfgs[True], 3)))(seeds)
    np.testing.assert_array_equal(out[True][0].target, start.target)
    assert not np.allclose(out[True][0].predictor, start.predictor)
    assert np.all(out[True][1][:, -1] < out[True][1][:, 0])  # the loss on the batch fell
    with pytest.raises(ValueError, match="paired_passes"):
        RNDConfig(paired_passes="sometimes")
