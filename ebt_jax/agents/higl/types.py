"""HIGL's state pytrees and the agent object that carries its converted configs."""

from __future__ import annotations

import dataclasses
import math
from typing import Protocol

import jax
from flax import struct

from ebt_jax.agents.config import AgentConfig
from ebt_jax.envs import GOAL_DIM, GoalEnv
from ebt_jax.hrl import adjacency, novelty, planner
from ebt_jax.rl import replay, td3


@struct.dataclass
class HIGLState:
    """Everything one seed of a HIGL agent learns and stores (checkpointed as is)."""

    # controller (low level): raw obs with xy masked + relative subgoal -> action
    low: td3.TD3State
    # manager (high level): obs + final goal -> relative subgoal in ±subgoal_scale
    high: td3.TD3State
    # RND predictor and target (novelty of states)
    rnd: novelty.RNDState
    # the most novel states seen so far (novelty landmarks)
    novel: novelty.NovelStore
    # HRAC adjacency embedding and its visited-cell table
    adj: adjacency.AdjacencyState
    # low-level transitions (td3.Transition, goal = relative subgoal), all envs
    low_buf: replay.ReplayBuffer
    # high-level k-step segments (replay.Segment) for HIRO relabelling
    high_buf: replay.ReplayBuffer


@struct.dataclass
class HIGLActor:
    """What HIGL carries between steps of an episode (batched ``[N]``)."""

    # relative subgoal in force [N, GOAL_DIM]
    subgoal: jax.Array
    # achieved goal it is relative to [N, GOAL_DIM]
    origin: jax.Array


@dataclasses.dataclass(frozen=True)
class Schedule:
    """How many updates of each kind run at the end of one lockstep training episode."""

    # controller TD3 steps per episode
    low: int
    # manager TD3 steps per episode
    high: int
    # RND predictor steps per episode
    rnd: int
    # env steps per seed in one lockstep episode (num_envs * episode_length)
    steps_per_episode: int


@dataclasses.dataclass(frozen=True)
class HIGLConfigs:
    """The library configs HIGL's learners run with, converted once from an AgentConfig."""

    low: td3.TD3Config
    high: td3.TD3Config
    rnd: novelty.RNDConfig
    adjacency: adjacency.AdjacencyConfig
    planner: planner.PlannerConfig

    @classmethod
    def from_agent_config(cls, cfg: AgentConfig, env: GoalEnv) -> HIGLConfigs:
        """HIGL's controller and manager TD3 (no actor delay), RND, HRAC adjacency over the
        integer cells covering the maze, and the soft max-plus planner."""
        common = dict(
            hidden=cfg.hidden,
            actor_lr=cfg.actor_lr,
            critic_lr=cfg.critic_lr,
            policy_freq=1,
            torch_init=cfg.td3_init == "torch",
            paired_passes=cfg.perf.paired_passes,
        )
        (x0, y0), (x1, y1) = env.maze.bounds
        return cls(
            # HIGL no_xy: the controller does not see the absolute position
            low=td3.TD3Config(
                discount=cfg.low_discount, action_scale=1.0, masked_obs_dims=GOAL_DIM, **common
            ),
            high=td3.TD3Config(
                discount=cfg.high_discount, action_scale=cfg.subgoal_scale, **common
            ),
            rnd=novelty.RNDConfig(paired_passes=cfg.perf.paired_passes),
            adjacency=adjacency.AdjacencyConfig(
                margin_pos=cfg.r_margin_pos,
                margin_neg=cfg.r_margin_neg,
                k=cfg.k,
                adj_factor=cfg.adj_factor,
                batch_size=cfg.adj_batch_size,
                epochs=cfg.adj_epochs,
                cell_lo=(math.floor(x0), math.floor(y0)),
                cell_hi=(math.ceil(x1), math.ceil(y1)),
            ),
            planner=planner.PlannerConfig(
                cap=0.0,
                clip_v=cfg.clip_v,
                goal_thr=cfg.goal_thr,
                method="soft",
                heat=cfg.planner_heat,
                iterations=cfg.planner_iterations,
                value_pass_rows=cfg.perf.network_pass_rows,
            ),
        )


class HIGLParts(Protocol):
    """What HIGL's acting and learning functions read of the agent (``HIGLAgent`` has them)."""

    # the agent's hyperparameters
    config: AgentConfig
    # the environment it acts in
    env: GoalEnv
    # TD3 / RND / adjacency / planner configs converted from ``config``
    configs: HIGLConfigs
    # updates per lockstep episode
    schedule: Schedule
