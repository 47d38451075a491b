"""Flax networks shared by the learners: MLPs, tanh-scaled actors and twin critics.

HIGL uses 300-300 ReLU MLPs for both levels; actors end in ``scale * tanh``.

The layers are :class:`Dense`, a drop-in for ``flax.linen.Dense`` (same parameter names) with
PyTorch's ``nn.Linear`` initialisation (kernel and bias uniform in ±1/sqrt(fan_in), as in HIGL's
networks; ``torch_init=False`` gives flax's lecun-normal kernel and zero bias) and whose bias
gradient sums the batch as the minor axis of the transposed cotangent. XLA:CPU reduces a middle
axis of ``[seed, B, H]`` in a different order than the leading axis of ``[B, H]``, so with plain
``nn.Dense`` a ``jax.vmap`` over seeds is not bit-identical to per-seed runs; dot products and
reductions over the minor axis are.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


@jax.custom_vjp
def add_bias(x: jnp.ndarray, bias: jnp.ndarray) -> jnp.ndarray:
    """``x [..., H] + bias [H]`` whose bias cotangent sums the batch as a minor axis (vmap-order
    stable)."""
    return x + bias


def _add_bias_fwd(x: jnp.ndarray, bias: jnp.ndarray) -> tuple[jnp.ndarray, None]:
    return x + bias, None


def _add_bias_bwd(_: None, dy: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    # The batch as the minor axis of dy^T: one reduce that fuses with the transpose (a product
    # with ones also reduces the minor axis, but XLA lowers it to a transpose copy, a dot and a
    # reshape: three kernels per layer of every backward pass instead of one).
    return dy, jnp.sum(dy.reshape(-1, dy.shape[-1]).T, axis=-1)


add_bias.defvjp(_add_bias_fwd, _add_bias_bwd)


def torch_uniform(fan_in: int):
    """PyTorch ``nn.Linear``'s initialiser for kernel and bias: uniform in ±1/sqrt(fan_in)."""
    bound = 1.0 / fan_in**0.5

    def init(key, shape, dtype=jnp.float32):
        return jax.random.uniform(key, shape, dtype, -bound, bound)

    return init


class Dense(nn.Module):
    """Affine layer ``[..., in] -> [..., features]`` like ``nn.Dense``, initialised like torch's
    ``nn.Linear`` (kernel and bias uniform in ±1/sqrt(in)); ``torch_init=False``: lecun-normal
    kernel and zero bias (flax's default)."""

    features: int
    torch_init: bool = True

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        fan_in = x.shape[-1]
        if self.torch_init:
            k_init = b_init = torch_uniform(fan_in)
        else:
            k_init, b_init = nn.initializers.lecun_normal(), nn.initializers.zeros_init()
        kernel = self.param("kernel", k_init, (fan_in, self.features), x.dtype)
        bias = self.param("bias", b_init, (self.features,), x.dtype)
        return add_bias(x @ kernel, bias)


class MLP(nn.Module):
    """ReLU MLP: ``[..., in] -> [..., out_dim]`` (no activation on the last layer)."""

    hidden: Sequence[int]
    out_dim: int
    torch_init: bool = True  # Dense initialisation: torch nn.Linear's, or flax's lecun-normal

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        for width in self.hidden:
            x = nn.relu(Dense(width, self.torch_init)(x))
        return Dense(self.out_dim, self.torch_init)(x)


class Actor(nn.Module):
    """Goal-conditioned deterministic actor: ``(obs [..., O], goal [..., G]) -> scale * tanh(.) [..., A]``."""

    hidden: Sequence[int]
    action_dim: int
    scale: float = 1.0
    torch_init: bool = True

    @nn.compact
    def __call__(self, obs: jnp.ndarray, goal: jnp.ndarray) -> jnp.ndarray:
        x = jnp.concatenate([obs, goal], axis=-1)
        return self.scale * jnp.tanh(MLP(self.hidden, self.action_dim, self.torch_init)(x))


class TwinCritic(nn.Module):
    """Two independent Q heads: ``(obs, goal, action) -> (q1 [...], q2 [...])``.

    The parameter layout ``{"q1": MLP, "q2": MLP}`` of the learners' initialisation; the learners
    evaluate both heads at once with :func:`twin_q` on :func:`stack_twin` of these parameters.
    """

    hidden: Sequence[int]
    torch_init: bool = True

    @nn.compact
    def __call__(
        self, obs: jnp.ndarray, goal: jnp.ndarray, action: jnp.ndarray
    ) -> tuple[jnp.ndarray, jnp.ndarray]:
        x = jnp.concatenate([obs, goal, action], axis=-1)
        q1 = MLP(self.hidden, 1, self.torch_init, name="q1")(x)[..., 0]
        q2 = MLP(self.hidden, 1, self.torch_init, name="q2")(x)[..., 0]
        return q1, q2


