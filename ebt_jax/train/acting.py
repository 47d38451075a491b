"""The two unrolls every agent is driven by, written once against the agent interface (docs/design.md#agents),
on brax's own wrappers (the env is a ``brax.envs.Env``, docs/design.md#envs).

- :func:`training_unroll`: one lockstep training episode of ``N`` environments with the agent's
  exploration actions -> :class:`~ebt_jax.agents.types.Episode` (time-major records).
- :func:`evaluation_unroll`: ``E`` deterministic episodes on one goal, ending on success
  (HIGL ``evaluate_policy``; brax's ``EvalWrapper`` counts while an episode is active).

Both take an optional safety ``Shield`` (:mod:`ebt_jax.agents.ebt.shield`, a run's
``agent.shield``): every env step then takes the shield's action instead of the agent's, and
the training records hold the action taken. Without one the unrolls are what they were.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from brax.envs.base import Wrapper
from brax.envs.wrappers.training import EpisodeWrapper, EvalWrapper, VmapWrapper

from ebt_jax.agents.ebt.shield import Shield
from ebt_jax.agents.types import Agent, AgentState, Episode
from ebt_jax.envs import GoalEnv


class GoalWrapper(Wrapper):
    """Episodes towards one given goal ``[2]`` (brax's wrappers reset with a key only)."""

    def __init__(self, env: GoalEnv, goal: jax.Array):
        super().__init__(env)
        self.goal = goal

    def reset(self, rng: jax.Array):
        return self.env.reset(rng, self.goal)


class ObsMask(Wrapper):
    """``env`` whose observations are multiplied by ``mask [O]`` (1 keeps a dimension, 0 zeroes
    it): runs of the joint program (:mod:`ebt_jax.train.joint`) that observe fewer dimensions
    than the program's env see theirs, the rest zero. ``evaluation``: ``env``'s
    :func:`evaluation_env`, when built already (outside a trace, so that its arrays are not
    created while a program is traced)."""

    def __init__(self, env: GoalEnv, mask: jax.Array, evaluation: GoalEnv | None = None):
        super().__init__(env)
        self.mask = mask
        self.evaluation = evaluation

    def reset(self, rng: jax.Array, goal: jax.Array | None = None):
        state = self.env.reset(rng, goal)
        return state.replace(obs=state.obs * self.mask)

    def step(self, state, action: jax.Array):
        state = self.env.step(state, action)
        return state.replace(obs=state.obs * self.mask)


def scan_records(step: Callable, carry: Any, xs: Any, lead: int) -> tuple[Any, Any]:
    """``jax.lax.scan(step, carry, xs)`` whose per-step float32 records travel as one row
    ``[*lead_shape, K]`` (their concatenation) and are split back after the loop: one buffer
    write per step instead of one per record. The records come back unchanged (other dtypes
    are scanned as they are). ``lead``: the leading axes every record shares (the envs)."""
    layout: dict[str, Any] = {}

    def body(c, x):
        c, records = step(c, x)
        leaves, treedef = jax.tree.flatten(records)
        packed = {i for i, leaf in enumerate(leaves) if leaf.dtype == jnp.float32}
        layout.update(treedef=treedef, packed=packed, shapes=[leaf.shape for leaf in leaves])
        heads = {leaves[i].shape[:lead] for i in packed if leaves[i].ndim >= lead}
        if len(heads) > 1 or any(leaves[i].ndim < lead for i in packed):
            shapes = [leaves[i].shape for i in sorted(packed)]
            raise ValueError(f"float32 records must share their first {lead} axes, got {shapes}")
        parts = [leaves[i].reshape(*leaves[i].shape[:lead], -1) for i in sorted(packed)]
        row = _join_bits(parts) if parts else None
        return c, (row, [leaf for i, leaf in enumerate(leaves) if i not in packed])

    carry, (rows, others) = jax.lax.scan(body, carry, xs)
    others = iter(others)
    leaves, offset = [], 0
    for i, shape in enumerate(layout["shapes"]):
        if i in layout["packed"]:
            size = math.prod(shape[lead:])
            leaves.append(rows[..., offset : offset + size].reshape(rows.shape[0], *shape))
            offset += size
        else:
            leaves.append(next(others))
    return carry, jax.tree.unflatten(layout["treedef"], leaves)


def _join_bits(parts: list[jax.Array]) -> jax.Array:
    """``concatenate(parts, -1)`` of float32 arrays as zero-padded bit patterns OR-ed together:
    element-wise, so XLA fuses the row with its producers and its buffer write (a concatenate
    of many operands stays a kernel of its own, with each operand materialised)."""
    total = sum(p.shape[-1] for p in parts)
    row, offset = None, 0
    for p in parts:
        pad = [(0, 0)] * (p.ndim - 1) + [(offset, total - offset - p.shape[-1])]
        bits = jnp.pad(jax.lax.bitcast_convert_type(p, jnp.uint32), pad)
        row = bits if row is None else row | bits
        offset += p.shape[-1]
    return jax.lax.bitcast_convert_type(row, jnp.float32)


def evaluation_env(env: GoalEnv) -> GoalEnv:
    """The env of evaluation episodes: ``env``'s class and config, episodes end on success (an
    :class:`ObsMask` keeps its mask)."""
    if isinstance(env, ObsMask):
        inner = env.evaluation if env.evaluation is not None else evaluation_env(env.env)
        return ObsMask(inner, env.mask)
    return type(env).from_config(dataclasses.replace(env.config, terminate_on_success=True))


def shielded(shield: Shield | None, env_state: Any, action: jax.Array) -> jax.Array:
    """``action [N, 2]`` for the batched ``env_state`` after ``shield`` (None: unchanged)."""
    if shield is None:
        return action
    return jax.vmap(shield)(env_state, action).action


def training_unroll(
    agent: Agent,
    env: GoalEnv,
    state: AgentState,
    key: jax.Array,
    num_envs: int,
    shield: Shield | None = None,
) -> Episode:
    """One training episode of ``num_envs`` lockstep envs (``T = env.episode_length`` steps);
    ``shield``: a safety shield over ``env`` every action passes (None: off)."""
    T = env.episode_length
    venv = VmapWrapper(env)
    k_reset, k_steps = jax.random.split(key)
    env_state = venv.reset(jax.random.split(k_reset, num_envs))
    actor = agent.init_actor(state, env_state.obs)

    def step(carry, inp):
        env_state, actor = carry
        t, keys = inp
        obs, goal = env_state.obs, env_state.info["goal"]
        action, actor, extras = agent.train_action(state, actor, obs, goal, t, keys)
        action = shielded(shield, env_state, action)
        nxt = venv.step(env_state, action)
        rec = Episode(
            obs=obs,
            action=action,
            reward=nxt.reward,
            next_obs=nxt.obs,
            violation=env.violation(nxt),
            goal=goal,
            extras=extras,
        )
        return (nxt, actor), rec

    steps = (jnp.arange(T), agent.episode_keys(k_steps, T))
    _, episode = scan_records(step, (env_state, actor), steps, lead=1)
    return episode


def evaluation_unroll(
    agent: Agent,
    env: GoalEnv,
    state: AgentState,
    key: jax.Array,
    goal: jax.Array,
    num_episodes: int,
    shield: Shield | None = None,
) -> tuple[dict[str, jax.Array], dict[str, jax.Array]]:
    """``E = num_episodes`` deterministic episodes towards ``goal [2]`` in ``env`` (an
    :func:`evaluation_env`: episodes end on success); ``shield``: a safety shield over ``env``
    every action passes (None: off).

    Returns ``(episodes, traj)``: per episode ``success [E]`` (0/1), ``violations [E]`` (steps
    that were safety violations, up to the episode's end), ``steps [E]`` (steps to the goal, or
    the episode length); trajectories ``xy [E, T+1, 2]``, ``active [E, T]`` (1 until the
    episode ended) and the agent's per-step ``info`` (e.g. ``subgoal [E, T, 2]``).
    """
    if not env.config.terminate_on_success:
        raise ValueError("evaluation episodes end on success: use evaluation_env(env)")
    T = env.episode_length
    goal = jnp.asarray(goal, jnp.float32)
    venv = EvalWrapper(EpisodeWrapper(VmapWrapper(GoalWrapper(env, goal)), T, action_repeat=1))
    env_state = venv.reset(jax.random.split(key, num_episodes))
    actor = agent.init_actor(state, env_state.obs)

    def step(carry, t):
        env_state, actor = carry
        obs = env_state.obs
        action, actor, info = agent.execution_action(state, actor, obs, env_state.info["goal"], t)
        active = env_state.info["eval_metrics"].active_episodes
        # the shield steps the unwrapped env from this state (the wrappers' info rides along)
        action = shielded(shield, env_state, action)
        nxt = venv.step(env_state, action)
        rec = dict(xy=env.achieved_goal(nxt.obs), active=active, **info)
        return (nxt, actor), rec

    (final, _), rec = scan_records(step, (env_state, actor), jnp.arange(T), lead=1)
    counts = final.info["eval_metrics"]
    episodes = dict(
        success=counts.episode_metrics["success"],
        violations=counts.episode_metrics["safety/violations"],
        steps=counts.episode_steps.astype(jnp.float32),
    )
    traj = {n: jnp.swapaxes(v, 0, 1) for n, v in rec.items()}
    start = env.achieved_goal(env_state.obs)[:, None]
    traj["xy"] = jnp.concatenate([start, traj["xy"]], 1)  # [E, T+1, GOAL_DIM]
    return episodes, traj
