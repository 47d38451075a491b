"""HRAC adjacency network, as used by HIGL (``higl/train.py``, ``utils.train_adj_net``).

Achieved goals are rounded to integer cells (``np.round``, half to even, then int). Along every
stored trajectory, cells ``j = 1 .. int(k * adj_factor) - 1`` steps apart are labelled adjacent
(HIGL PointMaze: k = 10, adj_factor = 0.7, so pairs at most 6 steps apart), symmetrically; the
matrix also has ones on its diagonal and accumulates over the whole run. The embedding
``phi: 2 -> 128 -> 128 -> 128 -> 32`` (ReLU) is trained on visited cell pairs with the contrastive
loss ``mean(y * max(0, d - m_pos)) + mean((1 - y) * max(0, m_neg - d))``, ``d = sqrt(||phi(a) - phi(b)||^2 + 1e-12)``,
margins 1.0 / 1.2, Adam lr 2e-4, batch 64, 25 epochs over all visited pairs every retrain.

Static shapes: cells live on a fixed integer grid ``[cell_lo, cell_hi]`` (inclusive) instead of
HRAC's growing state list (capped at 1000 there); rounded points outside it are clipped onto its
border. Two training entry points: :func:`adjacency_update` (one step on a batch of uniformly
sampled visited pairs, with replacement) and :func:`adjacency_train_epochs` (HRAC's exact
schedule: each epoch a shuffled pass over all visited pairs ``i < j``, last batch partial).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.flatten_util import ravel_pytree

from ebt_jax.rl.networks import MLP


@dataclasses.dataclass(frozen=True)
class AdjacencyConfig:
    """HRAC adjacency network settings (HIGL PointMaze values)."""

    # Hidden widths of the embedding MLP; HIGL --r_hidden_dim 128, three layers (ANet).
    hidden: Sequence[int] = (128, 128, 128)
    # Embedding size; HIGL --r_embedding_dim 32.
    embed_dim: int = 32
    # Adam learning rate; HIGL --lr_r 2e-4.
    lr: float = 2e-4
    # Contrastive margin for adjacent pairs; HIGL --r_margin_pos 1.0.
    margin_pos: float = 1.0
    # Contrastive margin for non-adjacent pairs; HIGL --r_margin_neg 1.2.
    margin_neg: float = 1.2
    # Subgoal interval k; HIGL --manager_propose_freq 10.
    k: int = 10
    # Fraction of k defining adjacency: pairs < int(k * adj_factor) steps apart; HIGL PointMaze 0.7.
    adj_factor: float = 0.7
    # Pair batch size; HIGL --r_batch_size 64.
    batch_size: int = 64
    # Epochs over all visited pairs per retrain; HIGL --r_training_epochs 25.
    epochs: int = 25
    # Lowest integer cell coordinate (x, y); U-maze free space starts at -2.
    cell_lo: tuple[int, int] = (-2, -2)
    # Highest integer cell coordinate (x, y), inclusive; U-maze free space ends at 10.
    cell_hi: tuple[int, int] = (10, 10)

    def __post_init__(self):
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        object.__setattr__(self, "cell_lo", tuple(int(v) for v in self.cell_lo))
        object.__setattr__(self, "cell_hi", tuple(int(v) for v in self.cell_hi))
        if len(self.cell_lo) != 2 or len(self.cell_hi) != 2:
            raise ValueError("cell_lo and cell_hi must be (x, y) pairs")
        if any(h < lo for lo, h in zip(self.cell_lo, self.cell_hi, strict=True)):
            raise ValueError(f"cell_hi {self.cell_hi} must be >= cell_lo {self.cell_lo}")
        if not 0 < self.margin_pos <= self.margin_neg:
            raise ValueError("need 0 < margin_pos <= margin_neg (HRAC ContrastiveLoss)")
        if self.max_offset < 1:
            raise ValueError(f"int(k * adj_factor) - 1 = {self.max_offset} must be >= 1")
        if self.batch_size < 1 or self.epochs < 1 or self.embed_dim < 1:
            raise ValueError("batch_size, epochs and embed_dim must be >= 1")

    @property
    def max_offset(self) -> int:
        """Largest step distance labelled adjacent: ``int(k * adj_factor) - 1`` (6 for HIGL)."""
        return int(self.k * self.adj_factor) - 1

    @property
    def grid_shape(self) -> tuple[int, int]:
        """Cells along x and y."""
        return (self.cell_hi[0] - self.cell_lo[0] + 1, self.cell_hi[1] - self.cell_lo[1] + 1)

    @property
    def n_cells(self) -> int:
        """Number of grid cells C."""
        nx, ny = self.grid_shape
        return nx * ny

    @property
    def margin(self) -> float:
        """HIGL's ``r_margin = (margin_pos + margin_neg) / 2`` used by the landmark loss (1.1)."""
        return (self.margin_pos + self.margin_neg) / 2


