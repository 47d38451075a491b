"""Functional TD3 (Fujimoto et al. 2018) for goal-conditioned actors and twin critics.

Pure functions over an immutable :class:`TD3State`; everything is jit-, vmap- and scan-able.
Defaults follow HIGL's controller/manager (``higl/higl.py``), whose TD3 differs from the
original paper in a few places, kept on purpose (see the ``TD3Config`` comments):

* no actor delay: both HIGL levels update the actor and the Polyak targets on every critic
  update (``policy_freq = 1``; the original TD3 uses 2);
* Huber (``SmoothL1Loss``, beta 1, batch mean) critic loss, summed over the two heads;
* coupled L2 on the critics (torch ``Adam(weight_decay=1e-4)`` adds ``wd * param`` to the
  gradient before the Adam moments, i.e. ``optax.add_decayed_weights`` *before* ``adam``;
  it is not AdamW), applied to every critic parameter including biases, as torch does
  (:func:`torch_adam`, written out so that vmapped seeds stay bit-identical on CPU);
* target smoothing noise ``N(0, 0.2)`` clipped to ``±0.5`` in *absolute* action units at both
  levels (not multiplied by the manager's scale 10), then the noisy target action is clipped
  to ``±scale``;
* no clipping of the target Q; actor loss ``-mean(Q1(s, g, pi(s, g)))`` uses the critic after
  this step's critic update; actor and critic see ``concat(obs, goal)`` (+ action).

Networks are initialised like torch's ``nn.Linear`` (kernel and bias ``U(±1/sqrt(fan_in))``), as
in HIGL; flax's lecun-normal init saturates the tanh actors at the start.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import optax
from jax.flatten_util import ravel_pytree

from ebt_jax.rl.networks import (
    Actor,
    TwinCritic,
    check_paired,
    resolve_paired,
    stack_twin,
    twin_q,
)

Array = jax.Array
Params = dict


@dataclasses.dataclass(frozen=True)
class TD3Config:
    """TD3 hyper-parameters (HIGL values unless stated)."""

    hidden: tuple[int, ...] = (300, 300)  # MLP widths of actor and both critics (HIGL 300-300)
    actor_lr: float = 1e-4  # Adam learning rate of the actor (HIGL 1e-4, both levels)
    critic_lr: float = 1e-3  # Adam learning rate of the critics (HIGL 1e-3, both levels)
    critic_weight_decay: float = 1e-4  # coupled L2 on critics, torch Adam weight_decay (HIGL 1e-4)
    discount: float = 0.99  # gamma (HIGL: 0.99 manager, 0.95 controller)
    tau: float = 0.005  # Polyak rate of the target networks (HIGL 0.005, both levels)
    policy_noise: float = 0.2  # std of target smoothing noise, absolute action units (HIGL 0.2)
    noise_clip: float = 0.5  # clip of the smoothing noise, absolute action units (HIGL 0.5)
    noise_scaled: bool = False  # True: noise std/clip multiplied by action_scale (HIGL False)
    policy_freq: int = 1  # actor + target update every n-th critic update (HIGL 1; TD3 paper 2)
    huber: bool = True  # critic loss: Huber / SmoothL1 with delta 1 (HIGL); False = MSE
    action_scale: float = 1.0  # actor output = action_scale * tanh(.) (HIGL low 1.0, high 10.0)
    reward_scale: float = 1.0  # multiplies batch.reward in the target (HIGL scales at storage: 1.0)
    masked_obs_dims: int = (
        0  # zero the first n obs entries for actor/critic (HIGL no_xy: low 2, high 0)
    )
    torch_init: bool = True  # torch nn.Linear init U(±1/sqrt(fan_in)) (HIGL); False: flax lecun
    # actor with target actor, critics with target critics, each pair as one batched pass: True,
    # False or "auto" (on GPU / TPU, off on CPU); performance only (networks.resolve_paired)
    paired_passes: bool | str = "auto"

    def __post_init__(self) -> None:
        if not self.hidden or any(int(w) <= 0 for w in self.hidden):
            raise ValueError(f"hidden must be non-empty positive widths, got {self.hidden}")
        if self.policy_freq < 1:
            raise ValueError(f"policy_freq must be >= 1, got {self.policy_freq}")
        if not 0.0 <= self.tau <= 1.0:
            raise ValueError(f"tau must be in [0, 1], got {self.tau}")
        if not 0.0 <= self.discount <= 1.0:
            raise ValueError(f"discount must be in [0, 1], got {self.discount}")
        if self.action_scale <= 0:
            raise ValueError(f"action_scale must be > 0, got {self.action_scale}")
        if self.policy_noise < 0 or self.noise_clip < 0:
            raise ValueError("policy_noise and noise_clip must be >= 0")
        if self.masked_obs_dims < 0:
            raise ValueError(f"masked_obs_dims must be >= 0, got {self.masked_obs_dims}")
        check_paired(self.paired_passes)


class Transition(NamedTuple):
    """One transition; batches carry a leading ``[B]`` on every field."""

    obs: Array  # [O]
    goal: Array  # [G] goal (or subgoal) the actor was conditioned on
    action: Array  # [A]
    reward: Array  # []
    next_obs: Array  # [O]
    next_goal: Array  # [G] goal for the bootstrap (HIGL low level: transitioned subgoal)
    done: Array  # [] float, 1 = terminal (no bootstrap)

    @classmethod
    def zeros(cls, obs_dim: int, goal_dim: int, action_dim: int) -> Transition:
        """An all-zero transition (no batch axis): the example item of a replay buffer."""
        z = jnp.zeros((), jnp.float32)
        o, g = jnp.zeros((obs_dim,), jnp.float32), jnp.zeros((goal_dim,), jnp.float32)
        a = jnp.zeros((action_dim,), jnp.float32)
        return cls(obs=o, goal=g, action=a, reward=z, next_obs=o, next_goal=g, done=z)


@flax.struct.dataclass
class TD3State:
    """Parameters, targets and optimizer states of one TD3 learner."""

    actor_params: Params
    critic_params: Params  # both heads stacked on a leading [2] (networks.stack_twin)
    target_actor_params: Params
    target_critic_params: Params
    actor_opt_state: optax.OptState  # Adam state over the flat (ravel_pytree) actor parameters
    critic_opt_state: optax.OptState  # Adam state over the flat critic parameters
    step: Array  # int32 [] number of update() calls so far


def torch_adam(
    lr: float, weight_decay: float = 0.0, b1: float = 0.9, b2: float = 0.999, eps: float = 1e-8
) -> optax.GradientTransformation:
    """torch ``Adam(lr, betas, eps, weight_decay)`` as an optax transformation.

    ``g += weight_decay * p`` (coupled L2, not AdamW), then Adam with bias correction:
    ``-lr * (m / (1 - b1^t)) / (sqrt(v / (1 - b2^t)) + eps)``. Same maths as
    ``optax.chain(optax.add_decayed_weights(wd), optax.adam(lr))``, but the bias corrections are
    applied as explicit reciprocal scalars: XLA rewrites optax's divisions by broadcast scalars
    differently with and without a vmapped seed axis, which breaks bit-identical seed sweeps.
    State: ``optax.ScaleByAdamState(count, mu, nu)``.
    """

    def init_fn(params: Params) -> optax.ScaleByAdamState:
        zeros = jax.tree.map(jnp.zeros_like, params)
        return optax.ScaleByAdamState(count=jnp.zeros((), jnp.int32), mu=zeros, nu=zeros)

    def update_fn(
        grads: Params, state: optax.ScaleByAdamState, params: Params | None = None
    ) -> tuple[Params, optax.ScaleByAdamState]:
        if weight_decay:
            if params is None:
                raise ValueError("torch_adam with weight_decay needs params")
            grads = jax.tree.map(lambda g, p: g + weight_decay * p, grads, params)
        mu = jax.tree.map(lambda m, g: b1 * m + (1.0 - b1) * g, state.mu, grads)
        nu = jax.tree.map(lambda v, g: b2 * v + (1.0 - b2) * g * g, state.nu, grads)
        count = state.count + 1
        # both corrections in one element-wise pass (one kernel, not two)
        inv_bc1, inv_bc2 = 1.0 / (1.0 - jnp.array([b1, b2], jnp.float32) ** count)
        updates = jax.tree.map(
            lambda m, v: -lr * (m * inv_bc1) / (jnp.sqrt(v * inv_bc2) + eps), mu, nu
        )
        return updates, optax.ScaleByAdamState(count=count, mu=mu, nu=nu)

    return optax.GradientTransformation(init_fn, update_fn)


def actor_optimizer(config: TD3Config) -> optax.GradientTransformation:
    """Adam on the actor (torch defaults: betas 0.9/0.999, eps 1e-8; HIGL no weight decay)."""
    return torch_adam(config.actor_lr)


def critic_optimizer(config: TD3Config) -> optax.GradientTransformation:
    """torch ``Adam(lr, weight_decay)``: L2 added to the gradient before the Adam moments."""
    return torch_adam(config.critic_lr, config.critic_weight_decay)


def _action_dim(actor_params: Params, config: TD3Config) -> int:
    last = actor_params["params"]["MLP_0"][f"Dense_{len(config.hidden)}"]["kernel"]
    return int(last.shape[-1])


def _actor(config: TD3Config, action_dim: int) -> Actor:
    return Actor(
        hidden=tuple(config.hidden),
        action_dim=action_dim,
        scale=config.action_scale,
        torch_init=config.torch_init,
    )


def _critic(config: TD3Config) -> TwinCritic:
    return TwinCritic(hidden=tuple(config.hidden), torch_init=config.torch_init)


def _mask_obs(config: TD3Config, obs: Array) -> Array:
    if config.masked_obs_dims == 0:
        return obs
    keep = jnp.arange(obs.shape[-1]) >= config.masked_obs_dims
    return jnp.where(keep, obs, jnp.zeros_like(obs))


def init(key: Array, config: TD3Config, obs_dim: int, goal_dim: int, action_dim: int) -> TD3State:
    """Fresh actor, twin critics, identical targets and optimizer states; ``step = 0``."""
    for name, value in (("obs_dim", obs_dim), ("goal_dim", goal_dim), ("action_dim", action_dim)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise TypeError(f"{name} must be a non-negative int, got {value!r}")
    if action_dim == 0 or obs_dim + goal_dim == 0:
        raise ValueError("need action_dim > 0 and obs_dim + goal_dim > 0")
    if config.masked_obs_dims > obs_dim:
        raise ValueError(f"masked_obs_dims={config.masked_obs_dims} exceeds obs_dim={obs_dim}")
    actor_key, critic_key = jax.random.split(key)
    obs = jnp.zeros((1, obs_dim), jnp.float32)
    goal = jnp.zeros((1, goal_dim), jnp.float32)
    action = jnp.zeros((1, action_dim), jnp.float32)
    actor_params = _actor(config, action_dim).init(actor_key, obs, goal)
    # Initialised as two separate heads (the same numbers as before), evaluated stacked.
    critic_params = stack_twin(_critic(config).init(critic_key, obs, goal, action))
    return TD3State(
        actor_params=actor_params,
        critic_params=critic_params,
        target_actor_params=actor_params,
        target_critic_params=critic_params,
        actor_opt_state=actor_optimizer(config).init(ravel_pytree(actor_params)[0]),
        critic_opt_state=critic_optimizer(config).init(ravel_pytree(critic_params)[0]),
        step=jnp.zeros((), jnp.int32),
    )


def act(config: TD3Config, actor_params: Params, obs: Array, goal: Array) -> Array:
    """Deterministic action ``scale * tanh(.)``: obs [..., O], goal [..., G] -> [..., A]."""
    actor = _actor(config, _action_dim(actor_params, config))
    return actor.apply(actor_params, _mask_obs(config, obs), goal)


def explore(
    config: TD3Config, actor_params: Params, obs: Array, goal: Array, key: Array, sigma: float
) -> Array:
    """Behaviour action: ``act`` + N(0, sigma) (absolute units), clipped to ``±action_scale``.

    HIGL uses Gaussian exploration with sigma 1 at both levels. Shapes as :func:`act`.
    """
    action = act(config, actor_params, obs, goal)
    noise = sigma * jax.random.normal(key, action.shape, action.dtype)
    return jnp.clip(action + noise, -config.action_scale, config.action_scale)


def q_values(
    config: TD3Config, critic_params: Params, obs: Array, goal: Array, action: Array
) -> tuple[Array, Array]:
    """Twin Q values: obs [..., O], goal [..., G], action [..., A] -> (q1 [...], q2 [...]).

    Both heads run as one batched network (:func:`networks.twin_q` on the stacked parameters).
    """
    x = jnp.concatenate([_mask_obs(config, obs), goal, action], axis=-1)
    q = twin_q(critic_params, x)
    return q[0], q[1]


def _critic_loss_fn(config: TD3Config, pred: Array, target: Array) -> Array:
    if config.huber:
        return jnp.mean(optax.huber_loss(pred, target, delta=1.0))
    return jnp.mean(jnp.square(pred - target))


@flax.struct.dataclass
class FlatTD3State:
    """A :class:`TD3State` with every parameter set as one flat vector (``ravel_pytree``).

    The form a learner carries through a scan of updates (:func:`update_flat`): Adam, weight
    decay and Polyak are single elementwise passes over the vectors, and the networks read their
    layers as slices of them, so nothing is re-flattened or re-assembled between updates.
    :func:`flatten` / :func:`unflatten` convert; the values are the same numbers.
    """

    actor: Array  # [Pa] actor parameters
    critic: Array  # [Pc] both critic heads (stacked) parameters
    target_actor: Array  # [Pa]
    target_critic: Array  # [Pc]
    actor_opt_state: optax.OptState
    critic_opt_state: optax.OptState
    step: Array  # int32 []
    # flat vector -> parameter pytree of the actor / the critics (static)
    unravel_actor: Callable = flax.struct.field(pytree_node=False)
    unravel_critic: Callable = flax.struct.field(pytree_node=False)


def flatten(state: TD3State) -> FlatTD3State:
    """``state`` with its parameters as flat vectors (see :class:`FlatTD3State`)."""
    actor, unravel_actor = ravel_pytree(state.actor_params)
    critic, unravel_critic = ravel_pytree(state.critic_params)
    return FlatTD3State(
        actor=actor,
        critic=critic,
        target_actor=ravel_pytree(state.target_actor_params)[0],
        target_critic=ravel_pytree(state.target_critic_params)[0],
        actor_opt_state=state.actor_opt_state,
        critic_opt_state=state.critic_opt_state,
        step=state.step,
        unravel_actor=unravel_actor,
        unravel_critic=unravel_critic,
    )


def unflatten(flat: FlatTD3State) -> TD3State:
    """Inverse of :func:`flatten`."""
    return TD3State(
        actor_params=flat.unravel_actor(flat.actor),
        critic_params=flat.unravel_critic(flat.critic),
        target_actor_params=flat.unravel_actor(flat.target_actor),
        target_critic_params=flat.unravel_critic(flat.target_critic),
        actor_opt_state=flat.actor_opt_state,
        critic_opt_state=flat.critic_opt_state,
        step=flat.step,
    )


def update(
    config: TD3Config,
    state: TD3State,
    batch: Transition,
    key: Array,
    actor_extra_loss: Callable[[Array], Array] | None = None,
) -> tuple[TD3State, dict[str, Array]]:
    """One TD3 step on ``batch`` (every field with leading [B]): :func:`update_flat` on the
    flattened state. A scan of many updates should carry the :class:`FlatTD3State` instead."""
    flat, metrics = update_flat(config, flatten(state), batch, key, actor_extra_loss)
    return unflatten(flat), metrics


def update_flat(
    config: TD3Config,
    state: FlatTD3State,
    batch: Transition,
    key: Array,
    actor_extra_loss: Callable[[Array], Array] | None = None,
) -> tuple[FlatTD3State, dict[str, Array]]:
    """One TD3 step on ``batch`` (every field with leading [B]), on flat parameter vectors.

    The critic is updated on every call; the actor (loss ``-mean Q1 + actor_extra_loss``) and
    the Polyak targets on every ``policy_freq``-th call (``lax.cond``; with the HIGL default
    ``policy_freq = 1`` unconditionally). ``actor_extra_loss(actions [B, A]) -> []`` receives
    the current actor's actions on ``(batch.obs, batch.goal)`` (HIGL's landmark loss closure).

    With ``config.paired_passes`` resolved to True (on GPU under "auto") the actor and the target
    actor run as one batched pass, and the critics and the target critics as another (the
    target halves under ``stop_gradient``); the numbers are those of the separate passes.

    Metrics (scalars): ``critic_loss``, ``actor_loss`` (0 on steps without actor update),
    ``actor_extra_loss``, ``actor_updated`` (0/1), ``q_mean`` (Q1 on the batch before the
    update), ``target_q_mean``.
    """
    if batch.action.ndim != 2 or batch.obs.ndim != 2 or batch.goal.ndim != 2:
        raise ValueError(
            "batch must carry a leading [B]: obs [B,O], goal [B,G], action [B,A]; got "
            f"{batch.obs.shape}, {batch.goal.shape}, {batch.action.shape}"
        )
    if batch.reward.shape != batch.action.shape[:1] or batch.done.shape != batch.action.shape[:1]:
        raise ValueError(
            f"reward and done must be [B], got {batch.reward.shape}, {batch.done.shape}"
        )
    action_dim = batch.action.shape[-1]
    actor_net = _actor(config, action_dim)
    scale = config.action_scale
    noise_unit = scale if config.noise_scaled else 1.0

    def pi(actor_flat: Array, obs: Array, goal: Array) -> Array:
        return actor_net.apply(state.unravel_actor(actor_flat), _mask_obs(config, obs), goal)

    def q(critic_flat: Array, obs: Array, goal: Array, action: Array) -> tuple[Array, Array]:
        return q_values(config, state.unravel_critic(critic_flat), obs, goal, action)

    # Paired (networks.resolve_paired): each online network and its target as one batched pass,
    # the target half under stop_gradient; the same numbers as the separate passes.
    paired = resolve_paired(config.paired_passes)

    def pair(online: Array, frozen: Array) -> Array:
        return jnp.stack([online, frozen])

    # --- critic: clipped double-Q target with target policy smoothing
    noise = config.policy_noise * noise_unit * jax.random.normal(key, batch.action.shape)
    noise = jnp.clip(noise, -config.noise_clip * noise_unit, config.noise_clip * noise_unit)
    if paired:
        # pi(obs) for the actor loss and the target pi'(next_obs) in one pass, over the two
        # parameter trees stacked leaf by leaf; the actor's gradient later runs back through it
        # (pi_vjp) and is materialised as a tree before it is raveled: fused into the ravel's
        # concatenation, XLA's GPU code computed the output layer's bias gradient serially
        # per element (benchmarks/README.md, "profile_chunk.py")
        target_tree = state.unravel_actor(jax.lax.stop_gradient(state.target_actor))

        def pi_pair(actor_tree: Any) -> Array:
            params = jax.tree.map(pair, actor_tree, target_tree)
            obs = pair(_mask_obs(config, batch.obs), _mask_obs(config, batch.next_obs))
            return jax.vmap(actor_net.apply)(params, obs, pair(batch.goal, batch.next_goal))

        pi_both, pi_tree_vjp = jax.vjp(pi_pair, state.unravel_actor(state.actor))

        def pi_vjp(cotangent: Array) -> tuple[Array]:
            (grads,) = pi_tree_vjp(cotangent)
            return (ravel_pytree(jax.lax.optimization_barrier(grads))[0],)

        next_action = pi_both[1]
    else:
        next_action = pi(state.target_actor, batch.next_obs, batch.next_goal)
    next_action = jnp.clip(next_action + noise, -scale, scale)

    def bootstrap(tq1: Array, tq2: Array) -> Array:
        target = config.reward_scale * batch.reward + (
            1.0 - batch.done
        ) * config.discount * jnp.minimum(tq1, tq2)
        return jax.lax.stop_gradient(target)

    def critic_loss(critic_flat: Array) -> tuple[Array, tuple[Array, Array]]:
        if paired:  # the critics on the batch and the target critics on the bootstrap, one pass
            q1s, q2s = jax.vmap(q)(
                pair(critic_flat, jax.lax.stop_gradient(state.target_critic)),
                pair(batch.obs, batch.next_obs),
                pair(batch.goal, batch.next_goal),
                pair(batch.action, next_action),
            )
            (q1, q2), target = (q1s[0], q2s[0]), bootstrap(q1s[1], q2s[1])
        else:
            target = bootstrap(
                *q(state.target_critic, batch.next_obs, batch.next_goal, next_action)
            )
            q1, q2 = q(critic_flat, batch.obs, batch.goal, batch.action)
        loss = _critic_loss_fn(config, q1, target) + _critic_loss_fn(config, q2, target)
        return loss, (q1, target)

    (c_loss, (q1, target)), c_grads = jax.value_and_grad(critic_loss, has_aux=True)(state.critic)
    c_updates, critic_opt_state = critic_optimizer(config).update(
        c_grads, state.critic_opt_state, state.critic
    )
    critic = optax.apply_updates(state.critic, c_updates)

    # --- actor and targets (delayed)
    def loss_of_actions(actions: Array) -> tuple[Array, Array]:
        q_pi, _ = q(critic, batch.obs, batch.goal, actions)
        extra = jnp.zeros((), q_pi.dtype) if actor_extra_loss is None else actor_extra_loss(actions)
        return -jnp.mean(q_pi) + extra, extra

    def actor_step(_: None) -> tuple[Array, optax.OptState, Array, Array, Array, Array]:
        if paired:  # d loss / d actions, then back through the paired pass (target half zero)
            (a_loss, extra), d_actions = jax.value_and_grad(loss_of_actions, has_aux=True)(
                pi_both[0]
            )
            (a_grads,) = pi_vjp(pair(d_actions, jnp.zeros_like(d_actions)))
        else:
            (a_loss, extra), a_grads = jax.value_and_grad(
                lambda a: loss_of_actions(pi(a, batch.obs, batch.goal)), has_aux=True
            )(state.actor)
        a_updates, a_opt = actor_optimizer(config).update(
            a_grads, state.actor_opt_state, state.actor
        )
        actor = optax.apply_updates(state.actor, a_updates)
        # targets tau * online + (1 - tau) * target
        return (
            actor,
            a_opt,
            optax.incremental_update(actor, state.target_actor, step_size=config.tau),
            optax.incremental_update(critic, state.target_critic, step_size=config.tau),
            a_loss,
            extra,
        )

    def no_actor_step(_: None) -> tuple[Array, optax.OptState, Array, Array, Array, Array]:
        zero = jnp.zeros((), c_loss.dtype)
        return (
            state.actor,
            state.actor_opt_state,
            state.target_actor,
            state.target_critic,
            zero,
            zero,
        )

    if config.policy_freq == 1:
        updated = jnp.ones((), jnp.bool_)
        outs = actor_step(None)
    else:
        updated = (state.step + 1) % config.policy_freq == 0
        outs = jax.lax.cond(updated, actor_step, no_actor_step, None)
    actor, actor_opt_state, target_actor, target_critic, a_loss, extra = outs

    new_state = state.replace(
        actor=actor, critic=critic, target_actor=target_actor, target_critic=target_critic,
        actor_opt_state=actor_opt_state, critic_opt_state=critic_opt_state, step=state.step + 1,
    )  # fmt: skip
    metrics = {
        "critic_loss": c_loss,
        "actor_loss": a_loss,
        "actor_extra_loss": extra,
        "actor_updated": updated.astype(c_loss.dtype),
        "q_mean": jnp.mean(q1),
        "target_q_mean": jnp.mean(target),
    }
    return new_state, metrics
