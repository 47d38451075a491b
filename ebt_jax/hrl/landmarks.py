"""Coverage landmarks: greedy farthest point sampling (HIGL ``planner/sample.py``).

HIGL samples 1000 achieved goals from the low-level replay buffer and keeps 20 of them by
farthest point sampling (FPS). FPS here is exact and static-shaped:

* the first pick is ``start_index`` (HIGL starts with an all-``inf`` distance vector, so its first
  pick is element 0 of a randomly drawn pool; passing ``key`` instead draws the start uniformly);
* each next pick is the point farthest (squared Euclidean distance) from the picks so far, ties going
  to the lowest index;
* HIGL stops early once every point is within ``eps = 1e-3`` of a pick, returning fewer than
  ``n`` landmarks; with static shapes we always return ``n`` indices, so once the set is covered
  further picks repeat an already chosen point (the lowest-index point at zero distance).
  Repeated landmarks are harmless for the planner (duplicate graph nodes).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _check_points(points: jax.Array, n: int) -> None:
    if points.ndim != 2:
        raise ValueError(f"points must have shape [M, D], got {points.shape}")
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be a positive int, got {n!r}")
    if points.shape[0] < 1:
        raise ValueError("points must hold at least one point")


def farthest_point_sampling(
    points: jax.Array,
    n: int,
    start_index: int | jax.Array = 0,
    *,
    key: jax.Array | None = None,
    valid_mask: jax.Array | None = None,
) -> jax.Array:
    """Greedy farthest point sampling: ``points [M, D] -> indices [n] int32``.

    ``start_index`` is the first pick (ignored when ``key`` is given: then the first pick is a
    uniformly drawn valid point). ``valid_mask [M] bool`` excludes points from being picked
    (and from the start draw); with fewer valid points than ``n``, picks repeat. With no valid
    point at all the result is meaningless (index 0 repeated); the caller must avoid that.
    """
    _check_points(points, n)
    m = points.shape[0]
    points = jnp.asarray(points, jnp.float32)
    if valid_mask is None:
        valid = jnp.ones((m,), bool)
    else:
        valid = jnp.asarray(valid_mask, bool)
        if valid.shape != (m,):
            raise ValueError(f"valid_mask must have shape [{m}], got {valid.shape}")
    if key is not None:
        u = jax.random.uniform(key, (m,))
        start = jnp.argmax(jnp.where(valid, u, -1.0)).astype(jnp.int32)
    elif valid_mask is not None:
        # The requested start, or the first valid point if the requested one is masked out.
        start_index = jnp.asarray(start_index, jnp.int32)
        start = jnp.where(valid[start_index], start_index, jnp.argmax(valid)).astype(jnp.int32)
    else:
        start = jnp.asarray(start_index, jnp.int32)

    def sq_dist_to(idx):
        # The D (static, small) coordinates summed as element-wise adds, the same sum as a
        # reduce over the last axis: it fuses with the running minimum below, where a reduce is a
        # kernel of its own in each of the n - 1 sequential iterations.
        diff = points - points[idx]
        total = diff[:, 0] ** 2
        for i in range(1, points.shape[1]):
            total = total + diff[:, i] ** 2
        return total

    # Invalid points get -inf so they are never the farthest; valid ones start at their distance
    # to the first pick.
    dist0 = jnp.where(valid, sq_dist_to(start), -jnp.inf)

    def body(dist, _):
        idx = jnp.argmax(dist).astype(jnp.int32)
        dist = jnp.minimum(dist, sq_dist_to(idx))
        return dist, idx

    # unrolled: n - 1 iterations of a few element-wise kernels, no loop counter or condition
    _, rest = jax.lax.scan(body, dist0, None, length=n - 1, unroll=True)
    return jnp.concatenate([start[None], rest]).astype(jnp.int32)


def sample_coverage_landmarks(
    key: jax.Array, points: jax.Array, valid_mask: jax.Array, n: int
) -> jax.Array:
    """Coverage landmarks: FPS of ``n`` points among the valid ones, ``points [M, 2] -> [n, 2]``.

    ``valid_mask [M] bool`` marks usable points (e.g. replay states with δ wall clearance; the
    caller computes it). The start point is drawn uniformly among valid points with ``key``,
    which plays the role of HIGL's random pool order.
    """
    _check_points(points, n)
    idx = farthest_point_sampling(points, n, key=key, valid_mask=valid_mask)
    return jnp.asarray(points)[idx]
