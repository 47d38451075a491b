"""Agent configuration: the paper's three agents differ only by these fields (docs/design.md#agents)."""

from __future__ import annotations

import dataclasses
from typing import Literal

from ebt_jax.bt.runtime import JOIN_MODES
from ebt_jax.hrl.adjacency import AdjacencyConfig
from ebt_jax.hrl.planner import PlannerConfig
from ebt_jax.rl.networks import check_paired, check_pass_rows
from ebt_jax.rl.td3 import TD3Config
from ebt_jax.validation import check_choice, check_int, check_real, fail


@dataclasses.dataclass(frozen=True)
class PerfConfig:
    """How the computation is laid out, never what it computes: every option leaves results
    unchanged (up to the last bits of a batched matmul); "auto" picks per backend."""

    # rows per network pass over the manager update's large row batches (the planner's pair
    # values, HIRO relabelling's candidate actions): None, an int, or "auto" (one pass on GPU,
    # passes on CPU; ebt_jax.rl.networks.resolve_pass_rows)
    network_pass_rows: int | None | Literal["auto"] = "auto"
    # each online network and its frozen partner (TD3 target actor / critics, RND target) as one
    # batched pass in the updates: True, False or "auto" (on GPU, off on CPU;
    # ebt_jax.rl.networks.resolve_paired)
    paired_passes: bool | Literal["auto"] = "auto"
    # how bt.tick rebuilds a concrete tree's per-node vectors (ebt_jax.bt.runtime.JOIN_MODES);
    # read where trees tick one at a time (run_demo, benchmarks/bt_tick.py): the agents' trees
    # tick batched (bt.tick_batch), which has no such choice
    tick_join: Literal[JOIN_MODES] = "auto"

    def __post_init__(self):
        check_pass_rows(self.network_pass_rows, "network_pass_rows")
        check_paired(self.paired_passes)
        if self.tick_join not in JOIN_MODES:
            raise ValueError(f"tick_join must be one of {JOIN_MODES}, got {self.tick_join!r}")


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    """HIGL hyperparameters (HIGL's PointMaze-v1 script values) and the safety terms of HIGL Safe / EBT.

    A value that a learner's own config also holds (TD3, HRAC adjacency, planner) is that
    config's default, so each of HIGL's values is written once.

    The safety thresholds (eps, eps_sg) are the environment's (``PointMazeConfig``): the
    environment alone decides what a violation and an unsafe subgoal are (docs/design.md#envs).
    """

    # the agent: a name registered in ebt_jax.agents.registry.AGENTS (its entry gives the rest)
    name: str
    # subgoal period: the subgoal policy acts every k env steps (HIGL manager_propose_freq)
    k: int = 10
    # subgoal range ±10 (HIGL man_scale for PointMaze)
    subgoal_scale: float = 10.0
    # MLP widths of both TD3 learners (HIGL 300-300)
    hidden: tuple[int, ...] = TD3Config.hidden
    # TD3 nets: "torch" (nn.Linear's U(±1/sqrt(fan_in)), HIGL) or "flax"
    td3_init: str = "torch"
    # Adam learning rate of both actors (HIGL man/ctrl_act_lr)
    actor_lr: float = TD3Config.actor_lr
    # Adam learning rate of both critics (HIGL man/ctrl_crit_lr)
    critic_lr: float = TD3Config.critic_lr
    # low-level discount (HIGL ctrl_discount)
    low_discount: float = 0.95
    # high-level discount (HIGL discount)
    high_discount: float = 0.99
    # exploration noise std on low-level actions (HIGL ctrl_noise_sigma)
    low_noise: float = 1.0
    # exploration noise std on subgoals (HIGL man_noise_sigma)
    high_noise: float = 1.0
    # HIGL man_rew_scale: high-level reward = 0.1 * sum of k env rewards
    high_reward_scale: float = 0.1
    # TD3 batch for both levels (HIGL ctrl/man_batch_size)
    batch_size: int = 128
    # low-level replay capacity (HIGL ctrl_buffer_size)
    low_buffer_size: int = 200_000
    # high-level replay capacity (HIGL man_buffer_size)
    high_buffer_size: int = 200_000
    # HIRO off-policy correction candidates (HIGL candidate_goals)
    candidate_goals: int = 10
    # weight of the landmark loss in the subgoal actor loss (HIGL landmark_loss_coeff)
    landmark_loss_coeff: float = 20.0
    # pseudo-landmark distance from ag (HIGL --delta, PointMaze script 0.5)
    delta: float = 0.5
    # adjacent pairs are < int(k * adj_factor) steps apart (HIGL --adj_factor)
    adj_factor: float = AdjacencyConfig.adj_factor
    # adjacency contrastive margin for adjacent pairs (HRAC)
    r_margin_pos: float = AdjacencyConfig.margin_pos
    # adjacency contrastive margin for non-adjacent pairs (HRAC)
    r_margin_neg: float = AdjacencyConfig.margin_neg
    # FPS coverage landmarks (HIGL n_landmark_coverage)
    n_landmark_coverage: int = 20
    # RND novelty landmarks (HIGL n_landmark_novelty; 0 disables novelty)
    n_landmark_novelty: int = 20
    # replay states sampled before FPS (HIGL initial_sample)
    initial_sample: int = 1000
    # planner: edges with value below this are cut (HIGL clip_v)
    clip_v: float = PlannerConfig.clip_v
    # planner: choose the goal itself when value(cur -> goal) > goal_thr
    goal_thr: float = PlannerConfig.goal_thr
    # soft max-plus temperature of HIGL's value iteration
    planner_heat: float = PlannerConfig.heat
    # max-plus iterations of HIGL's value iteration
    planner_iterations: int = PlannerConfig.iterations
    # the performance options (network passes, paired passes, tick join mode)
    perf: PerfConfig = PerfConfig()
    # env steps before the planner (and landmark loss) starts
    planner_start_step: int = 60_000
    # novelty store: drop stored states within this distance of new ones
    close_thr: float = 0.2
    # adjacency net retrained every this many env steps (HIGL traj_buffer_size)
    adj_every_steps: int = 50_000
    # passes over all visited cell pairs per adjacency retraining (HRAC r_training_epochs)
    adj_epochs: int = AdjacencyConfig.epochs
    # adjacency training batch (HRAC r_batch_size)
    adj_batch_size: int = AdjacencyConfig.batch_size
    # HIGL Safe / EBT: add the C_low / C_sg penalties and observe the proximity readings
    safe: bool = False
    # low-level penalty on a step that is a safety violation (env.violation)
    C_low: float = 10.0
    # subgoal penalty when the subgoal is unsafe (env.subgoal_unsafe)
    C_sg: float = 10.0
    # training landmarks keep this wall clearance (paper delta = 0.5 for safe agents)
    landmark_clearance: float = 0.0
    # which subgoal of a replayed segment C_sg judges: "relabelled" (the subgoal the manager
    # update trains on after HIRO's off-policy correction: r^sg of that action) or "stored"
    # (the subgoal proposed when acting, penalty fixed into the stored reward; runs before
    # this field)
    subgoal_penalty: str = "relabelled"
    # beyond the paper: every env step of training (exploration and the chunk evaluations)
    # takes the low-level action through the safety shield (ebt_jax.agents.ebt.shield, its
    # default ShieldConfig), and the replay stores the action taken
    shield: bool = False

    def inert_fields(self) -> tuple[str, ...]:
        """Fields that cannot change this agent's training (a run's preset label ignores them):
        `subgoal_penalty` without the safety terms (HIGL has no C_sg to place)."""
        return () if self.safe else ("subgoal_penalty",)

    def validate(self, prefix: str = "agent.") -> None:
        """Fail fast, before anything is compiled: every field in its allowed range (``prefix``
        names the fields in the message, e.g. ``agent.critic_lr``); raises ``ConfigError``."""
        p = prefix
        if not isinstance(self.name, str) or not self.name:
            fail(f"{p}name", self.name, "a registered agent's name")
        check_choice(f"{p}subgoal_penalty", self.subgoal_penalty, ("relabelled", "stored"))
        check_choice(f"{p}td3_init", self.td3_init, ("torch", "flax"))
        check_choice(f"{p}safe", self.safe, (False, True))
        check_choice(f"{p}shield", self.shield, (False, True))
        for name in (
            "k",
            "batch_size",
            "low_buffer_size",
            "high_buffer_size",
            "n_landmark_coverage",
            "planner_iterations",
            "adj_every_steps",
            "adj_epochs",
            "adj_batch_size",
        ):
            check_int(f"{p}{name}", getattr(self, name), low=1)
        for name in ("candidate_goals", "n_landmark_novelty", "planner_start_step"):
            check_int(f"{p}{name}", getattr(self, name), low=0)
        if not isinstance(self.hidden, tuple) or not self.hidden:
            fail(f"{p}hidden", self.hidden, "a non-empty tuple of layer widths")
        for width in self.hidden:
            check_int(f"{p}hidden", width, low=1)
        for name in ("actor_lr", "critic_lr", "subgoal_scale", "planner_heat", "adj_factor"):
            check_real(f"{p}{name}", getattr(self, name), low=0, low_open=True)
        for name in ("low_discount", "high_discount"):
            check_real(f"{p}{name}", getattr(self, name), low=0, high=1)
        for name in (
            "low_noise",
            "high_noise",
            "landmark_loss_coeff",
            "delta",
            "close_thr",
            "C_low",
            "C_sg",
            "landmark_clearance",
        ):
            check_real(f"{p}{name}", getattr(self, name), low=0)
        for name in ("high_reward_scale", "r_margin_pos", "r_margin_neg", "clip_v", "goal_thr"):
            check_real(f"{p}{name}", getattr(self, name))
        if self.initial_sample < self.n_landmark_coverage:
            fail(
                f"{p}initial_sample",
                self.initial_sample,
                f">= n_landmark_coverage ({self.n_landmark_coverage}): FPS picks landmarks from "
                f"that sample",
            )
        if int(self.k * self.adj_factor) < 2:
            fail(
                f"{p}adj_factor",
                self.adj_factor,
                f"such that int(k * adj_factor) >= 2 (k = {self.k}: "
                f"{int(self.k * self.adj_factor)} leaves no adjacent pairs)",
            )
