"""The agent interface every agent implements (docs/design.md#agents); the trainer, evaluation and explanations
are written against it, never against one agent.

Shapes: ``N`` parallel environments of one seed (training) or ``E`` evaluation episodes, ``O``
observation size, ``A`` action size, ``T`` steps of one episode. An agent is a plain Python
object built once from the run config (it carries its converted TD3 / planner / RND / adjacency
configs); its state is one pytree (parameters, optimizer states, replay buffers), vmapped over
seeds by the trainer.
"""

from __future__ import annotations

from typing import Any, Protocol

import jax
from flax import struct

# The learned state of an agent: any pytree (e.g. HIGLState), carried and checkpointed as is.
AgentState = Any
# What an agent carries from step to step within an episode (e.g. HIGL's current subgoal).
ActorState = Any


@struct.dataclass
class Episode:
    """One lockstep training episode of ``N`` environments, time-major: every leaf ``[T, N, ...]``."""

    # observation the action was taken at [T, N, O]
    obs: jax.Array
    # executed (exploration) action [T, N, A]
    action: jax.Array
    # environment reward of the step [T, N]
    reward: jax.Array
    # observation after the step [T, N, O]
    next_obs: jax.Array
    # 1.0 when the step is a safety violation (env.violation of the state after it) [T, N]
    violation: jax.Array
    # goal the episode is conditioned on [T, N, G]
    goal: jax.Array
    # the agent's per-step record from ``train_action`` (e.g. HIGL's subgoal [T, N, 2])
    extras: Any


class Agent(Protocol):
    """What the trainer needs of an agent. All methods are pure and jit/vmap-able per seed."""

    def init(self, key: jax.Array) -> AgentState:
        """Fresh state of one seed (parameters, optimizers, empty replay buffers)."""
        ...

    def init_actor(self, state: AgentState, obs: jax.Array) -> ActorState:
        """Acting carry at the start of an episode; ``obs [N, O]``."""
        ...

    def episode_keys(self, key: jax.Array, num_steps: int) -> Any:
        """Per-step randomness of one training episode: a pytree with leading ``[num_steps]``."""
        ...

    def train_action(
        self,
        state: AgentState,
        actor: ActorState,
        obs: jax.Array,
        goal: jax.Array,
        t: jax.Array,
        key: Any,
    ) -> tuple[jax.Array, ActorState, Any]:
        """Training (exploration) action at step ``t`` (int32 [], unbatched) of the episode.

        ``obs [N, O]``, ``goal [N, G]``, ``key`` one step of ``episode_keys``. Returns
        ``(action [N, A], actor, extras)``; ``extras`` is stored in :class:`Episode`.
        """
        ...

    def execution_action(
        self, state: AgentState, actor: ActorState, obs: jax.Array, goal: jax.Array, t: jax.Array
    ) -> tuple[jax.Array, ActorState, dict[str, jax.Array]]:
        """Deterministic execution action (evaluation). Returns ``(action [E, A], actor, info)``;
        ``info`` holds per-step records for trajectories (e.g. ``subgoal`` [E, 2] absolute)."""
        ...

    def learn(
        self, state: AgentState, episode: Episode, key: jax.Array, global_step: jax.Array
    ) -> tuple[AgentState, dict[str, jax.Array]]:
        """Episode-end updates: store the episode, then every update of the agent's schedule.

        ``global_step`` (int32 [], unbatched): env steps per seed after this episode. Returns
        the new state and scalar metrics (``"train/..."``, ``"low/..."``, ...).
        """
        ...

    def count_nonfinite(self, state: AgentState) -> jax.Array:
        """Number of NaN/inf parameter entries (float32 []), for the host's non-finite check."""
        ...
