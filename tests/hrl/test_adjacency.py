"""HRAC adjacency labels against a plain-Python port, and contrastive training that separates pairs."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ebt_jax.hrl.adjacency import (
    AdjacencyConfig,
    adjacency_add_trajectories,
    adjacency_init,
    adjacency_labels,
    adjacency_train_epochs,
    adjacency_update,
    cell_centers,
    cell_index,
    embed,
)

SMALL = AdjacencyConfig(cell_lo=(0, 0), cell_hi=(6, 6))


@functools.partial(jax.jit, static_argnums=(1, 2, 3, 4))
def walks(key, n, t, hi=6.0, step=0.4):
    """Random walks reflected into [0, hi]^2: [n, t, 2]."""
    k1, k2 = jax.random.split(key)
    start = jax.random.uniform(k1, (n, 1, 2), minval=0, maxval=hi)
    p = jnp.abs(start + jnp.cumsum(step * jax.random.normal(k2, (n, t, 2)), axis=1))
    return hi - jnp.abs(hi - p)


def hrac_reference(trajs, k, adj_factor):
    """The HIGL/HRAC loop in plain Python: sets of adjacent cell pairs and visited cells."""
    pairs, visited = set(), set()
    for traj in trajs:
        for i in range(len(traj)):
            for j in range(1, min(int(k * adj_factor), len(traj) - i)):
                s1 = tuple(np.round(traj[i]).astype(np.int32))
                s2 = tuple(np.round(traj[i + j]).astype(np.int32))
                visited |= {s1, s2}
                pairs |= {(s1, s2), (s2, s1)}
    return pairs, visited


@pytest.mark.parametrize("seed", range(4))
def test_labels_equal_plain_python_reference(seed):
    rng = np.random.default_rng(seed)
    cfg = AdjacencyConfig(adj_factor=float(rng.choice([0.5, 0.7, 1.0])))
    n, t = int(rng.integers(1, 6)), int(rng.integers(2, 40))
    trajs = np.asarray(walks(jax.random.key(seed), n, t, hi=9.0, step=0.7)) - 1.0
    trajs[0, :2] = [[0.5, 1.5], [2.5, -0.5]]  # exact halves: round half to even like numpy
    adj, vis = jax.jit(adjacency_labels, static_argnums=0)(cfg, jnp.asarray(trajs))
    adj, vis = np.asarray(adj), np.asarray(vis)
    pairs, visited = hrac_reference(trajs, cfg.k, cfg.adj_factor)
    centers = np.asarray(cell_centers(cfg)).astype(int)
    got_pairs = {
        (tuple(centers[a]), tuple(centers[b])) for a, b in zip(*np.nonzero(adj), strict=True)
    }
    got_visited = {tuple(centers[a]) for a in np.nonzero(vis)[0]}
    assert got_pairs == pairs
    assert got_visited == visited


def test_labels_respect_valid_mask_and_window():
    cfg = AdjacencyConfig()
    # A straight line one cell per step: cells i and i + j adjacent iff 1 <= j <= 6.
    line = jnp.stack([jnp.arange(12.0) - 1.0, jnp.zeros(12)], -1)[None]
    adj, vis = adjacency_labels(cfg, line)
    c = np.asarray(cell_index(cfg, line[0]))
    a = np.asarray(adj)
    for i in range(12):
        for j in range(12):
            assert a[c[i], c[j]] == (1 <= abs(i - j) <= 6), (i, j)
    valid = jnp.arange(12)[None] < 4
    adj_m, vis_m = adjacency_labels(cfg, line, valid)
    assert int(vis_m.sum()) == 4 and not bool(adj_m[c[3], c[5]])


def test_add_trajectories_accumulates_and_keeps_diagonal():
    st = adjacency_init(jax.random.key(0), SMALL)
    a = walks(jax.random.key(1), 2, 20)
    b = walks(jax.random.key(2), 2, 20)
    st = jax.jit(adjacency_add_trajectories)(jax.jit(adjacency_add_trajectories)(st, a), b)
    labels = jax.jit(adjacency_labels, static_argnums=0)
    adj_a, vis_a = labels(SMALL, a)
    adj_b, vis_b = labels(SMALL, b)
    np.testing.assert_array_equal(
        np.asarray(st.adjacency), np.asarray(adj_a | adj_b | jnp.eye(SMALL.n_cells, dtype=bool))
    )
    np.testing.assert_array_equal(np.asarray(st.visited), np.asarray(vis_a | vis_b))


@pytest.fixture(scope="module")
def trained():
    st = adjacency_init(jax.random.key(0), SMALL)
    st = adjacency_add_trajectories(st, walks(jax.random.key(1), 20, 100))
    train = jax.jit(adjacency_train_epochs, static_argnums=(0, 3))
    st_trained, metrics = train(SMALL, st, jax.random.key(2), 30)
    return st, st_trained, metrics


def pair_distances(params):
    e = np.asarray(embed(params, cell_centers(SMALL)))
    return np.linalg.norm(e[:, None] - e[None], axis=-1)


def test_training_separates_adjacent_from_far_pairs_by_the_margins(trained):
    st0, st, metrics = trained
    assert int(metrics["adjacency/pairs"]) == SMALL.n_cells * (SMALL.n_cells - 1) // 2
    adj = np.asarray(st.adjacency)
    pm = ~np.eye(SMALL.n_cells, dtype=bool) & np.asarray(st.visited)[:, None]
    centers = np.asarray(cell_centers(SMALL))
    grid = np.abs(centers[:, None] - centers[None]).max(-1)
    far = pm & ~adj & (grid >= 4)
    assert far.sum() > 200 and (pm & adj).sum() > 200
    d0, d = pair_distances(st0.params), pair_distances(st.params)
    # Untrained (torch-style init: a contracted embedding), far pairs are not beyond the negative
    # margin; trained they are, and adjacent pairs stay within the positive one.
    assert np.mean(d0[far] > SMALL.margin_neg) < 0.3
    assert np.mean(d[pm & adj] < SMALL.margin) > 0.8
    assert np.mean(d[pm & adj]) < SMALL.margin_pos
    assert np.mean(d[far] > SMALL.margin_neg) > 0.99
    assert float(metrics["adjacency/loss"]) < 0.05


def test_sampled_update_steps_lower_the_loss(trained):
    st0, _, _ = trained

    @jax.jit
    def run(st, key):
        def body(st, k):
            return adjacency_update(SMALL, st, k, 64)

        return jax.lax.scan(body, st, jax.random.split(key, 400))

    _, metrics = run(st0, jax.random.key(5))
    loss = np.asarray(metrics["adjacency/loss"])
    assert loss[-50:].mean() < 0.5 * loss[:50].mean()


def test_update_is_a_no_op_with_fewer_than_two_visited_cells():
    st = adjacency_init(jax.random.key(0), SMALL)
    new, _ = jax.jit(adjacency_update, static_argnums=0)(SMALL, st, jax.random.key(1))
    for a, b in zip(jax.tree.leaves(st), jax.tree.leaves(new), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_config_validation():
    with pytest.raises(ValueError):
        AdjacencyConfig(margin_pos=1.3, margin_neg=1.2)
    with pytest.raises(ValueError):
        AdjacencyConfig(adj_factor=0.1)
    assert AdjacencyConfig().max_offset == 6
    assert AdjacencyConfig().n_cells == 169
    with pytest.raises(ValueError):
        adjacency_labels(SMALL, jnp.zeros((3, 2)))


def test_adjacency_vmap_over_seeds_matches_per_seed_runs():
    """Labels and sampled pairs are bit-identical; trained weights agree to float32 rounding
    (XLA's batched matmul on CPU may sum in a different order than the unbatched one)."""

    def run(key):
        k0, k1, k2 = jax.random.split(key, 3)
        st = adjacency_init(k0, SMALL)
        st = adjacency_add_trajectories(st, walks(k1, 4, 30))
        st, _ = adjacency_update(SMALL, st, k2, 32)
        st, m = adjacency_train_epochs(SMALL, st, k2, 1)
        return st, m

    keys = jax.random.split(jax.random.key(3), 3)
    st_b, m_b = jax.jit(jax.vmap(run))(keys)
    for i, k in enumerate(keys):
        st, m = jax.jit(run)(k)
        np.testing.assert_array_equal(np.asarray(st_b.adjacency[i]), np.asarray(st.adjacency))
        np.testing.assert_array_equal(np.asarray(st_b.visited[i]), np.asarray(st.visited))
        np.testing.assert_array_equal(
            np.asarray(m_b["adjacency/pairs"][i]), np.asarray(m["adjacency/pairs"])
        )
        for a, b in zip(jax.tree.leaves(st_b.params), jax.tree.leaves(st.params), strict=True):
            np.testing.assert_allclose(np.asarray(a[i]), np.asarray(b), rtol=1e-5, atol=1e-6)


def test_update_equals_two_pass_per_leaf_adam_reference():
    """Adam on the flat parameter vector equals optax.adam leaf by leaf."""
    import optax

    from ebt_jax.hrl.adjacency import contrastive_loss

    st = adjacency_init(jax.random.key(0), SMALL)
    st = adjacency_add_trajectories(st, walks(jax.random.key(1), 4, 30))
    params, opt = st.params, optax.adam(SMALL.lr).init(st.params)
    centers = cell_centers(SMALL)
    for t in range(4):
        key = jax.random.key(20 + t)
        new, m = adjacency_update(SMALL, st, key, 32)
        # the pairs adjacency_update drew (same sampling code as the module)
        ki, kj = jax.random.split(key)
        i = jax.random.categorical(ki, jnp.where(st.visited, 0.0, -jnp.inf), shape=(32,))
        other = st.visited[None, :] & (jnp.arange(SMALL.n_cells)[None, :] != i[:, None])
        j = jax.random.categorical(kj, jnp.where(other, 0.0, -jnp.inf), axis=-1)

        def loss_fn(p, i=i, j=j, label=st.adjacency[i, j]):
            return contrastive_loss(
                SMALL, embed(p, centers[i]), embed(p, centers[j]), label, jnp.ones(32)
            )

        want, grads = jax.value_and_grad(loss_fn)(params)
        upd, opt = optax.adam(SMALL.lr).update(grads, opt, params)
        params = optax.apply_updates(params, upd)
        np.testing.assert_allclose(m["adjacency/loss"], want, rtol=1e-5)
        st = new
    for a, b in zip(jax.tree.leaves(st.params), jax.tree.leaves(params), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
    assert not np.allclose(
        np.asarray(jax.tree.leaves(params)[0]),
        np.asarray(jax.tree.leaves(adjacency_init(jax.random.key(0), SMALL).params)[0]),
    )
