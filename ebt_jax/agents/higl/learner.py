"""HIGL learning: storing an episode, the controller / manager / RND / novelty / adjacency updates
and HIGL's episode-end schedule (``higl/train.py``), as pure per-seed functions.

- both TD3 learners update actor and targets every step (HIGL has no actor delay);
- the manager is trained on HIRO-relabelled subgoals with the landmark loss (pseudo-landmark δ
  from ag towards the planner's landmark; before the planner starts the pseudo-landmark is ag
  itself, which is what HIGL's NaN-masking of an infinite landmark amounts to).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ebt_jax.agents.higl import acting
from ebt_jax.agents.higl.types import HIGLParts, HIGLState
from ebt_jax.agents.types import Episode
from ebt_jax.hrl import adjacency, losses, novelty, relabel
from ebt_jax.rl import networks, replay, td3


def _flat(tree):
    """``[T, N, ...] -> [T * N, ...]`` (time-major: env order kept within a step)."""
    return jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), tree)


def store_episode(agent: HIGLParts, state: HIGLState, ep: Episode):
    """Write an episode's low-level transitions and k-step segments to the replay buffers.

    Returns ``(state, stats)`` with the episode's mean low-level reward and unsafe-subgoal rate.
    """
    cfg = agent.config
    T, N = ep.reward.shape
    k, n_seg = cfg.k, T // cfg.k
    ag, next_ag, sg = (
        agent.env.achieved_goal(ep.obs),
        agent.env.achieved_goal(ep.next_obs),
        ep.extras,
    )
    r_low = losses.low_level_reward(ag, sg, next_ag, ep.violation, C_low=cfg.C_low, safe=cfg.safe)
    last_step = jnp.broadcast_to((jnp.arange(T) == T - 1)[:, None], (T, N)).astype(jnp.float32)
    low = td3.Transition(
        obs=ep.obs,
        goal=sg,
        action=ep.action,
        reward=r_low,
        next_obs=ep.next_obs,
        next_goal=losses.subgoal_transition(ag, sg, next_ag),
        done=last_step,
    )

    def segments(x):  # [T, N, ...] -> [n_seg, k, N, ...]
        return x.reshape((n_seg, k) + x.shape[1:])

    obs, act, rew, nxt = (
        segments(ep.obs),
        segments(ep.action),
        segments(ep.reward),
        segments(ep.next_obs),
    )
    ag_s, next_ag_s, sg0 = segments(ag), segments(next_ag), segments(sg)[:, 0]
    unsafe = agent.env.subgoal_unsafe(ag_s[:, 0] + sg0)  # [n_seg, N]
    last_seg = jnp.broadcast_to((jnp.arange(n_seg) == n_seg - 1)[:, None], (n_seg, N))
    high = replay.Segment(
        obs=obs[:, 0],
        goal=segments(ep.goal)[:, 0],
        subgoal=sg0,
        reward=losses.high_level_reward(
            jnp.moveaxis(rew, 1, -1),
            unsafe,
            C_sg=cfg.C_sg,
            scale=cfg.high_reward_scale,
            # "relabelled": update_high adds C_sg for the subgoal it trains on
            safe=cfg.safe and cfg.subgoal_penalty == "stored",
        ),
        next_obs=nxt[:, -1],
        done=last_seg.astype(jnp.float32),
        obs_seq=jnp.swapaxes(obs, 1, 2),
        action_seq=jnp.swapaxes(act, 1, 2),
        ag_seq=jnp.swapaxes(jnp.concatenate([ag_s[:, :1], next_ag_s], 1), 1, 2),
    )
    state = state.replace(
        low_buf=replay.add(state.low_buf, _flat(low)),
        high_buf=replay.add(state.high_buf, _flat(high)),
    )
    stats = {
        # mean over the episode's steps and envs
        "train/low_reward": r_low.mean(),
        "train/unsafe_subgoals": unsafe.astype(jnp.float32).mean(),
    }
    return state, stats


def _mean_scan(step, carry, xs):
    """``lax.scan`` of ``step(carry, x) -> (carry, metrics)`` that returns the metrics' means
    over the steps. The metrics (float32 scalars) are summed in the carry as one vector: one add
    per step, not a stacked record (or an add) per metric."""
    n = jax.tree.leaves(xs)[0].shape[0]
    _, shapes = jax.eval_shape(step, carry, jax.tree.map(lambda x: x[0], xs))
    if any(sd.shape != () or sd.dtype != jnp.float32 for sd in jax.tree.leaves(shapes)):
        raise TypeError(f"step metrics must be float32 scalars, got {shapes}")
    leaves, treedef = jax.tree.flatten(shapes)

    def body(c, x):
        carry, total = c
        carry, metrics = step(carry, x)
        return (carry, total + jnp.stack(jax.tree.leaves(metrics))), None

    zeros = jnp.zeros((len(leaves),), jnp.float32)
    (carry, total), _ = jax.lax.scan(body, (carry, zeros), xs)
    return carry, jax.tree.unflatten(treedef, list(total / n))


def _step_keys(key, n: int, per_step: int):
    """Keys of ``n`` scan steps, ``[n, per_step, 2]``: ``split(key, n)``, each split in
    ``per_step``, drawn in one vectorised pass before the scan (the keys a split inside every
    step would draw)."""
    return jax.vmap(lambda k: jax.random.split(k, per_step))(jax.random.split(key, n))


def update_low(agent: HIGLParts, state: HIGLState, low: td3.FlatTD3State, keys):
    """One controller TD3 step (flat form) on a uniform batch of ``state.low_buf`` (the config
    masks xy); ``keys [2, 2]``: sampling, update. Returns ``(low, metrics)``."""
    k_s, k_u = keys
    batch = replay.sample(state.low_buf, k_s, agent.config.batch_size)
    return td3.update_flat(agent.configs.low, low, batch, k_u)


def update_high(agent: HIGLParts, state: HIGLState, high: td3.FlatTD3State, keys, planner_on):
    """One manager TD3 step (flat form ``high``; ``state`` gives the buffers, the controller, the
    landmarks and the adjacency net): HIRO relabelling, planner landmark (once ``planner_on``),
    landmark loss; ``keys [4, 2]``: sampling, relabelling, landmarks, update. Returns
    ``(high, metrics)``."""
    cfg = agent.config
    k_s, k_rel, k_lm, k_u = keys
    b = replay.sample(state.high_buf, k_s, cfg.batch_size)
    subgoal = relabel.off_policy_correction(
        k_rel,
        lambda obs, sg: acting.low_action(agent, state, obs, sg),
        b.obs_seq,
        b.action_seq,
        b.ag_seq,
        b.subgoal,
        n_candidates=cfg.candidate_goals,
        subgoal_scale=cfg.subgoal_scale,
        pass_rows=networks.resolve_pass_rows(cfg.perf.network_pass_rows),
    )
    ag = b.ag

    def with_planner():
        with jax.named_scope("planner"):
            lm_obs, lm_xy = acting.training_landmarks(agent, state, k_lm)
            return acting.plan(agent, state, lm_obs, lm_xy, b.obs, b.goal)

    landmark = jax.lax.cond(planner_on, with_planner, lambda: ag)

    def extra(actions):
        return losses.landmark_loss(
            lambda xy: adjacency.embed(state.adj.params, xy),
            ag,
            actions,
            landmark,
            delta=cfg.delta,
            margin=0.5 * (cfg.r_margin_pos + cfg.r_margin_neg),
            coef=cfg.landmark_loss_coeff,
        )

    batch = b.to_transition(subgoal)
    if cfg.safe and cfg.subgoal_penalty == "relabelled":
        # r^sg of the transition's own action: the penalty is a function of the subgoal alone,
        # so unlike the env part it is known exactly for the relabelled subgoal
        unsafe = agent.env.subgoal_unsafe(ag + subgoal).astype(batch.reward.dtype)
        batch = batch._replace(reward=batch.reward - cfg.C_sg * unsafe)
    return td3.update_flat(agent.configs.high, high, batch, k_u, actor_extra_loss=extra)


def update_rnd(agent: HIGLParts, state: HIGLState, rnd: novelty.FlatRNDState, key):
    """One RND predictor step (flat form) on replay observations (HIGL trains RND on the
    controller buffer). Returns ``(rnd, loss)``."""
    b = replay.sample(state.low_buf, key, agent.config.batch_size)
    rnd, metrics = novelty.rnd_update_flat(agent.configs.rnd, rnd, b.obs)
    return rnd, metrics["rnd/loss"]


def update_novel_store(agent: HIGLParts, state: HIGLState, ep_obs):
    """Score an episode's states ``[M, O]`` by RND novelty and merge them into the top-N store."""
    scores = novelty.rnd_novelty(agent.configs.rnd, state.rnd, ep_obs)
    novel = novelty.novel_store_update(
        state.novel,
        agent.env.achieved_goal(ep_obs),
        scores,
        close_thr=agent.config.close_thr,
        new_obs=ep_obs,
    )
    return state.replace(novel=novel)


