"""brax-style wrappers for :class:`~ebt_jax.envs.point_maze.PointMaze`: vmap, auto-reset, eval.

Wrappers compose (``AutoReset(Vmap(env))`` is wrong, ``Vmap(AutoReset(env))`` is right:
per-env wrappers go inside the vmap). Episode length and ``done`` live in the env itself
(``steps ≥ episode_length``), so there is no separate episode wrapper.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from ebt_jax.envs.point_maze import State


class Wrapper:
    """Forwards everything to the wrapped env (brax.envs.Wrapper's shape)."""

    def __init__(self, env: Any):
        self.env = env

    def reset(self, rng: jax.Array, *args, **kwargs) -> State:
        return self.env.reset(rng, *args, **kwargs)

    def step(self, state: State, action: jax.Array) -> State:
        return self.env.step(state, action)

    @property
    def unwrapped(self) -> Any:
        return self.env.unwrapped

    def __getattr__(self, name: str) -> Any:
        if name == "env":
            raise AttributeError(name)
        return getattr(self.env, name)


class VmapWrapper(Wrapper):
    """Batches reset/step: reset(keys [B, 2]) and step(states [B], actions [B, 2])."""

    def reset(self, rng: jax.Array, goal: jax.Array | None = None) -> State:
        if goal is None:
            return jax.vmap(self.env.reset)(rng)
        return jax.vmap(self.env.reset)(rng, goal)

    def step(self, state: State, action: jax.Array) -> State:
        return jax.vmap(self.env.step)(state, action)


class AutoResetWrapper(Wrapper):
    """After a step that ends an episode, start a new one (new start jitter and new goal).

    Unlike brax's wrapper (which restores the first state, i.e. the same goal), training
    episodes need a fresh goal, so a key carried in ``info["reset_rng"]`` drives a real reset.
    ``info["final_obs"]`` holds the observation the step produced before any reset (the
    transition's next observation), ``info["final_goal"]`` its goal; ``done``, ``reward`` and
    ``metrics`` stay those of the finished step.
    """

    def reset(self, rng: jax.Array, goal: jax.Array | None = None) -> State:
        rng, k_env = jax.random.split(rng)
        state = self.env.reset(k_env, goal)
        info = dict(state.info, reset_rng=rng, final_obs=state.obs, final_goal=state.info["goal"])
        return state.replace(info=info)

    def step(self, state: State, action: jax.Array) -> State:
        nstate = self.env.step(state, action)
        rng, k_env = jax.random.split(nstate.info["reset_rng"])
        fresh = self.env.reset(k_env)
        done = nstate.done > 0

        def pick(new, old):
            return jnp.where(done, new, old)  # done is per-env (scalar): broadcasts

        info = dict(nstate.info, reset_rng=rng)
        fresh_info = dict(fresh.info, reset_rng=rng)
        fresh_info.update(final_obs=nstate.obs, final_goal=nstate.info["goal"])
        info.update(final_obs=nstate.obs, final_goal=nstate.info["goal"])
        merged_ps = jax.tree.map(pick, fresh.pipeline_state, nstate.pipeline_state)
        merged_obs = pick(fresh.obs, nstate.obs)
        merged_info = jax.tree.map(pick, fresh_info, info)
        return nstate.replace(pipeline_state=merged_ps, obs=merged_obs, info=merged_info)


class EvalWrapper(Wrapper):
    """Evaluation episodes: ``done`` also on success; after ``done`` the state is frozen.

    A frozen step returns the same state with reward 0 and zero violations, so sums over a
    fixed-length scan give per-episode totals; ``info["steps"]`` stays at the step that ended
    the episode (timesteps to goal on success).
    """

    def step(self, state: State, action: jax.Array) -> State:
        nstate = self.env.step(state, action)
        nstate = nstate.replace(done=jnp.maximum(nstate.done, nstate.metrics["success"]))
        was_done = state.done > 0
        frozen = state.replace(
            reward=jnp.zeros_like(state.reward),
            metrics=dict(state.metrics, **{"safety/violations": jnp.zeros_like(state.reward)}),
        )
        return jax.tree.map(lambda f, n: jnp.where(was_done, f, n), frozen, nstate)
