"""HIGL acting: the execution-level functions (pure, per seed) that HIGL, HIGL Safe and the EBT
leaves share, and HIGL's training / execution step.

Execution-level functions another agent (the EBT's leaves) calls directly:

- :func:`low_action`: deterministic controller action for raw obs and a relative subgoal;
- :func:`subgoal`: deterministic relative subgoal towards a goal (or a landmark);
- :func:`pair_value`: the controller's value of going from one state to a point (min twin Q);
- :func:`coverage_landmarks`: farthest-point landmarks from the low-level replay buffer.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ebt_jax.agents.higl.types import HIGLActor, HIGLParts, HIGLState
from ebt_jax.hrl import landmarks, losses, planner
from ebt_jax.rl import replay, td3


def low_action(agent: HIGLParts, state: HIGLState, obs: jax.Array, subgoal: jax.Array) -> jax.Array:
    """Deterministic controller action ``[..., 2]``: raw obs ``[..., O]``, relative subgoal ``[..., 2]``.

    The controller's TD3 config masks the absolute position (HIGL ``no_xy``).
    """
    return td3.act(agent.configs.low, state.low.actor_params, obs, subgoal)


def subgoal(agent: HIGLParts, state: HIGLState, obs: jax.Array, goal: jax.Array) -> jax.Array:
    """Deterministic relative subgoal ``[..., 2]`` in ±subgoal_scale for obs ``[..., O]`` and a
    goal or landmark ``[..., 2]``."""
    return td3.act(agent.configs.high, state.high.actor_params, obs, goal)


def pair_value(
    agent: HIGLParts, state: HIGLState, src_obs: jax.Array, src_xy: jax.Array, dst_xy: jax.Array
) -> jax.Array:
    """Controller value of reaching ``dst_xy [P, 2]`` from ``src_obs [P, O]`` at ``src_xy [P, 2]``:
    min twin Q ``[P]`` (HIGL ``Controller.pairwise_value``: relative goal ``dst - src``)."""
    low = agent.configs.low
    rel = dst_xy - src_xy
    act = td3.act(low, state.low.actor_params, src_obs, rel)
    q1, q2 = td3.q_values(low, state.low.critic_params, src_obs, rel, act)
    return jnp.minimum(q1, q2)


def coverage_landmarks(
    agent: HIGLParts, state: HIGLState, key: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Coverage landmarks: FPS of ``n_landmark_coverage`` among ``initial_sample`` replay states
    that keep ``landmark_clearance`` from walls: ``(obs [L, O], xy [L, 2])``."""
    cfg = agent.config
    k_pool, k_fps = jax.random.split(key)
    pool = replay.sample(state.low_buf, k_pool, cfg.initial_sample)
    xy = agent.env.achieved_goal(pool.obs)
    valid = agent.env.clearance(xy) >= cfg.landmark_clearance
    idx = landmarks.farthest_point_sampling(
        xy, cfg.n_landmark_coverage, key=k_fps, valid_mask=valid
    )
    return pool.obs[idx], xy[idx]