def learn_keys(key):
    """The four keys of one episode-end: ``(k_low, k_high, k_adj, k_rnd)``."""
    return tuple(jax.random.split(key, 4))


def uses_novelty(agent: HIGLParts) -> bool:
    """Whether RND novelty (its store and predictor updates) is part of the schedule."""
    return agent.config.n_landmark_novelty > 0


def fuses_rnd(agent: HIGLParts) -> bool:
    """RND reads the same replay but shares no parameters with the controller, so when both run
    equally often (HIGL: once per env step each) one loop does both: half the sequential steps."""
    return uses_novelty(agent) and agent.schedule.rnd == agent.schedule.low


def update_low_and_rnd(agent: HIGLParts, state: HIGLState, k_low, k_rnd):
    """The controller's ``schedule.low`` TD3 steps (and the RND steps when fused, see
    :func:`fuses_rnd`), carried in flat form. Returns ``(state, low metrics, rnd loss or None)``,
    each metric the mean over the steps."""
    n, fuse_rnd = agent.schedule, fuses_rnd(agent)
    low_keys, rnd_keys = _step_keys(k_low, n.low, 2), jax.random.split(k_rnd, n.rnd)

    def low_body(carry, keys):
        low, rnd = carry
        low, m = update_low(agent, state, low, keys[0])
        if fuse_rnd:
            with jax.named_scope("rnd"):
                rnd, m["rnd_loss"] = update_rnd(agent, state, rnd, keys[1])
        return (low, rnd), m

    rnd0 = novelty.rnd_flatten(state.rnd) if fuse_rnd else None
    with jax.named_scope("low_update"):
        (low, rnd), low_m = _mean_scan(
            low_body, (td3.flatten(state.low), rnd0), (low_keys, rnd_keys if fuse_rnd else low_keys)
        )
    state = state.replace(low=td3.unflatten(low))
    if fuse_rnd:
        state = state.replace(rnd=novelty.rnd_unflatten(rnd))
    return state, low_m, low_m.pop("rnd_loss", None)


