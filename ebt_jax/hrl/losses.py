"""Hierarchy rewards and the HIGL landmark loss (docs/design.md#learners, paper eqs. for r^low and r^sg).

* ``low_level_reward``: HIGL ``controller_reward`` (dense, relative subgoal, scale 1):
  ``-||ag + sg - ag'||``; HIGL Safe adds ``-C_low`` on a step the environment calls a violation.
* ``high_level_reward``: HIGL ``manager_transition['reward'] += man_rew_scale * r_env`` summed over
  the k steps (scale 0.1); HIGL Safe adds ``-C_sg`` when the environment calls the subgoal
  unsafe. The paper writes ``-r_sg,sum - C_sg`` without saying whether C_sg is scaled; the
  penalty is added unscaled here (``scale_penalty=True`` scales it too).
* ``landmark_loss``: HIGL ``Manager.actor_loss`` (``ld_loss``): the pseudo-landmark
  ``l~ = ag + delta * (l - ag) / ||l - ag||`` and ``coef * mean(max(0, ||phi(l~) - phi(ag + sg)|| - margin))``
  with ``margin = (margin_pos + margin_neg) / 2 = 1.1`` and torch ``pairwise_distance``'s 1e-6.
  When no landmark is available (HIGL's planner not started: landmark = inf) the pseudo
  landmark is ``ag`` itself, so the loss becomes HRAC's adjacency loss; ``landmark_valid`` says so.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp


def subgoal_transition(ag: jax.Array, sg: jax.Array, next_ag: jax.Array) -> jax.Array:
    """Relative subgoal carried to the next step: ``sg' = ag + sg - ag'`` (shapes ``[..., G]``)."""
    return ag + sg - next_ag


def low_level_reward(
    ag: jax.Array,
    subgoal: jax.Array,
    next_ag: jax.Array,
    violation: jax.Array,
    C_low: float = 10.0,
    safe: bool = False,
) -> jax.Array:
    """Low-level reward ``[...]``: ``-||ag + sg - ag'||`` minus ``C_low`` if ``safe`` and the step is a violation.

    ``ag, subgoal, next_ag [..., G]``; ``violation [...]`` (0/1 or bool) is the environment's
    verdict on the state after the step (``env.violation``; only read when ``safe``).
    """
    r = -jnp.linalg.norm(ag + subgoal - next_ag, axis=-1)
    if safe:
        r = r - C_low * jnp.asarray(violation).astype(r.dtype)
    return r


def high_level_reward(
    env_rewards: jax.Array,
    subgoal_unsafe: jax.Array,
    C_sg: float = 10.0,
    scale: float = 0.1,
    safe: bool = False,
    *,
    step_mask: jax.Array | None = None,
    scale_penalty: bool = False,
) -> jax.Array:
    """High-level reward ``[...]``: ``scale * sum_k r_env`` minus ``C_sg`` if ``safe`` and the subgoal is unsafe.

    ``env_rewards [..., k]``; ``subgoal_unsafe [...]`` (bool or 0/1) is the environment's verdict
    on the (absolute) subgoal chosen at the start of the interval (``env.subgoal_unsafe``);
    ``step_mask [..., k]`` drops steps after an episode end.
    """
    r_env = env_rewards if step_mask is None else jnp.where(step_mask, env_rewards, 0.0)
    r = scale * jnp.sum(r_env, axis=-1)
    if safe:
        pen = C_sg * jnp.asarray(subgoal_unsafe).astype(r.dtype)
        r = r - (scale * pen if scale_penalty else pen)
    return r


def pseudo_landmark(
    ag: jax.Array,
    landmark: jax.Array,
    delta: float = 0.5,
    landmark_valid: jax.Array | None = None,
) -> jax.Array:
    """HIGL ``get_pseudo_landmark``: ``ag + delta * unit(landmark - ag)``, ``[B, G] -> [B, G]``.

    A zero direction (landmark == ag) stays at ``ag`` (torch ``F.normalize`` eps 1e-12); invalid
    or non-finite landmarks give ``ag``.
    """
    direction = landmark - ag
    norm = jnp.linalg.norm(direction, axis=-1, keepdims=True)
    unit = direction / jnp.maximum(norm, 1e-12)
    ok = jnp.all(jnp.isfinite(landmark), axis=-1)
    if landmark_valid is not None:
        ok = ok & jnp.asarray(landmark_valid, bool)
    unit = jnp.where(ok[..., None] & jnp.isfinite(unit), unit, 0.0)
    return ag + delta * unit


def landmark_loss(
    embed_fn: Callable[[jax.Array], jax.Array],
    ag: jax.Array,
    subgoal: jax.Array,
    landmark: jax.Array,
    delta: float = 0.5,
    margin: float = 1.1,
    coef: float = 20.0,
    *,
    landmark_valid: jax.Array | None = None,
) -> jax.Array:
    """HIGL landmark loss (scalar): ``coef * mean_B max(0, ||phi(l~) - phi(ag + sg)|| - margin)``.

    ``embed_fn`` is phi (``[B, G] -> [B, E]``, the adjacency net with frozen params);
    ``ag, subgoal, landmark [B, G]``; gradients flow through ``subgoal`` only. Already includes
    ``coef`` (HIGL's ``landmark_loss_coeff = 20``).
    """
    if ag.shape != subgoal.shape or ag.shape != landmark.shape:
        raise ValueError(
            f"ag, subgoal, landmark must share a shape, got {ag.shape}, {subgoal.shape}, {landmark.shape}"
        )
    target = jax.lax.stop_gradient(pseudo_landmark(ag, landmark, delta, landmark_valid))
    e_l = embed_fn(target)
    e_s = embed_fn(ag + subgoal)
    dist = jnp.linalg.norm(e_l - e_s + 1e-6, axis=-1)
    return coef * jnp.mean(jnp.maximum(dist - margin, 0.0))
