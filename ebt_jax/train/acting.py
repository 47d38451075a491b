"""The two unrolls every agent is driven by, written once against the agent interface (SPEC §E).

- :func:`training_unroll`: one lockstep training episode of ``N`` environments with the agent's
  exploration actions -> :class:`~ebt_jax.agents.types.Episode` (time-major records).
- :func:`evaluation_unroll`: ``E`` deterministic episodes on one goal, ending on success
  (HIGL ``evaluate_policy``) -> per-episode records and trajectories.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ebt_jax.agents.types import Agent, AgentState, Episode
from ebt_jax.envs import EvalWrapper, PointMaze, VmapWrapper


def training_unroll(
    agent: Agent, env: PointMaze, state: AgentState, key: jax.Array, num_envs: int
) -> Episode:
    """One training episode of ``num_envs`` lockstep envs (``T = env.episode_length`` steps)."""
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
        nxt = venv.step(env_state, action)
        rec = Episode(
            obs=obs,
            action=action,
            reward=nxt.reward,
            next_obs=nxt.obs,
            violation=nxt.metrics["safety/violations"],
            goal=goal,
            extras=extras,
        )
        return (nxt, actor), rec

    steps = (jnp.arange(T), agent.episode_keys(k_steps, T))
    _, episode = jax.lax.scan(step, (env_state, actor), steps)
    return episode


def evaluation_unroll(
    agent: Agent,
    env: PointMaze,
    state: AgentState,
    key: jax.Array,
    goal: jax.Array,
    num_episodes: int,
) -> tuple[dict[str, jax.Array], dict[str, jax.Array]]:
    """``E = num_episodes`` deterministic episodes towards ``goal [2]``; an episode ends on success.

    Returns ``(episodes, traj)``: per episode ``success [E]`` (0/1), ``violations [E]`` (steps
    that were safety violations, up to the episode's end), ``steps [E]`` (steps to the goal, or
    the episode length); trajectories ``xy [E, T+1, 2]``, ``active [E, T]`` (1 until the
    episode ended) and the agent's per-step ``info`` (e.g. ``subgoal [E, T, 2]``).
    """
    T = env.episode_length
    venv = VmapWrapper(EvalWrapper(env))
    goals = jnp.broadcast_to(jnp.asarray(goal, jnp.float32), (num_episodes, 2))
    env_state = venv.reset(jax.random.split(key, num_episodes), goals)
    actor = agent.init_actor(state, env_state.obs)

    def step(carry, t):
        env_state, actor = carry
        obs = env_state.obs
        action, actor, info = agent.execution_action(state, actor, obs, env_state.info["goal"], t)
        nxt = venv.step(env_state, action)
        rec = dict(
            xy=nxt.obs[:, :2],
            active=1.0 - env_state.done,
            violation=nxt.metrics["safety/violations"],
            **info,
        )
        return (nxt, actor), rec

    (final, _), rec = jax.lax.scan(step, (env_state, actor), jnp.arange(T))
    episodes = dict(
        success=final.metrics["success"],
        violations=rec.pop("violation").sum(0),
        steps=final.info["steps"].astype(jnp.float32),
    )
    traj = {n: jnp.swapaxes(v, 0, 1) for n, v in rec.items()}
    traj["xy"] = jnp.concatenate([env_state.obs[:, None, :2], traj["xy"]], 1)
    return episodes, traj
