"""HIRO off-policy subgoal correction (HIGL ``Manager.off_policy_corrections``).

For each stored high-level transition the subgoal is relabelled with the candidate that best
explains the stored low-level actions under the *current* low-level policy. Candidates (HIGL):
the original subgoal, ``Δag = ag_k - ag_0``, and ``n_candidates`` draws from
``N(Δag, sigma^2)`` with ``sigma = 0.5 * scale = 5`` clipped to ``±scale`` (only the random
draws are clipped). Each candidate is carried along the stored achieved goals as
``sg_t = sg_0 + ag_0 - ag_t`` (HIGL ``multi_subgoal_transition``, identical to iterating
``sg_{t+1} = ag_t + sg_t - ag_{t+1}``), and scored by ``-0.5 * sum_t ||a_t - pi_low(s_t, sg_t)||^2``.
The argmax wins; ties go to the lowest candidate index (the original subgoal first).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from ebt_jax.rl import networks


def relabel_candidates(
    key: jax.Array,
    ag_seq: jax.Array,
    subgoal: jax.Array,
    n_candidates: int = 10,
    sigma: float | jax.Array = 5.0,
    subgoal_scale: float | jax.Array = 10.0,
) -> jax.Array:
    """Candidate subgoals ``[B, 2 + n_candidates, G]``: original, Δag, then clipped Gaussian draws."""
    first, last = ag_seq[:, 0], ag_seq[:, -1]
    diff = last - first
    scale = jnp.asarray(subgoal_scale, jnp.float32)
    noise = jax.random.normal(key, (subgoal.shape[0], n_candidates, subgoal.shape[-1]))
    random_goals = jnp.clip(diff[:, None] + jnp.asarray(sigma) * noise, -scale, scale)
    return jnp.concatenate([subgoal[:, None], diff[:, None], random_goals], axis=1)


def off_policy_correction(
    key: jax.Array,
    low_actor_fn: Callable[[jax.Array, jax.Array], jax.Array],
    obs_seq: jax.Array,
    action_seq: jax.Array,
    ag_seq: jax.Array,
    subgoal: jax.Array,
    n_candidates: int = 10,
    sigma: float | jax.Array = 5.0,
    subgoal_scale: float | jax.Array = 10.0,
    *,
    step_mask: jax.Array | None = None,
    pass_rows: int | None = None,
) -> jax.Array:
    """Relabelled subgoals ``[B, G]`` (HIRO correction as in HIGL).

    Shapes: ``obs_seq [B, k, O]`` (states s_0..s_{k-1}), ``action_seq [B, k, A]``, ``ag_seq
    [B, k + 1, G]`` (ag_0..ag_k), ``subgoal [B, G]``. ``low_actor_fn(obs [N, O], sg [N, G]) -> [N, A]``
    is the current deterministic low-level policy (the caller hides xy etc. as its actor does).
    ``step_mask [B, k] bool`` drops padded steps from the score (HIGL zeroes them).
    ``pass_rows``: the ``B * (n_candidates + 2) * k`` actor rows in passes of at most that many
    (``networks.row_passes``; None: one pass).
    """
    if obs_seq.ndim != 3 or action_seq.ndim != 3 or ag_seq.ndim != 3 or subgoal.ndim != 2:
        raise ValueError(
            "need obs_seq [B, k, O], action_seq [B, k, A], ag_seq [B, k+1, G], subgoal [B, G]; got "
            f"{obs_seq.shape}, {action_seq.shape}, {ag_seq.shape}, {subgoal.shape}"
        )
    b, k, o = obs_seq.shape
    if action_seq.shape[:2] != (b, k) or ag_seq.shape[:2] != (b, k + 1) or subgoal.shape[0] != b:
        raise ValueError(
            f"inconsistent shapes: obs_seq {obs_seq.shape}, action_seq {action_seq.shape}, "
            f"ag_seq {ag_seq.shape} (needs k + 1 = {k + 1} steps), subgoal {subgoal.shape}"
        )
    if not isinstance(n_candidates, int) or n_candidates < 0:
        raise ValueError(f"n_candidates must be a non-negative int, got {n_candidates!r}")
    g = subgoal.shape[-1]
    cands = relabel_candidates(key, ag_seq, subgoal, n_candidates, sigma, subgoal_scale)
    c = cands.shape[1]
    # sg_t = cand + ag_0 - ag_t for t = 0..k-1: [B, C, k, G]
    sg = cands[:, :, None, :] + ag_seq[:, None, :1, :] - ag_seq[:, None, :k, :]
    obs = jnp.broadcast_to(obs_seq[:, None], (b, c, k, o))
    pred = networks.row_passes(
        lambda a: low_actor_fn(*a), (obs.reshape(-1, o), sg.reshape(-1, g)), pass_rows
    )
    pred = pred.reshape(b, c, k, -1)
    sq = jnp.sum((pred - action_seq[:, None]) ** 2, axis=-1)  # [B, C, k]
    if step_mask is not None:
        sq = jnp.where(jnp.asarray(step_mask, bool)[:, None, :], sq, 0.0)
    logprob = -0.5 * jnp.sum(sq, axis=-1)
    best = jnp.argmax(logprob, axis=-1)
    return jnp.take_along_axis(cands, best[:, None, None], axis=1)[:, 0]
