"""Evaluation of a trained run by the Fig. 3 execution tree (docs/design.md#agents, #evaluation): the EBT row of Table I.

`evaluate_tree(trainer, state, goals, episodes, seed)` has the contract of
`ebt_jax.evaluate.evaluate_trainer` (the policy executor), so Table I and `ebt-jax eval` treat the
two executors alike. Per seed of the run, the components are the seed's trained policies with the
paper's landmarks (`from_higl_replay`: 20 coverage landmarks by FPS over replay states keeping
delta clearance); `run("tree", ...)` executes the goals' episodes in lockstep, one batch of
goals × `episodes` per seed.
`explain_trained` explains one episode of one seed (`ebt-jax explain`).

Keys: the episodes of seed column s start from `split(PRNGKey(seed), S)[s]`, the key
`evaluate_trainer` gives its episodes (every goal of a seed shares it there too), so the tree and
the policy rows start their episodes from the same states; the landmarks of seed s are drawn with
`split(fold_in(PRNGKey(seed), LANDMARK_STREAM), S)[s]`, an independent stream.
"""

from __future__ import annotations

import os
from typing import Any

import jax
import numpy as np

from ebt_jax import bt
from ebt_jax.agents.ebt import explain
from ebt_jax.agents.ebt.components import Components, from_higl_replay
from ebt_jax.agents.ebt.execute import goal_batch, run
from ebt_jax.agents.ebt.shield import ShieldConfig
from ebt_jax.agents.ebt.tree import ExecConfig
from ebt_jax.agents.higl import HIGLAgent
from ebt_jax.agents.registry import check_tree_agent

# fold_in constant of the landmark keys (kept apart from the episodes' keys)
LANDMARK_STREAM = 0x4C4D4B


def _check_source(trainer: Any, num_landmarks: int | None) -> None:
    """ValueError unless ``trainer``'s agent yields Components and ``num_landmarks`` fits."""
    if not isinstance(trainer.agent, HIGLAgent):
        name = type(trainer.agent).__name__
        raise ValueError(f"the EBT's components come from a HIGL-family agent; got {name}")
    n_cov = trainer.cfg.agent.n_landmark_coverage
    if num_landmarks is not None and not 0 <= num_landmarks <= n_cov:
        raise ValueError(f"num_landmarks must be in [0, {n_cov}], got {num_landmarks}")


def num_seeds_of(state: Any) -> int:
    """S, the leading seed axis of a ``TrainState``."""
    return int(jax.tree.leaves(state.agent)[0].shape[0])


def seed_components(
    trainer: Any,
    state: Any,
    seed_index: int,
    key: jax.Array,
    num_landmarks: int | None = None,
) -> Components:
    """The Components of seed ``seed_index`` of a run's ``TrainState`` (leading seed axis S):
    the seed's trained policies and its coverage landmarks drawn with ``key``
    (``from_higl_replay``), only the first ``num_landmarks`` when given (0: the goal alone)."""
    _check_source(trainer, num_landmarks)
    S = num_seeds_of(state)
    if not 0 <= seed_index < S:
        raise ValueError(f"seed index {seed_index} is outside the run's {S} seeds (0..{S - 1})")
    seed_state = jax.tree.map(lambda x: x[seed_index], state.agent)
    components = from_higl_replay(trainer.agent, seed_state, key)
    if num_landmarks is not None:
        components = components.replace(landmark_obs=components.landmark_obs[:num_landmarks])
    return components


def execution_keys(seed: int, num_seeds: int) -> tuple[jax.Array, jax.Array]:
    """Table I's keys of a run's ``num_seeds`` seeds from evaluation key ``seed``: (episode
    starts [S, 2], ``evaluate_trainer``'s: ``split(PRNGKey(seed), S)``; landmark draws [S, 2],
    ``split(fold_in(PRNGKey(seed), LANDMARK_STREAM), S)``, an independent stream)."""
    base = jax.random.PRNGKey(seed)
    episodes = jax.random.split(base, num_seeds)
    landmarks = jax.random.split(jax.random.fold_in(base, LANDMARK_STREAM), num_seeds)
    return episodes, landmarks


def check_goals(trainer: Any, goals: Any) -> np.ndarray:
    """``goals`` as float32 ``[G, 2]``; ValueError on a bad shape, a goal in a wall or outside."""
    goals = np.asarray(goals, np.float32)
    if goals.ndim != 2 or goals.shape[1] != 2 or goals.shape[0] < 1:
        raise ValueError(f"goals must have shape [G, 2] with G >= 1, got {goals.shape}")
    trainer.env.check_goals(goals)
    return goals


