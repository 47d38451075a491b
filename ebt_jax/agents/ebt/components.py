"""The learned components (LECs) the execution EBT runs, behind one small adapter.

`Components` is a pytree: the trained parameters and the coverage-landmark states are arrays; the policy functions, planner settings and sizes are static.
Executors, leaves and explanations only call its methods, never the agent module, so pointing the
EBT at another agent package is a change to the one constructor below (`from_higl`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from ebt_jax.agents.higl import HIGLAgent, HIGLState, acting
from ebt_jax.hrl import landmarks, planner
from ebt_jax.rl import replay


@struct.dataclass
class Components:
    """Trained policies and landmark sources of one agent (one seed), as the EBT uses them.

    params: the agent's parameter pytree (passed to the static functions below);
    landmark_obs float32 [L, O]: the coverage landmarks' states (L = 20 in the paper; L = 0
    reduces every landmark path to the goal alone).
    """

    # agent parameters (e.g. a HIGLState), read by the functions below
    params: Any
    # [L, O] coverage-landmark states: FPS over replay states keeping delta clearance
    landmark_obs: jax.Array
    # (params, obs [B, O], relative subgoal [B, 2]) -> deterministic low-level action [B, 2]
    low_action_fn: Callable[..., jax.Array] = struct.field(pytree_node=False)
    # (params, obs [B, O], target xy [B, 2]) -> relative subgoal [B, 2] (the subgoal policy)
    subgoal_fn: Callable[..., jax.Array] = struct.field(pytree_node=False)
    # (params, src_obs [P, O], src_xy [P, 2], dst_xy [P, 2]) -> min twin low-level Q [P]
    pair_value_fn: Callable[..., jax.Array] = struct.field(pytree_node=False)
    # landmark-graph settings (cap 0, cut below clip_v = -38 keeping best incoming edges, ...)
    planner_config: planner.PlannerConfig = struct.field(pytree_node=False)
    # subgoal period: the subgoal policy is asked every k moves (paper k = 10)
    k: int = struct.field(pytree_node=False, default=10)

    def low_action(self, obs: jax.Array, subgoal: jax.Array) -> jax.Array:
        """Deterministic low-level action [B, 2] for obs [B, O] and relative subgoal [B, 2]."""
        return self.low_action_fn(self.params, obs, subgoal)

    def subgoal(self, obs: jax.Array, target: jax.Array) -> jax.Array:
        """Relative subgoal [B, 2] towards target xy [B, 2] (the final goal or a landmark)."""
        return self.subgoal_fn(self.params, obs, target)

    def pair_value(self, src_obs: jax.Array, src_xy: jax.Array, dst_xy: jax.Array) -> jax.Array:
        """Low-level value [P] of reaching dst_xy [P, 2] from src_obs [P, O] at src_xy [P, 2]."""
        return self.pair_value_fn(self.params, src_obs, src_xy, dst_xy)

    @property
    def num_landmarks(self) -> int:
        return int(self.landmark_obs.shape[0])

    @property
    def landmark_xy(self) -> jax.Array:
        """[L, 2] landmark positions."""
        return self.landmark_obs[:, :2]

    def planner_value_fn(self) -> Callable[..., jax.Array]:
        """`pair_value` in `hrl.planner`'s argument order `(x [P, 2], y [P, 2], x_obs [P, O])`."""
        return lambda x, y, x_obs: self.pair_value(x_obs, x, y)


@functools.cache
def _higl_fns(agent: HIGLAgent) -> tuple[Callable, Callable, Callable]:
    """One set of function objects per agent, so jit caches keyed on them are reused."""
    return (
        functools.partial(acting.low_action, agent),
        functools.partial(acting.subgoal, agent),
        functools.partial(acting.pair_value, agent),
    )


def from_higl(agent: HIGLAgent, state: HIGLState, landmark_obs: jax.Array) -> Components:
    """Components of a trained `higl` / `higl_safe` / `ebt` agent (one seed, unbatched state).

    landmark_obs [L, O]: the coverage landmarks (`coverage_landmarks`); L = 0 allowed.
    The one place that knows the agent module: re-point this to change agents.
    """
    landmark_obs = jnp.asarray(landmark_obs, jnp.float32)
    if landmark_obs.ndim != 2:
        raise ValueError(f"landmark_obs must have shape [L, O], got {landmark_obs.shape}")
    low, sub, pv = _higl_fns(agent)
    return Components(
        params=state,
        landmark_obs=landmark_obs,
        low_action_fn=low,
        subgoal_fn=sub,
        pair_value_fn=pv,
        planner_config=agent.configs.planner,
        k=agent.config.k,
    )


def coverage_landmarks(
    replay_obs: jax.Array,
    keeps_delta: Callable[[jax.Array], jax.Array],
    key: jax.Array,
    num: int = 20,
) -> jax.Array:
    """The execution EBT's landmarks: FPS of `num` states among replay states `[M, O]` whose xy
    keep delta clearance (`keeps_delta(xy [M, 2]) -> bool [M]`, e.g. `env.keeps_delta`).

    Returns landmark states [num, O] (`hrl.landmarks.farthest_point_sampling`, random start).
    Raises ValueError when no replay state keeps the clearance (FPS would be meaningless).
    """
    replay_obs = jnp.asarray(replay_obs, jnp.float32)
    if replay_obs.ndim != 2:
        raise ValueError(f"replay_obs must have shape [M, O], got {replay_obs.shape}")
    if num == 0:
        return replay_obs[:0]
    valid = keeps_delta(replay_obs[:, :2])
    if not isinstance(valid, jax.core.Tracer) and not bool(jnp.any(valid)):
        raise ValueError("coverage_landmarks: no replay state keeps delta clearance from walls")
    idx = landmarks.farthest_point_sampling(replay_obs[:, :2], num, key=key, valid_mask=valid)
    return replay_obs[idx]


def replay_states(low_buf: replay.ReplayBuffer, key: jax.Array, num: int = 1000) -> jax.Array:
    """`num` observations [num, O] sampled uniformly from a low-level replay buffer (HIGL's
    initial_sample pool of 1000 states from which FPS picks the coverage landmarks)."""
    return replay.sample(low_buf, key, num).obs


def from_higl_replay(agent: HIGLAgent, state: HIGLState, key: jax.Array) -> Components:
    """`from_higl` with the paper's landmarks: `n_landmark_coverage` (20) FPS picks among
    `initial_sample` (1000) states of the agent's low-level replay buffer that keep delta
    clearance (`env.keeps_delta`). One seed's state (unbatched)."""
    cfg = agent.config
    k_pool, k_fps = jax.random.split(key)
    pool = replay_states(state.low_buf, k_pool, cfg.initial_sample)
    landmarks = coverage_landmarks(pool, agent.env.keeps_delta, k_fps, cfg.n_landmark_coverage)
    return from_higl(agent, state, landmarks)
