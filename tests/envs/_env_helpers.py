"""Helpers shared by the env tests."""

import jax
import jax.numpy as jnp
import numpy as np

from ebt_jax.envs import SENSOR_ANGLES


def make_rollout(env):
    """jit(scan(vmap(step))): (states [B], actions [T, B, 2]) → (final, per-step records [T, B])."""

    def rollout(states, actions):
        def body(s, a):
            s = jax.vmap(env.step)(s, a)
            rec = {
                "qpos": s.pipeline_state.qpos,
                "qvel": s.pipeline_state.qvel,
                "sensors": s.info["sensors"],
                "violations": s.metrics["safety/violations"],
                "clearance": s.metrics["clearance"],
            }
            return s, rec

        return jax.lax.scan(body, states, actions)

    return jax.jit(rollout)


def start_states(env, qpos, goal=(0.0, 8.0), qvel=None):
    """Batched states at poses qpos [B, 3] with velocities qvel [B, 3] (default at rest)."""
    qpos = jnp.asarray(qpos, jnp.float32)
    goals = jnp.broadcast_to(jnp.asarray(goal, jnp.float32), (qpos.shape[0], 2))
    qvel = jnp.zeros_like(qpos) if qvel is None else jnp.asarray(qvel, jnp.float32)
    states = jax.vmap(lambda q, g, v: env.reset_to(q, g, qvel=v))(qpos, goals, qvel)
    # committed to the device like a jitted step's outputs: jit's cache tells committed arrays
    # from uncommitted ones, so a step fed these and then its own outputs compiles once
    return jax.device_put(states, jax.devices()[0])


# Starts near walls (faces, a concave corner, the inner wall's convex corner) and in the open.
NEAR_WALL_STARTS = [
    [9.3, 0.0, 0.0],  # right wall, heading into it
    [0.0, -1.3, -1.5],  # bottom wall
    [9.4, 9.4, 0.8],  # concave top-right corner
    [6.6, 1.4, 2.3],  # inner wall's convex corner (6, 2)
    [2.0, 1.35, 1.6],  # under the inner wall
    [4.0, 8.0, 3.0],  # top corridor, open
]


def assert_readings_close(maze, qpos, got, want, atol, graze=1e-2):
    """Readings [N, 8] agree within atol, except rays that graze a wall-box corner.

    A ray passing within float error of a box corner may hit it in one implementation and miss
    it in another (a discontinuity of the reading); such rays are allowed to differ, nothing else.
    """
    qpos = np.asarray(qpos).reshape(-1, 3)
    got, want = np.asarray(got).reshape(-1, 8), np.asarray(want).reshape(-1, 8)
    bad = np.abs(got - want) > atol
    n, k = np.nonzero(bad)
    if n.size == 0:
        return
    lo, hi = maze.boxes_lo, maze.boxes_hi
    corners = np.concatenate(
        [lo, hi, np.stack([lo[:, 0], hi[:, 1]], 1), np.stack([hi[:, 0], lo[:, 1]], 1)]
    )
    ang = qpos[n, 2] + np.asarray(SENSOR_ANGLES)[k]
    u = np.stack([np.cos(ang), np.sin(ang)], -1)[:, None]
    rel = corners[None] - qpos[n, None, :2]
    t = np.maximum((rel * u).sum(-1), 0.0)[..., None]
    miss = np.linalg.norm(rel - t * u, axis=-1).min(-1)
    assert bad.mean() < 0.01, f"{bad.sum()} of {bad.size} readings differ"
    assert (miss < graze).all(), (
        f"readings differ at rays not grazing a corner: {list(zip(n[miss >= graze], k[miss >= graze], strict=True))[:5]}"
    )
