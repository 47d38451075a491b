"""HIGL's learning components as pure JAX: landmarks, novelty, planner, adjacency, relabelling, losses.

Builds on :mod:`ebt_jax.rl` only (docs/design.md#learners). Reference behaviour: the public HIGL code
(junsu-kim97/HIGL) and HRAC (trzhang0116/HRAC), PointMaze settings.
"""

from ebt_jax.hrl.adjacency import (
    AdjacencyConfig,
    AdjacencyState,
    adjacency_add_trajectories,
    adjacency_init,
    adjacency_labels,
    adjacency_train_epochs,
    adjacency_update,
    cell_centers,
    cell_index,
    contrastive_loss,
    embed,
)
from ebt_jax.hrl.landmarks import farthest_point_sampling, sample_coverage_landmarks
from ebt_jax.hrl.losses import (
    high_level_reward,
    landmark_loss,
    low_level_reward,
    pseudo_landmark,
    subgoal_transition,
)
from ebt_jax.hrl.novelty import (
    FlatRNDState,
    NovelStore,
    RNDConfig,
    RNDState,
    novel_store_init,
    novel_store_update,
    rnd_flatten,
    rnd_init,
    rnd_novelty,
    rnd_unflatten,
    rnd_update,
    rnd_update_flat,
)
from ebt_jax.hrl.planner import (
    PlannerConfig,
    build_graph,
    edge_values,
    goal_graph,
    landmark_goal_paths,
    next_on_path,
    plan,
    select_landmark,
    select_on_graph,
    shortest_paths,
)
from ebt_jax.hrl.relabel import off_policy_correction, relabel_candidates

__all__ = [
    "AdjacencyConfig",
    "AdjacencyState",
    "FlatRNDState",
    "NovelStore",
    "RNDConfig",
    "RNDState",
    "adjacency_add_trajectories",
    "adjacency_init",
    "adjacency_labels",
    "adjacency_train_epochs",
    "adjacency_update",
    "cell_centers",
    "cell_index",
    "contrastive_loss",
    "embed",
    "novel_store_init",
    "novel_store_update",
    "rnd_init",
    "rnd_novelty",
    "rnd_flatten",
    "rnd_unflatten",
    "rnd_update",
    "rnd_update_flat",
    "PlannerConfig",
    "build_graph",
    "edge_values",
    "farthest_point_sampling",
    "goal_graph",
    "high_level_reward",
    "landmark_goal_paths",
    "landmark_loss",
    "low_level_reward",
    "next_on_path",
    "off_policy_correction",
    "plan",
    "pseudo_landmark",
    "relabel_candidates",
    "sample_coverage_landmarks",
    "select_landmark",
    "select_on_graph",
    "shortest_paths",
    "subgoal_transition",
]
