"""The HIGL agent (and HIGL Safe): two TD3 levels, landmarks, novelty and adjacency, as pure functions.

Everything here is per seed and jit/vmap-able; the trainer (``ebt_jax.train``) owns the environment
rollouts, the replay buffers and the schedule. Behaviour follows HIGL's public code (``higl/higl.py``):
- the low level (controller) sees the observation with x, y zeroed (HIGL ``no_xy``) and the relative
  subgoal; the high level (manager) sees the observation and the final goal and emits a relative
  subgoal in ±10;
- both TD3 learners update actor and targets every step (HIGL has no actor delay);
- the manager is trained on HIRO-relabelled subgoals with the landmark loss (pseudo-landmark δ from
  ag towards the planner's landmark; before the planner starts the pseudo-landmark is ag itself,
  which is what HIGL's NaN-masking of an infinite landmark amounts to).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from ebt_jax.agents.config import AgentConfig
from ebt_jax.hrl import adjacency, landmarks, losses, novelty, planner, relabel
from ebt_jax.rl import replay, td3


class LowItem(NamedTuple):
    """One low-level transition as stored (raw observations; cleaned at sampling time)."""

    obs: jax.Array  # [O]
    action: jax.Array  # [2]
    reward: jax.Array  # []
    next_obs: jax.Array  # [O]
    subgoal: jax.Array  # [2] relative subgoal before the step
    next_subgoal: jax.Array  # [2] carried subgoal after the step
    done: jax.Array  # [] 1 at the last step of an episode


class HighItem(NamedTuple):
    """One high-level transition with the k-step sequences HIRO relabelling needs."""

    obs: jax.Array  # [O]
    goal: jax.Array  # [2] final goal
    subgoal: jax.Array  # [2] the subgoal that was executed
    reward: jax.Array  # [] 0.1 * sum of env rewards (minus C_sg when unsafe, safe agents)
    next_obs: jax.Array  # [O]
    done: jax.Array  # []
    obs_seq: jax.Array  # [k, O] observations the low level acted on
    action_seq: jax.Array  # [k, 2]
    ag_seq: jax.Array  # [k + 1, 2]


@struct.dataclass
class HIGLState:
    low: td3.TD3State
    high: td3.TD3State
    rnd: novelty.RNDState
    novel: novelty.NovelStore
    adj: adjacency.AdjacencyState


def count_nonfinite_params(state: HIGLState) -> jax.Array:
    """Number of NaN/inf entries in the learners' parameters (the novelty store's -inf slots are not params)."""
    params = (
        state.low.actor_params,
        state.low.critic_params,
        state.high.actor_params,
        state.high.critic_params,
        state.rnd.predictor,
        state.adj.params,
    )
    return sum(jnp.sum(~jnp.isfinite(x)) for x in jax.tree.leaves(params)).astype(jnp.float32)


def low_td3_config(cfg: AgentConfig) -> td3.TD3Config:
    return td3.TD3Config(
        hidden=cfg.hidden,
        actor_lr=cfg.actor_lr,
        critic_lr=cfg.critic_lr,
        discount=cfg.low_discount,
        policy_freq=1,
        action_scale=1.0,
        torch_init=cfg.td3_init == "torch",
    )


def high_td3_config(cfg: AgentConfig) -> td3.TD3Config:
    return td3.TD3Config(
        hidden=cfg.hidden,
        actor_lr=cfg.actor_lr,
        critic_lr=cfg.critic_lr,
        discount=cfg.high_discount,
        policy_freq=1,
        action_scale=cfg.subgoal_scale,
        torch_init=cfg.td3_init == "torch",
    )


def rnd_config(cfg: AgentConfig) -> novelty.RNDConfig:
    return novelty.RNDConfig()


def adjacency_config(cfg: AgentConfig, bounds) -> adjacency.AdjacencyConfig:
    """HRAC adjacency over the integer cells covering the maze ``bounds`` ((x0, y0), (x1, y1))."""
    (x0, y0), (x1, y1) = bounds
    return adjacency.AdjacencyConfig(
        margin_pos=cfg.r_margin_pos,
        margin_neg=cfg.r_margin_neg,
        k=cfg.k,
        adj_factor=cfg.adj_factor,
        batch_size=cfg.adj_batch_size,
        epochs=cfg.adj_epochs,
        cell_lo=(math.floor(x0), math.floor(y0)),
        cell_hi=(math.ceil(x1), math.ceil(y1)),
    )


def add_trajectories(state: HIGLState, ag_traj: jax.Array) -> HIGLState:
    """Label adjacent cells along achieved-goal trajectories ``[N, T, 2]`` (HRAC's running adj_mat)."""
    return state.replace(adj=adjacency.adjacency_add_trajectories(state.adj, ag_traj))


def retrain_adjacency(cfg: AgentConfig, state: HIGLState, key) -> tuple[HIGLState, jax.Array]:
    """HRAC retraining: ``adj_epochs`` passes over all visited cell pairs. Returns the last epoch's loss."""
    adj, m = adjacency.adjacency_train_epochs(state.adj.config, state.adj, key)
    return state.replace(adj=adj), m["adjacency/loss"]


def clean_obs(obs: jax.Array) -> jax.Array:
    """HIGL ``no_xy``: the low level does not see the absolute position. ``[..., O] -> [..., O]``."""
    return obs.at[..., :2].set(0.0)


def init(key: jax.Array, cfg: AgentConfig, obs_dim: int, bounds) -> HIGLState:
    k_low, k_high, k_rnd, k_adj = jax.random.split(key, 4)
    return HIGLState(
        low=td3.init(k_low, low_td3_config(cfg), obs_dim, 2, 2),
        high=td3.init(k_high, high_td3_config(cfg), obs_dim, 2, 2),
        rnd=novelty.rnd_init(k_rnd, rnd_config(cfg), obs_dim),
        novel=novelty.novel_store_init(max(cfg.n_landmark_novelty, 1), 2, obs_dim=obs_dim),
        adj=adjacency.adjacency_init(k_adj, adjacency_config(cfg, bounds)),
    )


def low_action(cfg: AgentConfig, state: HIGLState, obs: jax.Array, subgoal: jax.Array) -> jax.Array:
    """Deterministic low-level action ``[..., 2]`` for raw obs ``[..., O]`` and relative subgoal ``[..., 2]``."""
    return td3.act(low_td3_config(cfg), state.low.actor_params, clean_obs(obs), subgoal)


def high_action(cfg: AgentConfig, state: HIGLState, obs: jax.Array, goal: jax.Array) -> jax.Array:
    """Deterministic relative subgoal ``[..., 2]`` in ±subgoal_scale."""
    return td3.act(high_td3_config(cfg), state.high.actor_params, obs, goal)


def low_reward(cfg: AgentConfig, ag, subgoal, next_ag, next_clearance):
    """HIGL controller reward −‖ag + sg − ag'‖, minus C_low when the agent ends closer than eps to a wall (safe)."""
    return losses.low_level_reward(
        ag, subgoal, next_ag, next_clearance, C_low=cfg.C_low, eps=cfg.eps, safe=cfg.safe
    )


def pair_values(cfg: AgentConfig, state: HIGLState, src_xy, dst_xy, src_obs):
    """Low-level value of reaching ``dst_xy [P, 2]`` from ``src_obs [P, O]`` (at ``src_xy``): min twin Q.

    HIGL ``Controller.pairwise_value``: the relative goal ``dst - src`` and the cleaned source obs.
    """
    low_cfg = low_td3_config(cfg)
    obs = clean_obs(src_obs)
    rel = dst_xy - src_xy
    act = td3.act(low_cfg, state.low.actor_params, obs, rel)
    q1, q2 = td3.q_values(low_cfg, state.low.critic_params, obs, rel, act)
    return jnp.minimum(q1, q2)


def sample_landmarks(
    key, cfg: AgentConfig, state: HIGLState, low_buf: replay.ReplayBuffer, clearance_fn
):
    """Coverage (FPS over ``initial_sample`` replay states) + novelty landmarks: ``(obs [L, O], xy [L, 2])``.

    Safe agents only take replay states that keep ``landmark_clearance`` (the paper's delta) from walls.
    """
    k_pool, k_fps = jax.random.split(key)
    pool = replay.sample(low_buf, k_pool, cfg.initial_sample)
    xy = pool.obs[:, :2]
    valid = clearance_fn(xy) >= cfg.landmark_clearance
    idx = landmarks.farthest_point_sampling(
        xy, cfg.n_landmark_coverage, key=k_fps, valid_mask=valid
    )
    lm_obs, lm_xy = pool.obs[idx], xy[idx]
    if cfg.n_landmark_novelty > 0:
        nov_xy, nov_obs = state.novel.points, state.novel.obs
        # Unfilled store slots repeat the first coverage landmark, so they never change the plan.
        filled = jnp.arange(nov_xy.shape[0]) < state.novel.count
        nov_xy = jnp.where(filled[:, None], nov_xy, lm_xy[:1])
        nov_obs = jnp.where(filled[:, None], nov_obs, lm_obs[:1])
        lm_obs = jnp.concatenate([lm_obs, nov_obs])
        lm_xy = jnp.concatenate([lm_xy, nov_xy])
    return lm_obs, lm_xy


def planner_config(cfg: AgentConfig) -> planner.PlannerConfig:
    return planner.PlannerConfig(
        cap=0.0,
        clip_v=cfg.clip_v,
        goal_thr=cfg.goal_thr,
        method="soft",
        heat=cfg.planner_heat,
        iterations=cfg.planner_iterations,
    )


def plan(cfg: AgentConfig, state: HIGLState, lm_obs, lm_xy, cur_obs, goals):
    """HIGL's planner: the landmark ``[B, 2]`` each of ``B`` states should head for towards its goal."""

    def value_fn(x, y, x_obs):
        return pair_values(cfg, state, x, y, x_obs)

    selected, _ = planner.plan(
        value_fn,
        lm_xy,
        cur_obs[:, :2],
        goals,
        planner_config(cfg),
        landmark_obs=lm_obs,
        current_obs=cur_obs,
    )
    return selected


def update_low(cfg: AgentConfig, state: HIGLState, low_buf, key):
    """One controller TD3 step on a uniform replay batch."""
    k_s, k_u = jax.random.split(key)
    b = replay.sample(low_buf, k_s, cfg.batch_size)
    batch = td3.Transition(
        obs=clean_obs(b.obs),
        goal=b.subgoal,
        action=b.action,
        reward=b.reward,
        next_obs=clean_obs(b.next_obs),
        next_goal=b.next_subgoal,
        done=b.done,
    )
    low, metrics = td3.update(low_td3_config(cfg), state.low, batch, k_u)
    return state.replace(low=low), metrics


def update_high(
    cfg: AgentConfig, state: HIGLState, high_buf, low_buf, key, planner_on, clearance_fn
):
    """One manager TD3 step: HIRO relabelling, planner landmark (once ``planner_on``), landmark loss."""
    k_s, k_rel, k_lm, k_u = jax.random.split(key, 4)
    b = replay.sample(high_buf, k_s, cfg.batch_size)
    low_cfg = low_td3_config(cfg)

    def low_actor(obs, sg):
        return td3.act(low_cfg, state.low.actor_params, clean_obs(obs), sg)

    subgoal = relabel.off_policy_correction(
        k_rel,
        low_actor,
        b.obs_seq,
        b.action_seq,
        b.ag_seq,
        b.subgoal,
        n_candidates=cfg.candidate_goals,
        subgoal_scale=cfg.subgoal_scale,
    )
    ag = b.obs[:, :2]

    def with_planner(_):
        lm_obs, lm_xy = sample_landmarks(k_lm, cfg, state, low_buf, clearance_fn)
        return plan(cfg, state, lm_obs, lm_xy, b.obs, b.goal)

    landmark = jax.lax.cond(planner_on, with_planner, lambda _: ag, None)
    embed = lambda xy: adjacency.embed(state.adj.params, xy)  # noqa: E731
    margin = 0.5 * (cfg.r_margin_pos + cfg.r_margin_neg)

    def extra(actions):
        return losses.landmark_loss(
            embed,
            ag,
            actions,
            landmark,
            delta=cfg.delta,
            margin=margin,
            coef=cfg.landmark_loss_coeff,
        )

    batch = td3.Transition(
        obs=b.obs,
        goal=b.goal,
        action=subgoal,
        reward=b.reward,
        next_obs=b.next_obs,
        next_goal=b.goal,
        done=b.done,
    )
    high, metrics = td3.update(high_td3_config(cfg), state.high, batch, k_u, actor_extra_loss=extra)
    return state.replace(high=high), metrics


def update_rnd(cfg: AgentConfig, state: HIGLState, low_buf, key):
    """One RND predictor step on replay observations (HIGL trains RND on the controller buffer)."""
    b = replay.sample(low_buf, key, cfg.batch_size)
    rnd, metrics = novelty.rnd_update(rnd_config(cfg), state.rnd, b.obs)
    return state.replace(rnd=rnd), metrics["rnd/loss"]


def update_novel_store(cfg: AgentConfig, state: HIGLState, ep_obs):
    """Score an episode's states ``[M, O]`` by RND novelty and merge them into the top-N store."""
    scores = novelty.rnd_novelty(rnd_config(cfg), state.rnd, ep_obs)
    novel = novelty.novel_store_update(
        state.novel, ep_obs[:, :2], scores, close_thr=cfg.close_thr, new_obs=ep_obs
    )
    return state.replace(novel=novel)