def training_landmarks(
    agent: HIGLParts, state: HIGLState, key: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """HIGL's landmarks: coverage + the novelty store: ``(obs [L, O], xy [L, 2])``."""
    lm_obs, lm_xy = coverage_landmarks(agent, state, key)
    if agent.config.n_landmark_novelty > 0:
        nov_xy, nov_obs = state.novel.points, state.novel.obs
        # Unfilled store slots repeat the first coverage landmark, so they never change the plan.
        filled = jnp.arange(nov_xy.shape[0]) < state.novel.count
        nov_xy = jnp.where(filled[:, None], nov_xy, lm_xy[:1])
        nov_obs = jnp.where(filled[:, None], nov_obs, lm_obs[:1])
        lm_obs = jnp.concatenate([lm_obs, nov_obs])
        lm_xy = jnp.concatenate([lm_xy, nov_xy])
    return lm_obs, lm_xy


def plan(agent: HIGLParts, state: HIGLState, lm_obs, lm_xy, cur_obs, goals) -> jax.Array:
    """HIGL's planner: the landmark ``[B, 2]`` each of ``B`` states ``cur_obs [B, O]`` should head
    for towards ``goals [B, 2]``, over landmarks ``lm_obs [L, O]`` at ``lm_xy [L, 2]``."""

    def value_fn(src_xy, dst_xy, src_obs):
        return pair_value(agent, state, src_obs, src_xy, dst_xy)

    selected, _ = planner.plan(
        value_fn,
        lm_xy,
        agent.env.achieved_goal(cur_obs),
        goals,
        agent.configs.planner,
        landmark_obs=lm_obs,
        current_obs=cur_obs,
    )
    return selected


def init_actor(agent: HIGLParts, obs: jax.Array) -> HIGLActor:
    """Acting carry at an episode start (the first step always draws a subgoal)."""
    ag = agent.env.achieved_goal(obs)
    return HIGLActor(subgoal=jnp.zeros_like(ag), origin=ag)


def _subgoal_in_force(agent, actor: HIGLActor, obs, t, new_subgoal) -> jax.Array:
    """Every k steps a new subgoal (``new_subgoal()``), else the carried one transitioned to the
    current achieved goal (``sg' = ag + sg - ag'``). ``t`` is unbatched, so this is a real branch."""
    carried = losses.subgoal_transition(actor.origin, actor.subgoal, agent.env.achieved_goal(obs))
    return jax.lax.cond(t % agent.config.k == 0, lambda: new_subgoal(), lambda: carried)


def episode_keys(agent: HIGLParts, key: jax.Array, num_steps: int):
    """Per-step keys ``(subgoal [T, 2], action [T, 2])``: one subgoal key per k-step segment
    (shared by its steps) and one key per step for the action noise."""
    k = agent.config.k
    n_seg = num_steps // k
    pairs = jax.vmap(lambda kk: jax.random.split(kk))(jax.random.split(key, n_seg))
    act = jax.vmap(lambda kk: jax.random.split(kk, k))(pairs[:, 1])  # [n_seg, k, 2]
    sg = jnp.broadcast_to(pairs[:, None, 0], act.shape)
    return sg.reshape(num_steps, -1), act.reshape(num_steps, -1)


def train_action(agent: HIGLParts, state: HIGLState, actor: HIGLActor, obs, goal, t, keys):
    """HIGL's behaviour step: Gaussian exploration (td3.explore) at both levels; the episode's
    first subgoal is taken without noise (HIGL). Returns ``(action [N, 2], actor, subgoal [N, 2])``."""
    cfg = agent.config
    k_sg, k_act = keys

    def draw():
        sigma = jnp.where(t // cfg.k == 0, 0.0, cfg.high_noise)
        return td3.explore(agent.configs.high, state.high.actor_params, obs, goal, k_sg, sigma)

    sg = _subgoal_in_force(agent, actor, obs, t, draw)
    act = td3.explore(agent.configs.low, state.low.actor_params, obs, sg, k_act, cfg.low_noise)
    return act, HIGLActor(subgoal=sg, origin=agent.env.achieved_goal(obs)), sg


def execution_action(agent: HIGLParts, state: HIGLState, actor: HIGLActor, obs, goal, t):
    """HIGL's evaluation step: the subgoal policy on the final goal every k steps, no landmarks,
    no noise. Returns ``(action [E, 2], actor, {"subgoal": absolute subgoal [E, 2]})``."""
    sg = _subgoal_in_force(agent, actor, obs, t, lambda: subgoal(agent, state, obs, goal))
    act = low_action(agent, state, obs, sg)
    ag = agent.env.achieved_goal(obs)
    return act, HIGLActor(subgoal=sg, origin=ag), {"subgoal": ag + sg}