@flax.struct.dataclass
class AdjacencyState:
    """Embedding parameters, Adam state, adjacency over cells and the visited-cell mask."""

    params: dict
    opt_state: optax.OptState  # Adam over the flat (ravel_pytree) embedding parameters
    adjacency: jax.Array  # [C, C] bool, symmetric, diagonal True
    visited: jax.Array  # [C] bool
    config: AdjacencyConfig = flax.struct.field(pytree_node=False)  # static: grid and window


def _optimizer(config: AdjacencyConfig) -> optax.GradientTransformation:
    return optax.adam(config.lr)


def adjacency_init(key: jax.Array, config: AdjacencyConfig) -> AdjacencyState:
    """Fresh embedding net, empty adjacency (identity) and no visited cells."""
    params = MLP(config.hidden, config.embed_dim).init(key, jnp.zeros((1, 2), jnp.float32))
    c = config.n_cells
    return AdjacencyState(
        params=params,
        opt_state=_optimizer(config).init(ravel_pytree(params)[0]),
        adjacency=jnp.eye(c, dtype=bool),
        visited=jnp.zeros((c,), bool),
        config=config,
    )


def embed(params: dict, xy: jax.Array) -> jax.Array:
    """Adjacency embedding phi: ``xy [..., 2] -> [..., E]`` (layer sizes read from ``params``)."""
    layers = params["params"]
    n = len(layers)
    widths = [layers[f"Dense_{i}"]["kernel"].shape[1] for i in range(n)]
    return MLP(tuple(widths[:-1]), widths[-1]).apply(params, xy)


def cell_index(config: AdjacencyConfig, xy: jax.Array) -> jax.Array:
    """Cell of each point: ``xy [..., 2] -> int32 [...]`` (round half to even, clipped to the grid)."""
    r = jnp.round(xy).astype(jnp.int32)
    lo = jnp.asarray(config.cell_lo, jnp.int32)
    hi = jnp.asarray(config.cell_hi, jnp.int32)
    r = jnp.clip(r, lo, hi) - lo
    return r[..., 0] * config.grid_shape[1] + r[..., 1]


def cell_centers(config: AdjacencyConfig) -> jax.Array:
    """Integer coordinates of every cell: ``[C, 2]`` float32 (HRAC trains on rounded states)."""
    nx, ny = config.grid_shape
    gx, gy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    pts = np.stack([gx.ravel(), gy.ravel()], -1) + np.asarray(config.cell_lo)
    return jnp.asarray(pts, jnp.float32)


def adjacency_labels(
    config: AdjacencyConfig, ag_traj: jax.Array, valid: jax.Array | None = None
) -> tuple[jax.Array, jax.Array]:
    """Adjacent cell pairs and visited cells of trajectories: ``ag_traj [N, T, 2] -> ([C, C], [C])``.

    ``adjacency[a, b]`` is True when cells a and b occur ``1 .. max_offset`` steps apart on some
    trajectory (both directions; the diagonal only through such pairs). ``visited`` marks the cells
    of every pair endpoint, as HRAC's state list. ``valid [N, T] bool`` masks padded steps.
    """
    if ag_traj.ndim != 3 or ag_traj.shape[-1] != 2:
        raise ValueError(f"ag_traj must be [N, T, 2], got {ag_traj.shape}")
    n, t, _ = ag_traj.shape
    ok = jnp.ones((n, t), bool) if valid is None else jnp.asarray(valid, bool)
    if ok.shape != (n, t):
        raise ValueError(f"valid must be [{n}, {t}], got {ok.shape}")
    cells = cell_index(config, ag_traj)
    c = config.n_cells
    offsets = range(1, min(config.max_offset, t - 1) + 1)
    a = jnp.concatenate([cells[:, :-j].ravel() for j in offsets])
    b = jnp.concatenate([cells[:, j:].ravel() for j in offsets])
    pair_ok = jnp.concatenate([(ok[:, :-j] & ok[:, j:]).ravel() for j in offsets])
    pair_ok = pair_ok.astype(jnp.int32)
    both = jnp.concatenate([pair_ok, pair_ok])
    adj = jnp.zeros((c * c,), jnp.int32).at[jnp.concatenate([a * c + b, b * c + a])].add(both)
    vis = jnp.zeros((c,), jnp.int32).at[jnp.concatenate([a, b])].add(both)
    return adj.reshape(c, c) > 0, vis > 0


def adjacency_add_trajectories(
    state: AdjacencyState, ag_traj: jax.Array, valid: jax.Array | None = None
) -> AdjacencyState:
    """Accumulate the labels of ``ag_traj [N, T, 2]`` into the state (HRAC's running adj_mat)."""
    adj, vis = adjacency_labels(state.config, ag_traj, valid)
    return state.replace(adjacency=state.adjacency | adj, visited=state.visited | vis)


