"""Novelty landmarks: Random Network Distillation and HIGL's novel-state store.

RND (HIGL ``RandomNetworkDistillation``): a predictor MLP is trained to match a frozen, randomly
initialised target MLP (both ``in -> 300 -> 300 -> 128``, ReLU); novelty of a state is
``0.5 * ||f(s) - f_target(s)||^2`` and the loss is the mean squared error over all outputs, Adam
lr 1e-3, batch 128 of low-level replay states. Initialisation is torch's ``nn.Linear`` default
(uniform in ±1/sqrt(fan_in)), as in HIGL.

Store (HIGL ``utils.PriorityQueue``): at the end of every episode all its states are scored;
stored entries whose landmark (achieved goal) lies within ``close_thr = 0.2`` of *any* newly
visited one are dropped (their novelty is out of date), then the union of kept and new entries is
cut to the ``n = 20`` highest scores. Stored scores are not re-scored (as HIGL). Static shapes:
the store is sorted by score, valid slots are ``[0, count)``, empty slots have score ``-inf``.
HIGL also deduplicates entries with an identical state and score (a Python ``set``); with
continuous states this never triggers and is not reproduced. Ties in score keep stored entries
before new ones, then by index.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import flax.struct
import jax
import jax.numpy as jnp
import optax
from jax.flatten_util import ravel_pytree

from ebt_jax.rl.networks import MLP, check_paired, resolve_paired


@dataclasses.dataclass(frozen=True)
class RNDConfig:
    """Random Network Distillation settings (HIGL PointMaze values)."""

    # Hidden widths of predictor and target; HIGL RndPredictor: 300-300.
    hidden: Sequence[int] = (300, 300)
    # Output feature size; HIGL --rnd_output_dim 128.
    out_dim: int = 128
    # Adam learning rate of the predictor; HIGL --rnd_lr 1e-3.
    lr: float = 1e-3
    # predictor and target as one batched pass in the update: True, False or "auto" (on GPU /
    # TPU, off on CPU); performance only (ebt_jax.rl.networks.resolve_paired)
    paired_passes: bool | str = "auto"

    def __post_init__(self):
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        if self.out_dim < 1 or any(h < 1 for h in self.hidden):
            raise ValueError(f"bad RND sizes: hidden={self.hidden}, out_dim={self.out_dim}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        check_paired(self.paired_passes)


@flax.struct.dataclass
class RNDState:
    """Predictor (trained), target (frozen) parameters and the predictor's Adam state."""

    predictor: dict
    target: dict
    opt_state: optax.OptState  # Adam over the flat (ravel_pytree) predictor parameters


def _net(config: RNDConfig) -> MLP:
    return MLP(config.hidden, config.out_dim)


def _optimizer(config: RNDConfig) -> optax.GradientTransformation:
    return optax.adam(config.lr)


def rnd_init(key: jax.Array, config: RNDConfig, in_dim: int) -> RNDState:
    """Fresh RND module for ``in_dim``-dimensional states (independent predictor/target inits)."""
    if not isinstance(in_dim, int) or in_dim < 1:
        raise ValueError(f"in_dim must be a positive int, got {in_dim!r}")
    kp, kt = jax.random.split(key)
    x = jnp.zeros((1, in_dim), jnp.float32)
    net = _net(config)
    predictor = net.init(kp, x)
    target = net.init(kt, x)
    return RNDState(predictor, target, _optimizer(config).init(ravel_pytree(predictor)[0]))


def _check_x(state: RNDState | FlatRNDState, x: jax.Array) -> None:
    # the flat form's layer shapes without unravelling the vector into the traced program
    flat = isinstance(state, FlatRNDState)
    target = jax.eval_shape(state.unravel, state.target) if flat else state.target
    in_dim = target["params"]["Dense_0"]["kernel"].shape[0]
    if x.ndim < 1 or x.shape[-1] != in_dim:
        raise ValueError(f"RND input must be [..., {in_dim}], got {x.shape}")


def rnd_novelty(config: RNDConfig, state: RNDState, x: jax.Array) -> jax.Array:
    """Novelty ``0.5 * ||f(x) - f_target(x)||^2``: ``x [..., in] -> [...]``."""
    _check_x(state, x)
    net = _net(config)
    diff = net.apply(state.predictor, x) - net.apply(state.target, x)
    return 0.5 * jnp.sum(diff**2, axis=-1)


@flax.struct.dataclass
class FlatRNDState:
    """An :class:`RNDState` with predictor and target as flat vectors: the form a scan of
    :func:`rnd_update_flat` steps carries (Adam is one elementwise pass; the network reads its
    layers as slices; the pair stacks as one array). :func:`rnd_flatten` / :func:`rnd_unflatten`
    convert."""

    predictor: jax.Array  # [P] predictor parameters (ravel_pytree)
    target: jax.Array  # [P] frozen target parameters (same layout)
    opt_state: optax.OptState
    # flat vector -> parameter pytree of the predictor or the target (static)
    unravel: Callable = flax.struct.field(pytree_node=False)


def rnd_flatten(state: RNDState) -> FlatRNDState:
    """``state`` with flat predictor and target (see :class:`FlatRNDState`)."""
    flat, unravel = ravel_pytree(state.predictor)
    return FlatRNDState(flat, ravel_pytree(state.target)[0], state.opt_state, unravel)


def rnd_unflatten(flat: FlatRNDState) -> RNDState:
    """Inverse of :func:`rnd_flatten`."""
    return RNDState(flat.unravel(flat.predictor), flat.unravel(flat.target), flat.opt_state)