def stack_twin(params: dict) -> dict:
    """``TwinCritic`` parameters ``{"params": {"q1": t, "q2": t}}`` -> one tree with a leading [2].

    Each leaf of the result is ``stack([q1_leaf, q2_leaf])``: head h is ``leaf[h]``.
    """
    heads = params["params"]
    if set(heads) != {"q1", "q2"}:
        raise ValueError(f"expected TwinCritic params with heads q1, q2; got {sorted(heads)}")
    return {"params": jax.tree.map(lambda a, b: jnp.stack([a, b]), heads["q1"], heads["q2"])}


def unstack_twin(stacked: dict) -> dict:
    """Inverse of :func:`stack_twin`."""
    tree = stacked["params"]
    return {
        "params": {
            "q1": jax.tree.map(lambda x: x[0], tree),
            "q2": jax.tree.map(lambda x: x[1], tree),
        }
    }


def twin_q(stacked: dict, x: jnp.ndarray) -> jnp.ndarray:
    """Both Q heads in one pass: stacked params (leading [2]), ``x [..., in] -> q [2, ...]``.

    Layer by layer the two heads are one batched matmul (``vmap`` over the head axis of the
    parameters, the input shared), so the pair costs the operations of a single MLP. Equal to
    ``TwinCritic`` on the unstacked parameters (same maths per head).
    """
    layers = stacked["params"]
    n = len(layers)

    def head(p):
        h = x
        for i in range(n):
            layer = p[f"Dense_{i}"]
            h = add_bias(h @ layer["kernel"], layer["bias"])
            if i < n - 1:
                h = nn.relu(h)
        return h[..., 0]

    return jax.vmap(head)(layers)


# --- network passes over many rows ------------------------------------------------------------
# Rows per pass under pass_rows="auto" on CPU: the fastest of the pass sizes timed for the
# planner's pair values and HIRO relabelling (benchmarks/README.md, "Network passes").
CPU_PASS_ROWS = 2048


def check_pass_rows(rows, name: str = "pass_rows") -> None:
    """Raise unless ``rows`` is None, "auto" or an int >= 1 (``name`` in the message)."""
    if not (rows is None or rows == "auto" or (type(rows) is int and rows >= 1)):
        raise ValueError(f"{name} must be None, 'auto' or an int >= 1, got {rows!r}")


def resolve_pass_rows(rows: int | None | str) -> int | None:
    """Rows per network pass: None = one pass over every row (fewest operations, the GPU's
    choice), an int = passes of at most that many rows (on a CPU a pass whose activations fit
    the caches is faster: 12k rows of a 300-wide layer are 14 MB), "auto" = None on GPU / TPU and
    :data:`CPU_PASS_ROWS` on CPU (the backend being traced for). Performance only: the rows,
    and so the values, are the same."""
    check_pass_rows(rows)
    if rows != "auto":
        return rows
    return CPU_PASS_ROWS if jax.default_backend() == "cpu" else None


def check_paired(paired, name: str = "paired_passes") -> None:
    """Raise unless ``paired`` is True, False or "auto" (``name`` in the message)."""
    if not (paired is True or paired is False or paired == "auto"):
        raise ValueError(f"{name} must be True, False or 'auto', got {paired!r}")


def resolve_paired(paired: bool | str) -> bool:
    """Whether a learner runs each online network and its frozen partner (target actor,
    target critics, RND's target) as one batched pass: True / False, or "auto" = True on GPU /
    TPU, False on CPU (the backend being traced for). A pair is one kernel per layer instead of
    two, the fewer kernels a GPU step is bound by; its backward runs over both halves (the
    frozen half's gradient is zero and dropped), which on a CPU costs time (``benchmarks/
    learners.py``, ratio ``td3_paired_vs_separate``). Performance only: the values are the same up to the last bits of a
    batched matmul (tests/rl/test_td3_equivalence.py)."""
    check_paired(paired)
    if paired != "auto":
        return paired
    return jax.default_backend() != "cpu"


def row_passes(fn, rows_in, pass_rows: int | None):
    """``fn(rows_in)`` for a row-wise ``fn`` (a pytree of ``[N, ...]`` arrays, None leaves
    allowed, to an ``[N, ...]`` array) in ``ceil(N / pass_rows)`` equal passes of a
    ``lax.map`` (the last rows padded, their outputs dropped); one call when ``pass_rows`` is
    None or ``>= N``. Not ``lax.map(..., batch_size=)``: that vmaps a per-row function and runs
    the remainder as a second, differently shaped call; here every pass has one shape."""
    n = jax.tree.leaves(rows_in)[0].shape[0]
    if pass_rows is None or pass_rows >= n:
        return fn(rows_in)
    passes = -(-n // pass_rows)
    size = -(-n // passes)

    def split(a):
        a = jnp.pad(a, [(0, passes * size - n)] + [(0, 0)] * (a.ndim - 1))
        return a.reshape(passes, size, *a.shape[1:])

    out = jax.lax.map(fn, jax.tree.map(split, rows_in))
    return out.reshape(passes * size, *out.shape[2:])[:n]
