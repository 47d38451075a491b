"""On-device circular replay buffers over any pytree item, with uniform sampling.

One buffer holds the transitions of all parallel environments: ``add`` writes the ``N`` items
of one vectorised step in order at ``position .. position + N - 1`` (wrapping), so item ``i``
of consecutive calls stays env ``i``'s trajectory, and the oldest items are overwritten once
``capacity`` is reached (HIGL's ``ReplayBuffer(maxsize=2e5)`` for each level).

The high-level buffer is the same structure with :class:`Segment` items that carry the
``k``-step low-level sequences HIRO's off-policy correction needs.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import flax.struct
import jax
import jax.numpy as jnp

from ebt_jax.rl.td3 import Transition

Array = jax.Array


@flax.struct.dataclass
class ReplayBuffer:
    """Fixed-capacity circular storage of pytree items as flat rows.

    Every item is stored as one row per dtype: the leaves of one dtype are flattened and laid
    side by side, so ``add`` is one scatter and ``sample`` one gather per dtype (not one per
    leaf); ``data`` gives the items back as a pytree with every leaf ``[capacity, ...]``.
    """

    rows: dict  # dtype name -> [capacity, D] rows (the leaves of that dtype, side by side)
    position: Array  # int32 [] next write index
    size: Array  # int32 [] number of valid items (<= capacity)
    capacity: int = flax.struct.field(pytree_node=False)  # static number of slots
    layout: Any = flax.struct.field(pytree_node=False)  # static _Layout of the item pytree

    @property
    def data(self) -> Any:
        """The stored items as a pytree like the example item, every leaf ``[..., capacity, ...]``."""
        return self.layout.unflatten(self.rows)


class _Layout(NamedTuple):
    """Where each leaf of an item lives: ``(dtype name, offset, shape)`` in leaf order."""

    treedef: Any
    leaves: tuple  # ((dtype name, offset, shape), ...)

    @staticmethod
    def of(example_item: Any) -> _Layout:
        leaves, treedef = jax.tree.flatten(example_item)
        widths: dict[str, int] = {}
        spec = []
        for leaf in leaves:
            shape = tuple(int(d) for d in jnp.shape(leaf))
            dtype = jnp.asarray(leaf).dtype.name
            spec.append((dtype, widths.get(dtype, 0), shape))
            widths[dtype] = widths.get(dtype, 0) + math.prod(shape)
        return _Layout(treedef, tuple(spec))

    def widths(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for dtype, offset, shape in self.leaves:
            out[dtype] = max(out.get(dtype, 0), offset + math.prod(shape))
        return out

    def flatten(self, items: Any, n: int) -> dict:
        """Items with leading ``[n]`` -> ``{dtype: [n, D]}`` rows."""
        parts: dict[str, list] = {}
        for (dtype, _, shape), leaf in zip(self.leaves, jax.tree.leaves(items), strict=True):
            if tuple(leaf.shape[1:]) != shape:
                raise ValueError(f"item shape {tuple(leaf.shape[1:])} != stored shape {shape}")
            parts.setdefault(dtype, []).append(jnp.reshape(leaf, (n, -1)).astype(dtype))
        return {dtype: jnp.concatenate(p, axis=1) for dtype, p in parts.items()}

    def unflatten(self, rows: dict) -> Any:
        """``{dtype: [..., D]}`` rows -> the item pytree with leaves ``[..., *shape]``."""
        leaves = []
        for dtype, offset, shape in self.leaves:
            r = rows[dtype]
            block = r[..., offset : offset + math.prod(shape)]
            leaves.append(block.reshape(r.shape[:-1] + shape))
        return jax.tree.unflatten(self.treedef, leaves)


class Segment(NamedTuple):
    """One high-level transition spanning ``k`` low-level steps (HIGL's manager buffer row).

    Batches carry a leading ``[B]``. ``ag_seq[0]`` / ``ag_seq[-1]`` are the achieved goals at
    the start / end of the segment (HIGL ``ag`` / ``ag_next``).
    """

    obs: Array  # [O] high-level observation at the segment start (HIGL x)
    goal: Array  # [G] final goal (HIGL g)
    subgoal: Array  # [S] relative subgoal proposed at the start (HIGL sgorig, S = 2)
    reward: Array  # [] summed (scaled) env reward over the k steps (+ the C_sg penalty if "stored")
    next_obs: Array  # [O] observation after the k steps (HIGL y)
    done: Array  # [] float, 1 = episode terminated inside the segment
    obs_seq: Array  # [k, O_low] low-level observations at which action_seq was taken
    action_seq: Array  # [k, A] low-level actions taken
    ag_seq: Array  # [k + 1, S] achieved goals, start to end

    @classmethod
    def zeros(cls, obs_dim: int, goal_dim: int, action_dim: int, k: int) -> Segment:
        """An all-zero segment (no batch axis) of ``k`` steps: the example item of a buffer."""
        z = jnp.zeros((), jnp.float32)
        o, g = jnp.zeros((obs_dim,), jnp.float32), jnp.zeros((goal_dim,), jnp.float32)
        return cls(
            obs=o, goal=g, subgoal=g, reward=z, next_obs=o, done=z,
            obs_seq=jnp.zeros((k, obs_dim), jnp.float32),
            action_seq=jnp.zeros((k, action_dim), jnp.float32),
            ag_seq=jnp.zeros((k + 1, goal_dim), jnp.float32),
        )  # fmt: skip

    @property
    def ag(self) -> Array:
        """Achieved goal at the segment start: ``[..., S]``."""
        return self.ag_seq[..., 0, :]

    @property
    def next_ag(self) -> Array:
        """Achieved goal at the segment end: ``[..., S]``."""
        return self.ag_seq[..., -1, :]

    def to_transition(self, subgoal: Array | None = None) -> Transition:
        """High-level TD3 transition: action = ``subgoal`` (relabelled) or the stored one.

        The goal does not change within a segment, so ``next_goal = goal`` (as in HIGL).
        """
        return Transition(
            obs=self.obs,
            goal=self.goal,
            action=self.subgoal if subgoal is None else subgoal,
            reward=self.reward,
            next_obs=self.next_obs,
            next_goal=self.goal,
            done=self.done,
        )


def _leading_dim(items: Any) -> int:
    leaves = jax.tree.leaves(items)
    if not leaves:
        raise ValueError("items has no array leaves")
    dims = {jnp.shape(leaf)[0] if jnp.ndim(leaf) > 0 else None for leaf in leaves}
    if len(dims) != 1 or None in dims:
        raise ValueError(
            f"every leaf of items needs the same leading [N], got {sorted(map(str, dims))}"
        )
    return int(dims.pop())


def init(example_item: Any, capacity: int) -> ReplayBuffer:
    """Empty buffer for items shaped like ``example_item`` (one item, no batch axis)."""
    if not isinstance(capacity, int) or isinstance(capacity, bool) or capacity <= 0:
        raise ValueError(f"capacity must be a positive int, got {capacity!r}")
    leaves = jax.tree.leaves(example_item)
    if not leaves:
        raise ValueError("example_item has no array leaves")
    layout = _Layout.of(example_item)
    rows = {dtype: jnp.zeros((capacity, w), dtype) for dtype, w in layout.widths().items()}
    zero = jnp.zeros((), jnp.int32)
    return ReplayBuffer(rows=rows, position=zero, size=zero, capacity=capacity, layout=layout)


def add(buffer: ReplayBuffer, items: Any) -> ReplayBuffer:
    """Write ``N`` items (leading [N], N static, N <= capacity) in order, wrapping around."""
    n = _leading_dim(items)
    if n > buffer.capacity:
        raise ValueError(f"cannot add {n} items to a buffer of capacity {buffer.capacity}")
    if jax.tree.structure(items) != buffer.layout.treedef:
        raise TypeError("items do not have the buffer's pytree structure")
    index = (buffer.position + jnp.arange(n, dtype=jnp.int32)) % buffer.capacity
    new = buffer.layout.flatten(items, n)
    rows = {
        dtype: store.at[index].set(new[dtype], unique_indices=True)
        for dtype, store in buffer.rows.items()
    }
    return buffer.replace(
        rows=rows,
        position=(buffer.position + n) % buffer.capacity,
        size=jnp.minimum(buffer.size + n, buffer.capacity),
    )


def sample_indices(buffer: ReplayBuffer, key: Array, batch_size: int) -> Array:
    """Uniform slot indices over the ``size`` stored items (with replacement): int32 [B].

    ``size`` must be > 0 (an empty buffer cannot be checked under jit; it yields slot 0).
    """
    if not isinstance(batch_size, int) or batch_size <= 0:
        raise ValueError(f"batch_size must be a positive int, got {batch_size!r}")
    return jax.random.randint(key, (batch_size,), 0, jnp.maximum(buffer.size, 1), jnp.int32)


def sample(buffer: ReplayBuffer, key: Array, batch_size: int) -> Any:
    """Uniformly sampled items (with replacement): every leaf ``[batch_size, ...]``."""
    index = sample_indices(buffer, key, batch_size)
    return buffer.layout.unflatten({dtype: r[index] for dtype, r in buffer.rows.items()})
