"""Agent configuration: the paper's three agents differ only by these fields (SPEC §E)."""

from __future__ import annotations

import dataclasses

AGENTS = ("higl", "higl_safe", "ebt")


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    """HIGL hyperparameters (HIGL's PointMaze-v1 script values) and the safety terms of HIGL Safe / EBT."""

    name: str = "higl"  # one of "higl", "higl_safe", "ebt"
    k: int = (
        10  # subgoal period: the subgoal policy acts every k env steps (HIGL manager_propose_freq)
    )
    subgoal_scale: float = 10.0  # subgoal range ±10 (HIGL man_scale for PointMaze)
    hidden: tuple[int, ...] = (300, 300)  # MLP widths of both TD3 learners (HIGL 300-300)
    td3_init: str = "torch"  # TD3 nets: "torch" (nn.Linear's U(±1/sqrt(fan_in)), HIGL) or "flax"
    actor_lr: float = 1e-4  # Adam learning rate of both actors (HIGL man/ctrl_act_lr)
    critic_lr: float = 1e-3  # Adam learning rate of both critics (HIGL man/ctrl_crit_lr)
    low_discount: float = 0.95  # HIGL ctrl_discount
    high_discount: float = 0.99  # HIGL discount
    low_noise: float = 1.0  # exploration noise std on low-level actions (HIGL ctrl_noise_sigma)
    high_noise: float = 1.0  # exploration noise std on subgoals (HIGL man_noise_sigma)
    high_reward_scale: float = (
        0.1  # HIGL man_rew_scale: high-level reward = 0.1 * sum of k env rewards
    )
    batch_size: int = 128  # TD3 batch for both levels (HIGL ctrl/man_batch_size)
    low_buffer_size: int = 200_000  # low-level replay capacity (HIGL ctrl_buffer_size)
    high_buffer_size: int = 200_000  # high-level replay capacity (HIGL man_buffer_size)
    candidate_goals: int = 10  # HIRO off-policy correction candidates (HIGL candidate_goals)
    landmark_loss_coeff: float = 20.0  # HIGL landmark_loss_coeff
    delta: float = 0.5  # HIGL --delta: pseudo-landmark distance from ag (PointMaze script 0.5)
    adj_factor: float = (
        0.7  # HIGL --adj_factor: adjacent pairs are < int(k * adj_factor) steps apart
    )
    r_margin_pos: float = 1.0  # adjacency contrastive margin for adjacent pairs (HRAC)
    r_margin_neg: float = 1.2  # adjacency contrastive margin for non-adjacent pairs (HRAC)
    n_landmark_coverage: int = 20  # FPS coverage landmarks (HIGL n_landmark_coverage)
    n_landmark_novelty: int = (
        20  # RND novelty landmarks (HIGL n_landmark_novelty; 0 disables novelty)
    )
    initial_sample: int = 1000  # replay states sampled before FPS (HIGL initial_sample)
    clip_v: float = -38.0  # planner: edges with value below this are cut (HIGL clip_v)
    goal_thr: float = -10.0  # planner: choose the goal itself when value(cur -> goal) > goal_thr
    planner_heat: float = 0.9  # soft max-plus temperature of HIGL's value iteration
    planner_iterations: int = 20  # max-plus iterations of HIGL's value iteration
    planner_start_step: int = 60_000  # env steps before the planner (and landmark loss) starts
    close_thr: float = 0.2  # novelty store: drop stored states within this distance of new ones
    adj_every_steps: int = (
        50_000  # adjacency net retrained every this many env steps (traj_buffer_size)
    )
    adj_epochs: int = (
        25  # passes over all visited cell pairs per adjacency retraining (HRAC r_training_epochs)
    )
    adj_batch_size: int = 64  # HRAC r_batch_size
    # safety (HIGL Safe, EBT)
    safe: bool = (
        False  # add the C_low / C_sg penalties and give the low level the proximity readings
    )
    C_low: float = 10.0  # low-level penalty when the agent's clearance < eps
    C_sg: float = 10.0  # subgoal penalty when the subgoal's clearance < eps_sg
    eps: float = 0.02  # safety-violation clearance threshold (paper epsilon)
    eps_sg: float = 0.03  # unsafe-subgoal clearance threshold (paper epsilon for subgoals)
    landmark_clearance: float = (
        0.0  # training landmarks keep this clearance (paper delta=0.5 for safe agents)
    )

    def __post_init__(self):
        if self.name not in AGENTS:
            raise ValueError(f"unknown agent {self.name!r}; choose one of {AGENTS}")
        if self.td3_init not in ("torch", "flax"):
            raise ValueError(f"td3_init must be 'torch' or 'flax', got {self.td3_init!r}")
        if self.k < 1:
            raise ValueError(f"k must be >= 1, got {self.k}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if self.n_landmark_coverage < 1:
            raise ValueError("n_landmark_coverage must be >= 1")
        if self.initial_sample < self.n_landmark_coverage:
            raise ValueError(
                f"initial_sample ({self.initial_sample}) must be >= n_landmark_coverage "
                f"({self.n_landmark_coverage}): FPS picks landmarks from that sample"
            )
        if int(self.k * self.adj_factor) < 2:
            raise ValueError(
                f"int(k * adj_factor) = {int(self.k * self.adj_factor)} leaves no adjacent pairs"
            )


def agent_config(name: str, **overrides) -> AgentConfig:
    """The paper's agent presets: ``higl`` (no penalties, no sensors), ``higl_safe`` and ``ebt`` (penalties + sensors)."""
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; choose one of {AGENTS}")
    base = dict(name=name)
    if name in ("higl_safe", "ebt"):
        base.update(safe=True, landmark_clearance=0.5)
    base.update(overrides)
    return AgentConfig(**base)