def rnd_update(config: RNDConfig, state: RNDState, x: jax.Array) -> tuple[RNDState, dict]:
    """One Adam step on ``mean((f(x) - f_target(x))^2)`` over a batch ``x [B, in]``
    (:func:`rnd_update_flat` on the flattened state)."""
    flat, metrics = rnd_update_flat(config, rnd_flatten(state), x)
    return rnd_unflatten(flat), metrics


def rnd_update_flat(
    config: RNDConfig, state: FlatRNDState, x: jax.Array
) -> tuple[FlatRNDState, dict]:
    """:func:`rnd_update` on a :class:`FlatRNDState`."""
    _check_x(state, x)
    net = _net(config)
    if resolve_paired(config.paired_passes):
        # predictor and frozen target stacked: one batched pass
        def loss_fn(flat):
            both = jnp.stack([flat, jax.lax.stop_gradient(state.target)])
            feat = jax.vmap(lambda p: net.apply(state.unravel(p), x))(both)
            return jnp.mean((feat[0] - feat[1]) ** 2)
    else:
        target_feat = jax.lax.stop_gradient(net.apply(state.unravel(state.target), x))

        def loss_fn(flat):
            return jnp.mean((net.apply(state.unravel(flat), x) - target_feat) ** 2)

    loss, grads = jax.value_and_grad(loss_fn)(state.predictor)
    updates, opt_state = _optimizer(config).update(grads, state.opt_state, state.predictor)
    predictor = optax.apply_updates(state.predictor, updates)
    return state.replace(predictor=predictor, opt_state=opt_state), {"rnd/loss": loss}


@flax.struct.dataclass
class NovelStore:
    """Top-n most novel states, sorted by score; valid slots ``[0, count)``."""

    points: jax.Array  # [n, D] landmark (achieved goal) of each entry
    obs: jax.Array  # [n, O] full state of each entry (the planner values edges from it); O may be 0
    scores: jax.Array  # [n] novelty, -inf in empty slots
    count: jax.Array  # int32 [] number of valid entries

    @property
    def valid(self) -> jax.Array:
        """``[n] bool`` mask of filled slots."""
        return jnp.arange(self.scores.shape[0]) < self.count


def novel_store_init(n: int, dim: int = 2, obs_dim: int = 0) -> NovelStore:
    """Empty store of ``n`` entries with ``dim``-d landmarks and ``obs_dim``-d states."""
    if n < 1 or dim < 1 or obs_dim < 0:
        raise ValueError(f"bad store sizes n={n}, dim={dim}, obs_dim={obs_dim}")
    return NovelStore(
        points=jnp.zeros((n, dim), jnp.float32),
        obs=jnp.zeros((n, obs_dim), jnp.float32),
        scores=jnp.full((n,), -jnp.inf, jnp.float32),
        count=jnp.zeros((), jnp.int32),
    )


def novel_store_update(
    store: NovelStore,
    new_points: jax.Array,
    new_scores: jax.Array,
    close_thr: float = 0.2,
    *,
    new_obs: jax.Array | None = None,
    new_valid: jax.Array | None = None,
) -> NovelStore:
    """HIGL's store rule with static shapes: ``new_points [M, D], new_scores [M] -> store``.

    Drops stored entries within ``close_thr`` (Euclidean, on landmarks) of any valid new point,
    then keeps the ``n`` highest-scoring entries of (kept stored + valid new). ``new_obs [M, O]``
    is required when the store keeps states (O > 0); ``new_valid [M] bool`` masks padding.
    """
    n, d = store.points.shape
    o = store.obs.shape[1]
    if new_points.ndim != 2 or new_points.shape[1] != d:
        raise ValueError(f"new_points must be [M, {d}], got {new_points.shape}")
    m = new_points.shape[0]
    if new_scores.shape != (m,):
        raise ValueError(f"new_scores must be [{m}], got {new_scores.shape}")
    if o > 0 and (new_obs is None or new_obs.shape != (m, o)):
        got = None if new_obs is None else new_obs.shape
        raise ValueError(f"the store keeps states: new_obs must be [{m}, {o}], got {got}")
    if new_obs is None:
        new_obs = jnp.zeros((m, 0), jnp.float32)
    valid_new = jnp.ones((m,), bool) if new_valid is None else jnp.asarray(new_valid, bool)

    dist = jnp.linalg.norm(store.points[:, None, :] - new_points[None, :, :], axis=-1)  # [n, M]
    close = jnp.any((dist < close_thr) & valid_new[None, :], axis=1)
    keep_old = store.valid & ~close

    points = jnp.concatenate([store.points, new_points.astype(jnp.float32)], axis=0)
    obs = jnp.concatenate([store.obs, new_obs.astype(jnp.float32)], axis=0)
    scores = jnp.concatenate([store.scores, new_scores.astype(jnp.float32)], axis=0)
    ok = jnp.concatenate([keep_old, valid_new])
    scores = jnp.where(ok, scores, -jnp.inf)
    # A stable sort breaks score ties by lower index (stored before new); invalid entries sit at
    # -inf and are counted by the mask, not by their score.
    order = jnp.argsort(-scores, stable=True)[:n]
    count = jnp.minimum(jnp.sum(ok), n).astype(jnp.int32)
    filled = jnp.arange(n) < count
    return NovelStore(
        points=jnp.where(filled[:, None], points[order], 0.0),
        obs=jnp.where(filled[:, None], obs[order], 0.0),
        scores=jnp.where(filled, scores[order], -jnp.inf),
        count=count,
    )
