"""The HIGL agent (and HIGL Safe): the agent interface (``ebt_jax.agents.types.Agent``) over
HIGL's acting and learning functions."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

from ebt_jax.agents.config import AgentConfig
from ebt_jax.agents.higl import acting, learner
from ebt_jax.agents.higl.types import GOAL_DIM, HIGLConfigs, HIGLState, Schedule
from ebt_jax.envs import GoalEnv
from ebt_jax.hrl import adjacency, novelty
from ebt_jax.rl import replay, td3


@dataclasses.dataclass(frozen=True, eq=False)
class HIGLAgent:
    """HIGL built once for a run: its config, the env it acts in, its converted library configs
    and its update schedule. Implements :class:`ebt_jax.agents.types.Agent`."""

    # the agent's hyperparameters (HIGL's, plus HIGL Safe's penalties)
    config: AgentConfig
    # the environment: clearance, violations and unsafe subgoals are its verdicts
    env: GoalEnv
    # TD3 / RND / adjacency / planner configs converted from ``config``
    configs: HIGLConfigs
    # updates per lockstep episode
    schedule: Schedule

    @property
    def obs_dim(self) -> int:
        return self.env.observation_size

    def init(self, key: jax.Array) -> HIGLState:
        cfg, c, obs_dim = self.config, self.configs, self.obs_dim
        k_low, k_high, k_rnd, k_adj = jax.random.split(key, 4)
        act_dim = self.env.action_size
        return HIGLState(
            low=td3.init(k_low, c.low, obs_dim, GOAL_DIM, act_dim),
            high=td3.init(k_high, c.high, obs_dim, GOAL_DIM, GOAL_DIM),
            rnd=novelty.rnd_init(k_rnd, c.rnd, obs_dim),
            novel=novelty.novel_store_init(
                max(cfg.n_landmark_novelty, 1), GOAL_DIM, obs_dim=obs_dim
            ),
            adj=adjacency.adjacency_init(k_adj, c.adjacency),
            low_buf=replay.init(
                td3.Transition.zeros(obs_dim, GOAL_DIM, act_dim), cfg.low_buffer_size
            ),
            high_buf=replay.init(
                replay.Segment.zeros(obs_dim, GOAL_DIM, act_dim, cfg.k), cfg.high_buffer_size
            ),
        )

    def init_actor(self, state, obs):
        return acting.init_actor(self, obs)

    def episode_keys(self, key, num_steps):
        return acting.episode_keys(self, key, num_steps)

    def train_action(self, state, actor, obs, goal, t, key):
        return acting.train_action(self, state, actor, obs, goal, t, key)

    def execution_action(self, state, actor, obs, goal, t):
        return acting.execution_action(self, state, actor, obs, goal, t)

    def learn(self, state, episode, key, global_step):
        return learner.learn(self, state, episode, key, global_step)

    def count_nonfinite(self, state: HIGLState) -> jax.Array:
        """NaN/inf entries of the learners' parameters (the novelty store's -inf slots are not params)."""
        params = (
            state.low.actor_params,
            state.low.critic_params,
            state.high.actor_params,
            state.high.critic_params,
            state.rnd.predictor,
            state.adj.params,
        )
        return sum(jnp.sum(~jnp.isfinite(x)) for x in jax.tree.leaves(params)).astype(jnp.float32)


def make_higl(cfg, env: GoalEnv) -> HIGLAgent:
    """The HIGL / HIGL Safe agent of a run config (``ebt_jax.train.TrainConfig``) in ``env``."""
    a, per_episode = cfg.agent, cfg.steps_per_episode
    schedule = Schedule(
        low=max(1, int(round(cfg.low_updates_per_step * per_episode))),
        high=max(1, int(math.ceil(cfg.high_updates_per_subgoal * per_episode / a.k))),
        rnd=max(1, int(round(cfg.rnd_updates_per_step * per_episode))),
        steps_per_episode=per_episode,
    )
    return HIGLAgent(
        config=a, env=env, configs=HIGLConfigs.from_agent_config(a, env), schedule=schedule
    )