def evaluate_tree(
    trainer: Any,
    state: Any,
    goals: Any,
    episodes: int = 20,
    seed: int = 1234,
    config: ExecConfig | None = None,
    num_landmarks: int | None = None,
    program: bt.Program | None = None,
) -> dict:
    """Execute every seed of ``state`` by the Fig. 3 tree (or ``program``, a user-defined tree
    over ``execute.structure_table()``, e.g. ``execute.read_tree``'s) on each goal,
    ``episodes`` per goal.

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
    goals = check_goals(trainer, goals)
    check_tree_agent(trainer.cfg.agent.name)
    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive int, got {episodes!r}")
    _check_source(trainer, num_landmarks)
    episode_keys, landmark_keys = execution_keys(seed, num_seeds_of(state))
    names = ("success", "violations", "steps", "ticks", "stalls")
    return _execute_seeds(
        "tree", trainer, state, goals, episodes, episode_keys, landmark_keys, num_landmarks,
        config, names, program,
    )  # fmt: skip


def _execute_seeds(
    executor, trainer, state, goals, episodes, episode_keys, landmark_keys, num_landmarks,
    config, names, program=None,
) -> dict:  # fmt: skip
    """Every seed s of ``state`` executed by ``executor`` on each goal from ``episode_keys[s]``
    (its Components' landmarks drawn with ``landmark_keys[s]``): ``{name: [G, S, E]}`` + goals.

    A seed's G goals run as one batch of G × E episodes (goal g's episodes start from the same
    ``split(episode_keys[s], E)`` starts as when each goal runs alone)."""
    S, G = len(episode_keys), len(goals)
    out = {n: np.zeros((G, S, episodes), np.float32) for n in names}
    for s in range(S):
        components = seed_components(trainer, state, s, landmark_keys[s], num_landmarks)
        per_episode_goal, keys = goal_batch(goals, episode_keys[s], episodes)
        ex = run(
            executor, components, trainer.env, per_episode_goal, keys, G * episodes, config,
            program=program,
        )  # fmt: skip
        stats = jax.device_get(ex.stats)
        for n in names:
            out[n][:, s] = np.asarray(stats[n]).reshape(G, episodes)
    out["goals"] = goals
    return out


def evaluate_policy(
    trainer: Any,
    state: Any,
    goals: Any,
    episodes: int = 20,
    seed: int = 1234,
    config: ExecConfig | None = None,
) -> dict:
    """``evaluate_tree``'s contract for the policy executor (``run("policy", ...)``: HIGL's
    evaluation over the seed's Components, the episodes of ``ebt_jax.evaluate.evaluate_trainer``
    from the same keys), any HIGL-family run; ``config.shield``: its actions pass the shield.
    Returns ``{"goals", "success"|"violations"|"steps": [G, S, E]}``."""
    goals = check_goals(trainer, goals)
    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive int, got {episodes!r}")
    _check_source(trainer, 0)
    episode_keys, _ = execution_keys(seed, num_seeds_of(state))
    names = ("success", "violations", "steps")
    # no landmarks: the policy executor conditions on the goal alone
    return _execute_seeds(
        "policy", trainer, state, goals, episodes, episode_keys, episode_keys, 0, config, names
    )


def shielded_executor(executor: str, shield: ShieldConfig | None = None):
    """The Table I executor ``(trainer, state, goals, episodes, seed) -> report`` of ``executor``
    ("tree" | "policy") with the safety shield over its moves: the only change to its row."""
    config = ExecConfig(shield=ShieldConfig() if shield is None else shield)
    if executor == "tree":

        def fn(trainer, state, goals, episodes, seed):
            return evaluate_tree(trainer, state, goals, episodes, seed, config=config)
    elif executor == "policy":

        def fn(trainer, state, goals, episodes, seed):
            return evaluate_policy(trainer, state, goals, episodes, seed, config=config)
    else:
        raise ValueError(f"unknown executor {executor!r}; choose tree or policy")
    fn.__qualname__ = f"shielded_executor({executor!r})"
    return fn


def tree_executor(program: bt.Program, shield: bool = False):
    """The Table I executor ``(trainer, state, goals, episodes, seed) -> report`` of a
    user-defined tree (``evaluate_tree`` with ``program``), its moves through the safety
    shield if ``shield``: the row of that tree on the same runs and episode starts as Fig. 3's."""
    config = ExecConfig(shield=ShieldConfig() if shield else None)

    def fn(trainer, state, goals, episodes, seed):
        return evaluate_tree(trainer, state, goals, episodes, seed, config=config, program=program)

    fn.__qualname__ = "tree_executor" + ("(shield)" if shield else "")
    return fn


def explain_trained(
    trainer: Any,
    state: Any,
    goal: Any,
    out_dir: str,
    executor: str = "tree",
    seed_index: int = 0,
    key: int = 0,
    shield: bool = False,
    program: bt.Program | None = None,
) -> dict:
    """Explain one episode of seed ``seed_index`` of a trained run to ``goal`` (x, y):
    ``ebt_jax.explain.explain`` on the seed's Components, into ``out_dir``.

    executor "tree" (higl_safe / ebt runs) or "policy" (any run). ``key``: the episode's start
    and landmarks (split); ``shield``: every move passes the safety shield; ``program``: a
    user-defined tree instead of Fig. 3 (tree executor; ``execute.read_tree``). Returns
    ``{"summary": text, "paths": {name: path}}``. A bad goal, executor or seed index raises
    ``ValueError`` before anything is compiled.
    """
    if executor not in ("tree", "policy"):
        raise ValueError(f"unknown executor {executor!r}; choose tree or policy")
    goal = check_goals(trainer, [goal])[0]
    if executor == "tree":
        check_tree_agent(trainer.cfg.agent.name)
    elif program is not None:
        raise ValueError("a tree is executed by the tree executor, not the policy executor")
    k_landmarks, k_episode = jax.random.split(jax.random.PRNGKey(key))
    components = seed_components(trainer, state, seed_index, k_landmarks)
    config = ExecConfig(shield=ShieldConfig() if shield else None)
    summary = explain.explain(
        components, trainer.env, goal, k_episode, out_dir, executor=executor, config=config,
        program=program,
    )  # fmt: skip
    names = ["records.jsonl", "summary.txt", "stats.json", "episode.png"]
    if executor == "tree":
        names += ["trees.txt", "trees_py_trees.txt"]
    paths = {n: os.path.join(out_dir, n) for n in names if os.path.exists(os.path.join(out_dir, n))}
    return {"summary": summary, "paths": paths}