def planner_on(agent: HIGLParts, global_step):
    """Whether the manager's updates use the planner's landmark at ``global_step``."""
    return global_step >= agent.config.planner_start_step


def update_high_steps(agent: HIGLParts, state: HIGLState, k_high, planner_on):
    """The manager's ``schedule.high`` TD3 steps, carried in flat form. Returns
    ``(state, metrics)``, each metric the mean over the steps."""
    with jax.named_scope("high_update"):
        high, metrics = _mean_scan(
            lambda h, kk: update_high(agent, state, h, kk, planner_on),
            td3.flatten(state.high),
            _step_keys(k_high, agent.schedule.high, 4),
        )
    return state.replace(high=td3.unflatten(high)), metrics


def add_trajectories(agent: HIGLParts, state: HIGLState, ep: Episode):
    """Accumulate the episode's achieved-goal trajectories into the adjacency labels."""
    with jax.named_scope("adjacency"):
        ag_traj = jnp.concatenate(
            [agent.env.achieved_goal(ep.obs[:1]), agent.env.achieved_goal(ep.next_obs)]
        )
        adj = adjacency.adjacency_add_trajectories(state.adj, jnp.swapaxes(ag_traj, 0, 1))
        return state.replace(adj=adj)


def adjacency_due(agent: HIGLParts, global_step):
    """Whether the episode ending at ``global_step`` crossed an ``adj_every_steps`` boundary."""
    every = agent.config.adj_every_steps
    return (global_step // every) > ((global_step - agent.schedule.steps_per_episode) // every)


def retrain_adjacency(agent: HIGLParts, state: HIGLState, k_adj):
    """HRAC retraining of the adjacency net. Returns ``(state, last epoch's loss)``."""
    with jax.named_scope("adjacency"):
        adj, loss = _retrain_adjacency(agent, state.adj, k_adj)
        return state.replace(adj=adj), loss


def update_rnd_steps(agent: HIGLParts, state: HIGLState, k_rnd):
    """The RND predictor's ``schedule.rnd`` steps (when not fused), carried in flat form.
    Returns ``(state, mean loss)``."""
    with jax.named_scope("rnd"):
        rnd, loss = _mean_scan(
            lambda r, kk: update_rnd(agent, state, r, kk),
            novelty.rnd_flatten(state.rnd),
            jax.random.split(k_rnd, agent.schedule.rnd),
        )
    return state.replace(rnd=novelty.rnd_unflatten(rnd)), loss


def learn_metrics(stats, low_m, high_m, adj_loss, rnd_loss) -> dict:
    """An episode-end's scalar metrics from its updates' mean metrics (``rnd_loss`` or None)."""
    return {
        **stats,
        **{f"low/{name}": v for name, v in low_m.items()},
        **{f"high/{name}": v for name, v in high_m.items()},
        # NaN on episodes without a retraining (the chunk metric is the nanmean)
        "adjacency/loss": adj_loss,
        "rnd/loss": rnd_loss if rnd_loss is not None else jnp.zeros((), jnp.float32),
    }


def learn(agent: HIGLParts, state: HIGLState, ep: Episode, key, global_step):
    """HIGL's episode-end schedule: store, novelty store, controller, manager, adjacency, RND."""
    state, stats = store_episode(agent, state, ep)
    k_low, k_high, k_adj, k_rnd = learn_keys(key)
    if uses_novelty(agent):
        with jax.named_scope("rnd"):
            state = update_novel_store(agent, state, ep.obs.reshape(-1, ep.obs.shape[-1]))
    state, low_m, rnd_loss = update_low_and_rnd(agent, state, k_low, k_rnd)
    state, high_m = update_high_steps(agent, state, k_high, planner_on(agent, global_step))
    state = add_trajectories(agent, state, ep)
    with jax.named_scope("adjacency"):
        adj, adj_loss = jax.lax.cond(
            adjacency_due(agent, global_step),
            lambda a, kk: _retrain_adjacency(agent, a, kk),
            lambda a, kk: (a, jnp.float32(jnp.nan)),
            state.adj,
            k_adj,
        )
        state = state.replace(adj=adj)
    if uses_novelty(agent) and not fuses_rnd(agent):
        state, rnd_loss = update_rnd_steps(agent, state, k_rnd)
    return state, learn_metrics(stats, low_m, high_m, adj_loss, rnd_loss)


def _retrain_adjacency(agent: HIGLParts, adj, key):
    """HRAC retraining: ``adj_epochs`` passes over all visited cell pairs; the last epoch's loss."""
    adj, m = adjacency.adjacency_train_epochs(agent.configs.adjacency, adj, key)
    return adj, m["adjacency/loss"]
