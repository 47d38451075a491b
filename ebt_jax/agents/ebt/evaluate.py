"""Evaluation of a trained run by the Fig. 3 execution tree (SPEC §E, §G): the EBT row of Table I.

`evaluate_tree(trainer, state, goals, episodes, seed)` has the contract of
`ebt_jax.evaluate.evaluate_trainer` (the policy executor), so Table I and `ebt-jax eval` treat the
two executors alike. Per seed of the run, the components are the seed's trained policies with the
paper's landmarks (`from_higl_replay`: 20 coverage landmarks by FPS over replay states keeping
delta clearance); per goal, `run("tree", ...)` executes `episodes` episodes in lockstep.

Keys: the episodes of seed column s start from `split(PRNGKey(seed), S)[s]`, the key
`evaluate_trainer` gives its episodes (every goal of a seed shares it there too), so the tree and
the policy rows start their episodes from the same states; the landmarks of seed s are drawn with
`split(fold_in(PRNGKey(seed), LANDMARK_STREAM), S)[s]`, an independent stream.
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np

from ebt_jax.agents.ebt.components import from_higl_replay
from ebt_jax.agents.ebt.execute import run
from ebt_jax.agents.ebt.tree import ExecConfig
from ebt_jax.agents.higl import HIGLAgent

# Agents whose checkpoints the Fig. 3 tree executes (SPEC §E: higl_safe's learned components).
TREE_AGENTS = ("higl_safe", "ebt")
# fold_in constant of the landmark keys (kept apart from the episodes' keys)
LANDMARK_STREAM = 0x4C4D4B


def check_tree_agent(agent_name: str) -> None:
    """ValueError unless a run of ``agent_name`` can be executed by the Fig. 3 tree."""
    if agent_name not in TREE_AGENTS:
        raise ValueError(
            f"the Fig. 3 tree executes {' or '.join(TREE_AGENTS)} checkpoints (the safe agents' "
            f"learned components); this run trained {agent_name!r}: use the policy executor"
        )


def evaluate_tree(
    trainer: Any,
    state: Any,
    goals: Any,
    episodes: int = 20,
    seed: int = 1234,
    config: ExecConfig | None = None,
    num_landmarks: int | None = None,
) -> dict:
    """Execute every seed of ``state`` by the Fig. 3 tree on each goal, ``episodes`` per goal.

    trainer: an ``ebt_jax.train.Trainer`` (its ``agent``, ``env`` and ``cfg`` are read);
    state: its ``TrainState`` with a leading seed axis S; goals: ``[G, 2]`` (x, y);
    num_landmarks: keep the first this many of the agent's ``n_landmark_coverage`` FPS landmarks
    (greedy FPS picks are a prefix of a longer run's; 0: the landmark path is the goal alone;
    None: all of them, the paper's 20).
    Returns ``{"goals": [G, 2], "success"|"violations"|"steps"|"ticks"|"stalls": [G, S, E]
    numpy}``: success 0/1, safety violations, env steps to the goal (or the episode length),
    ticks of the tree and slots lost at the tick cap (``stalls``, reported, never hidden).
    A goal inside a wall or out of bounds, a run of another agent, or a bad episode count raise
    ``ValueError`` before anything is compiled.
    """
    goals = np.asarray(goals, np.float32)
    if goals.ndim != 2 or goals.shape[1] != 2 or goals.shape[0] < 1:
        raise ValueError(f"goals must have shape [G, 2] with G >= 1, got {goals.shape}")
    trainer.env.check_goals(goals)
    check_tree_agent(trainer.cfg.agent.name)
    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive int, got {episodes!r}")
    agent = trainer.agent
    n_cov = trainer.cfg.agent.n_landmark_coverage
    if num_landmarks is not None and not 0 <= num_landmarks <= n_cov:
        raise ValueError(f"num_landmarks must be in [0, {n_cov}], got {num_landmarks}")
    if not isinstance(agent, HIGLAgent):
        raise ValueError(
            f"the tree's components come from a HIGL-family agent; got {type(agent).__name__}"
        )
    S = jax.tree.leaves(state.agent)[0].shape[0]
    base = jax.random.PRNGKey(seed)
    episode_keys = jax.random.split(base, S)
    landmark_keys = jax.random.split(jax.random.fold_in(base, LANDMARK_STREAM), S)
    names = ("success", "violations", "steps", "ticks", "stalls")
    out = {n: np.zeros((len(goals), S, episodes), np.float32) for n in names}
    for s in range(S):
        seed_state = jax.tree.map(lambda x, s=s: x[s], state.agent)
        components = from_higl_replay(agent, seed_state, landmark_keys[s])
        if num_landmarks is not None:
            components = components.replace(landmark_obs=components.landmark_obs[:num_landmarks])
        for g, goal in enumerate(goals):
            ex = run("tree", components, trainer.env, goal, episode_keys[s], episodes, config)
            stats = jax.device_get(ex.stats)
            for n in names:
                out[n][g, s] = np.asarray(stats[n])
    out["goals"] = goals
    return out
