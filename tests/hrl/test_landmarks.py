"""Farthest point sampling against a plain numpy reference, masks, and vmap determinism."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ebt_jax.hrl.landmarks import farthest_point_sampling, sample_coverage_landmarks


def fps_reference(points: np.ndarray, n: int, start: int, valid=None) -> list[int]:
    """Greedy FPS in plain numpy (float32, squared distances, ties -> lowest index)."""
    points = points.astype(np.float32)
    m = len(points)
    valid = np.ones(m, bool) if valid is None else valid
    dist = np.where(valid, np.sum((points - points[start]) ** 2, axis=-1), -np.inf)
    chosen = [start]
    for _ in range(n - 1):
        best = -np.inf
        idx = 0
        for i in range(m):
            if dist[i] > best:
                best, idx = dist[i], i
        chosen.append(idx)
        dist = np.minimum(dist, np.sum((points - points[idx]) ** 2, axis=-1))
    return chosen


@pytest.mark.parametrize("seed", range(6))
def test_fps_matches_numpy_reference_on_random_points(seed):
    rng = np.random.default_rng(seed)
    m, d = int(rng.integers(20, 300)), int(rng.integers(1, 4))
    points = rng.uniform(-2, 10, size=(m, d)).astype(np.float32)
    n = int(rng.integers(1, 25))
    start = int(rng.integers(0, m))
    got = np.asarray(farthest_point_sampling(jnp.asarray(points), n, start))
    assert got.dtype == np.int32 and got.shape == (n,)
    assert got.tolist() == fps_reference(points, n, start)


def test_fps_ties_go_to_lowest_index_and_repeats_when_covered():
    # Integer grid: many exact ties; 4 distinct points so picks beyond 4 repeat.
    points = np.array([[0, 0], [1, 1], [0, 1], [1, 0], [1, 1], [0, 0]], np.float32)
    got = np.asarray(farthest_point_sampling(jnp.asarray(points), 7, 0)).tolist()
    assert got == fps_reference(points, 7, 0)
    assert got[:4] == [0, 1, 2, 3]
    assert set(got[4:]) <= {0, 1, 2, 3}


def test_fps_respects_valid_mask_and_numpy_reference():
    rng = np.random.default_rng(7)
    points = rng.uniform(0, 10, size=(200, 2)).astype(np.float32)
    valid = rng.uniform(size=200) < 0.4
    start = int(np.argmax(valid))
    got = np.asarray(farthest_point_sampling(jnp.asarray(points), 20, start, valid_mask=valid))
    assert valid[got].all()
    assert got.tolist() == fps_reference(points, 20, start, valid)


def test_coverage_landmarks_ignore_invalid_points():
    rng = np.random.default_rng(3)
    points = rng.uniform(-2, 10, size=(1000, 2)).astype(np.float32)
    # Pretend the inner wall region [-2, 6] x [2, 6] has no clearance.
    valid = ~((points[:, 0] < 6) & (points[:, 1] > 2) & (points[:, 1] < 6))
    lms = np.asarray(
        sample_coverage_landmarks(jax.random.key(0), jnp.asarray(points), jnp.asarray(valid), 20)
    )
    assert lms.shape == (20, 2)
    inside = (lms[:, 0] < 6) & (lms[:, 1] > 2) & (lms[:, 1] < 6)
    assert not inside.any()
    # Coverage: FPS spreads out, so the minimum pairwise gap is large for 20 points in this area.
    gaps = np.linalg.norm(lms[:, None] - lms[None], axis=-1) + np.eye(20) * 100
    assert gaps.min() > 1.0


def test_fps_bad_input_raises():
    with pytest.raises(ValueError):
        farthest_point_sampling(jnp.zeros((5,)), 2)
    with pytest.raises(ValueError):
        farthest_point_sampling(jnp.zeros((5, 2)), 0)
    with pytest.raises(ValueError):
        farthest_point_sampling(jnp.zeros((5, 2)), 2, valid_mask=jnp.ones((4,), bool))


def test_coverage_landmarks_vmap_over_seeds_is_bit_identical():
    keys = jax.random.split(jax.random.key(1), 4)

    def run(key):
        kp, ks = jax.random.split(key)
        points = jax.random.uniform(kp, (300, 2), minval=-2, maxval=10)
        valid = points[:, 0] > 0
        return sample_coverage_landmarks(ks, points, valid, 20)

    batched = np.asarray(jax.jit(jax.vmap(run))(keys))
    single = np.stack([np.asarray(jax.jit(run)(k)) for k in keys])
    np.testing.assert_array_equal(batched, single)
