"""Hand-written components: the Fig. 3 tree driving the maze with no trained model.

A steering controller (turn towards the subgoal, move when facing it), a subgoal rule (the
target, at most `reach` away) and a straight-line value (minus the steps of a wall-free segment,
-1000 through a wall). Used by tests of the tree's control flow and by explanations that need
an episode with landmark switches but no checkpoint. Not a learned component.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp

from ebt_jax.agents.ebt.components import Components
from ebt_jax.hrl import planner

# Value of a segment that crosses a wall (far below clip_v = -38: the edge is cut).
BLOCKED = -1000.0
# Points checked along a segment: dense enough that one clipping a wall corner is seen blocked
# (0.2 apart over 13 units, the maze's longest free segment).
LINE_SAMPLES = 65


def _steer(move_scale, params, obs, subgoal):
    theta = obs[..., 2]
    desired = jnp.arctan2(subgoal[..., 1], subgoal[..., 0])
    err = jnp.arctan2(jnp.sin(desired - theta), jnp.cos(desired - theta))
    turn = jnp.clip(err, -1.0, 1.0)
    dist = jnp.linalg.norm(subgoal, axis=-1)
    forward = jnp.clip(dist / move_scale, 0.0, 1.0) * jnp.maximum(jnp.cos(err - turn), 0.0)
    return jnp.stack([forward, turn], axis=-1)


def _towards(reach, params, obs, target):
    rel = target - obs[..., :2]
    dist = jnp.linalg.norm(rel, axis=-1, keepdims=True)
    return rel * jnp.minimum(1.0, reach / jnp.maximum(dist, 1e-6))


def _line_value(clearance, move_scale, params, src_obs, src_xy, dst_xy):
    s = jnp.linspace(0.0, 1.0, LINE_SAMPLES)
    pts = src_xy[..., None, :] + s[:, None] * (dst_xy - src_xy)[..., None, :]
    # point clearance is 0 inside a wall (and on its boundary)
    blocked = jnp.any(clearance(pts) <= 0.0, axis=-1)
    steps = jnp.linalg.norm(dst_xy - src_xy, axis=-1) / move_scale
    return jnp.where(blocked, BLOCKED, -steps)


def scripted_components(
    env, landmark_xy, k: int = 10, reach: float = 2.0, method: str = "hard"
) -> Components:
    """Components for `env` with landmarks at `landmark_xy` [L, 2] (their states: xy, zeros).

    k: moves per subgoal; reach: subgoal distance cap; method: planner max-plus ("hard": exact
    shortest paths, "soft": HIGL's).
    """
    landmark_xy = jnp.asarray(landmark_xy, jnp.float32).reshape(-1, 2)
    obs = jnp.zeros((landmark_xy.shape[0], env.observation_size), jnp.float32)
    move = float(env.config.move_scale)
    return Components(
        params=jnp.zeros(()),
        landmark_obs=obs.at[:, :2].set(landmark_xy),
        low_action_fn=functools.partial(_steer, move),
        subgoal_fn=functools.partial(_towards, float(reach)),
        pair_value_fn=functools.partial(_line_value, env.clearance, move),
        planner_config=planner.PlannerConfig(method=method),
        k=k,
    )


__all__ = ["BLOCKED", "LINE_SAMPLES", "scripted_components"]
