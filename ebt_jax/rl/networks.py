"""Flax networks shared by the learners: MLPs, tanh-scaled actors and twin critics.

HIGL uses 300-300 ReLU MLPs for both levels; actors end in ``scale * tanh``.

The layers are :class:`Dense`, a drop-in for ``flax.linen.Dense`` (same parameter names) with
PyTorch's ``nn.Linear`` initialisation (kernel and bias uniform in ±1/sqrt(fan_in), as in HIGL's
networks; ``torch_init=False`` gives flax's lecun-normal kernel and zero bias) and whose bias
gradient is a dot product with ones instead of a sum over the batch axes. XLA:CPU reduces a middle axis of ``[seed, B, H]`` in a different order than the leading
axis of ``[B, H]``, so with plain ``nn.Dense`` a ``jax.vmap`` over seeds is not bit-identical to
per-seed runs; dot products and reductions over the minor axis are.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


@jax.custom_vjp
def add_bias(x: jnp.ndarray, bias: jnp.ndarray) -> jnp.ndarray:
    """``x [..., H] + bias [H]`` whose bias cotangent is ``ones @ dy`` (vmap-order stable)."""
    return x + bias


def _add_bias_fwd(x: jnp.ndarray, bias: jnp.ndarray) -> tuple[jnp.ndarray, None]:
    return x + bias, None


def _add_bias_bwd(_: None, dy: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    flat = dy.reshape(-1, dy.shape[-1])
    if flat.shape[-1] == 1:  # XLA turns a vector-vector dot into a reduce: sum the minor axis
        return dy, jnp.sum(flat[:, 0], keepdims=True)
    return dy, jnp.ones((flat.shape[0],), dy.dtype) @ flat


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
    """Two independent Q heads: ``(obs, goal, action) -> (q1 [...], q2 [...])``."""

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
