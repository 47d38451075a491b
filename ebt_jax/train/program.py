"""The compiled training program (docs/design.md#training): pure per-seed functions over a ``TrainState``.

``make_train(cfg)`` returns ``Program(init, run_chunk, train, evaluate, agent)``:

- ``init(key) -> TrainState``;
- ``run_chunk(state, chunk) -> (state, metrics)``: ``chunk_episodes`` lockstep training episodes
  (each: the training unroll, then the agent's episode-end updates), then one evaluation on the
  env's evaluation goal by the agent's executor (the agent registry: the policy's episodes, or
  the Fig. 3 execution tree's over the agent's components). ``chunk`` must be unbatched, so schedule decisions (planner start,
  adjacency retraining) stay real branches under the seed ``vmap``;
- ``train(key) -> (state, metrics [num_chunks])``: the whole run as a scan over chunks;
- ``evaluate(agent_state, key, goal, num_episodes) -> (episodes, traj)``.

A sweep is ``jax.vmap`` over the seed axis (``Trainer`` does this and shards the axis).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from ebt_jax.agents import make_agent
from ebt_jax.agents.ebt.components import from_higl_replay
from ebt_jax.agents.ebt.execute import execute_tree
from ebt_jax.agents.ebt.shield import Shield, ShieldConfig
from ebt_jax.agents.ebt.tree import ExecConfig
from ebt_jax.agents.registry import executor_of
from ebt_jax.agents.types import AgentState
from ebt_jax.envs import GoalEnv
from ebt_jax.envs import make_env as make_named_env
from ebt_jax.train.acting import evaluation_env, evaluation_unroll, training_unroll
from ebt_jax.train.config import TrainConfig


@struct.dataclass
class TrainState:
    """Everything one seed carries from chunk to chunk (checkpointed as is)."""

    # the agent's learned state, replay buffers included
    agent: AgentState
    # the seed's key for the next episode / evaluation
    key: jax.Array


class Program(NamedTuple):
    """The pure per-seed functions of one run config, and the agent they drive."""

    init: Callable
    run_chunk: Callable
    train: Callable
    evaluate: Callable
    # the agent object (ebt_jax.agents.types.Agent) the functions were built with
    agent: Any


# the chunk evaluation's per-episode statistics (the eval/... metrics)
EVAL_METRICS = ("success", "violations", "steps")


def make_env(cfg: TrainConfig) -> GoalEnv:
    """The run's environment (its config is ``cfg.env``)."""
    return make_named_env(cfg.env_name, cfg.env)


def _chunk_metrics(ep_metrics: dict, ev: dict, nonfinite: jax.Array) -> dict:
    """Chunk means of the episodes' metrics (adjacency: over episodes that retrained) and the
    evaluation's means."""
    metrics = {
        n: jnp.nanmean(v) if n == "adjacency/loss" else v.mean() for n, v in ep_metrics.items()
    }
    metrics.update({f"eval/{n}": ev[n].mean() for n in EVAL_METRICS})
    metrics["nonfinite_params"] = nonfinite
    return metrics


def run_shields(cfg: TrainConfig, env: GoalEnv, eval_env: GoalEnv):
    """``agent.shield``: the one safety shield (agents/ebt/shield.py) over every step of a run.
    Returns the training env's shield, the evaluation env's and the tree executor's config
    (shields None and the plain config when the flag is off)."""
    if not cfg.agent.shield:
        return None, None, ExecConfig()
    config = ShieldConfig()
    return Shield(env, config), Shield(eval_env, config), ExecConfig(shield=config)


def make_train(
    cfg: TrainConfig,
    env: GoalEnv | None = None,
    *,
    checked: bool = False,
    tree_eval: jax.Array | None = None,
) -> Program:
    """Build the pure per-seed training functions for ``cfg`` (validated before anything compiles).

    For the joint program of :mod:`ebt_jax.train.joint`: ``checked`` (the caller validated the
    run configs this one stands for; ``cfg`` may hold traced per-run values) and ``tree_eval``
    (a traced bool []: the chunk evaluation runs both executors and keeps the tree's where it
    is true; None: the agent's own executor, the only one that runs)."""
    if not checked:
        cfg.validate()
    env = env if env is not None else make_env(cfg)
    env.check_goals(np.asarray([cfg.env.eval_goal], np.float32))
    agent = make_agent(cfg, env)
    eval_env = evaluation_env(env)
    eval_goal = jnp.asarray(cfg.env.eval_goal, jnp.float32)
    train_shield, eval_shield, tree_config = run_shields(cfg, env, eval_env)

    def init(key: jax.Array) -> TrainState:
        k_agent, k_run = jax.random.split(key)
        return TrainState(agent=agent.init(k_agent), key=k_run)

    def evaluate(agent_state, key, goal=eval_goal, num_episodes: int = cfg.eval_episodes):
        with jax.named_scope("evaluation"):
            return evaluation_unroll(
                agent, eval_env, agent_state, key, goal, num_episodes, eval_shield
            )

    def chunk_evaluation(agent_state, key) -> dict:
        """The evaluation at the end of a chunk, by the agent's executor (the agent registry):
        the policy's episodes, or the Fig. 3 tree's over the agent's components (its coverage
        landmarks drawn from its replay buffer), so an EBT's Fig. 5 curve is the tree's."""
        if tree_eval is None:
            if executor_of(cfg.agent.name) == "policy":
                return policy_evaluation(agent_state, key)
            return tree_evaluation(agent_state, key)
        policy, tree = policy_evaluation(agent_state, key), tree_evaluation(agent_state, key)
        return jax.tree.map(lambda p, t: jnp.where(tree_eval, t, p), policy, tree)

    def policy_evaluation(agent_state, key) -> dict:
        ev = evaluate(agent_state, key)[0]
        return {n: ev[n] for n in EVAL_METRICS}

    def tree_evaluation(agent_state, key) -> dict:
        k_landmarks, k_episodes = jax.random.split(key)
        with jax.named_scope("evaluation"):
            components = from_higl_replay(agent, agent_state, k_landmarks)
            ex = execute_tree(
                components, env, eval_goal, k_episodes, cfg.eval_episodes, tree_config
            )
        return {n: ex.stats[n] for n in EVAL_METRICS}

    def episode(ts: TrainState, index: jax.Array):
        key, k_roll, k_learn = jax.random.split(ts.key, 3)
        with jax.named_scope("env_actor"):
            ep = training_unroll(agent, env, ts.agent, k_roll, cfg.num_envs, train_shield)
        global_step = (index + 1) * cfg.steps_per_episode
        agent_state, metrics = agent.learn(ts.agent, ep, k_learn, global_step)
        # safety violations per training episode, mean over the lockstep envs
        metrics["train/violations"] = ep.violation.sum(0).mean()
        return TrainState(agent=agent_state, key=key), metrics

    def run_chunk(ts: TrainState, chunk: jax.Array):
        indices = chunk * cfg.chunk_episodes + jnp.arange(cfg.chunk_episodes)
        ts, ep_metrics = jax.lax.scan(episode, ts, indices)
        key, k_eval = jax.random.split(ts.key)
        ev = chunk_evaluation(ts.agent, k_eval)
        metrics = _chunk_metrics(ep_metrics, ev, agent.count_nonfinite(ts.agent))
        return ts.replace(key=key), metrics

    def train(key: jax.Array):
        return jax.lax.scan(run_chunk, init(key), jnp.arange(cfg.num_chunks))

    return Program(init=init, run_chunk=run_chunk, train=train, evaluate=evaluate, agent=agent)