def contrastive_loss(
    config: AdjacencyConfig, ex: jax.Array, ey: jax.Array, label: jax.Array, weight: jax.Array
) -> jax.Array:
    """HRAC ``ContrastiveLoss`` averaged over ``weight``-marked pairs: ``ex, ey [B, E], label [B]``."""
    d = jnp.sqrt(jnp.sum((ex - ey) ** 2, axis=-1) + 1e-12)
    y = label.astype(d.dtype)
    per = y * jnp.maximum(d - config.margin_pos, 0.0) + (1 - y) * jnp.maximum(
        config.margin_neg - d, 0.0
    )
    w = weight.astype(d.dtype)
    return jnp.sum(per * w) / jnp.maximum(jnp.sum(w), 1.0)


def _step(config, state, i, j, weight):
    """One Adam step on cell pairs ``(i, j)`` with per-pair ``weight`` (0 = padding)."""
    centers = cell_centers(config)
    label = state.adjacency[i, j]

    def loss_fn(params):
        return contrastive_loss(
            config, embed(params, centers[i]), embed(params, centers[j]), label, weight
        )

    loss, grads = jax.value_and_grad(loss_fn)(state.params)
    # Adam on the flat parameter vector: one elementwise pass instead of one per leaf.
    flat, unravel = ravel_pytree(state.params)
    updates, opt_state = _optimizer(config).update(ravel_pytree(grads)[0], state.opt_state, flat)
    params = unravel(optax.apply_updates(flat, updates))
    # A batch with no real pair must not move Adam (its moments would still decay).
    any_pair = jnp.sum(weight) > 0
    new = state.replace(params=params, opt_state=opt_state)
    new = jax.tree.map(lambda a, b: jnp.where(any_pair, a, b), new, state)
    return new, loss


def adjacency_update(
    config: AdjacencyConfig, state: AdjacencyState, key: jax.Array, batch_size: int | None = None
) -> tuple[AdjacencyState, dict]:
    """One contrastive step on ``batch_size`` visited pairs ``i != j`` drawn uniformly with replacement.

    No-op (params and Adam state unchanged) while fewer than two cells are visited.
    """
    b = config.batch_size if batch_size is None else int(batch_size)
    c = config.n_cells
    ki, kj = jax.random.split(key)
    logits = jnp.where(state.visited, 0.0, -jnp.inf)
    i = jax.random.categorical(ki, logits, shape=(b,))
    other = state.visited[None, :] & (jnp.arange(c)[None, :] != i[:, None])
    j = jax.random.categorical(kj, jnp.where(other, 0.0, -jnp.inf), axis=-1)
    enough = jnp.sum(state.visited) >= 2
    weight = jnp.broadcast_to(enough, (b,))
    i = jnp.where(enough, i, 0)
    j = jnp.where(enough, j, 0)
    new, loss = _step(config, state, i, j, weight)
    return new, {"adjacency/loss": loss}


def _all_pairs(c: int) -> tuple[np.ndarray, np.ndarray]:
    i, j = np.triu_indices(c, k=1)
    return i.astype(np.int32), j.astype(np.int32)


def adjacency_train_epochs(
    config: AdjacencyConfig, state: AdjacencyState, key: jax.Array, epochs: int | None = None
) -> tuple[AdjacencyState, dict]:
    """HRAC's retrain: ``epochs`` shuffled passes over all visited pairs ``i < j``, batches of 64.

    An epoch has ``ceil(P / batch_size)`` real batches for P visited pairs (the last one partial, as
    ``drop_last=False``); the loop runs the static maximum ``ceil(C (C - 1) / 2 / batch_size)`` and
    batches past the real ones are no-ops, so the trip count is the same under ``vmap``.
    """
    n_epochs = config.epochs if epochs is None else int(epochs)
    pi, pj = _all_pairs(config.n_cells)
    pi, pj = jnp.asarray(pi), jnp.asarray(pj)
    b = config.batch_size
    pair_ok = state.visited[pi] & state.visited[pj]
    n_pairs = jnp.sum(pair_ok)
    n_batches = (n_pairs + b - 1) // b
    total = pi.shape[0]
    pad = (-total) % b
    max_batches = (total + pad) // b

    def epoch(carry, ekey):
        st = carry
        # Valid pairs first, in random order.
        u = jax.random.uniform(ekey, (total,))
        order = jnp.argsort(jnp.where(pair_ok, u, 2.0))
        order = jnp.concatenate([order, jnp.zeros((pad,), order.dtype)])

        def body(k, c):
            st, loss_sum = c
            sl = jax.lax.dynamic_slice(order, (k * b,), (b,))
            w = (k * b + jnp.arange(b)) < n_pairs
            # Batches past the last visited pair have no weight and leave the state as it is.
            st, loss = _step(config, st, pi[sl], pj[sl], w)
            return st, loss_sum + jnp.where(k < n_batches, loss, 0.0)

        st, loss_sum = jax.lax.fori_loop(0, max_batches, body, (st, jnp.float32(0.0)))
        return st, loss_sum / jnp.maximum(n_batches, 1).astype(jnp.float32)

    state, losses = jax.lax.scan(epoch, state, jax.random.split(key, n_epochs))
    return state, {"adjacency/loss": losses[-1], "adjacency/pairs": n_pairs}
