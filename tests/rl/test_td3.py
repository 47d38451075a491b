"""TD3 learns a tiny goal-reaching task, and the parts of its update behave as HIGL's."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from ebt_jax.rl import replay, td3

# --- a 2-D point reaching task in pure JAX: obs = position, goal = target, action = velocity step
STEP = 0.2  # position change per unit action
RADIUS = 0.15  # success radius
HORIZON = 20  # steps per episode (the farthest goal needs ~15)
NUM_ENVS = 16
ITERATIONS = 1200  # env steps per env; one TD3 update per iteration after warm-up
WARMUP = 40  # iterations of uniform random actions before learning starts
EXPLORE_SIGMA = 0.3
EVAL_EPISODES = 256
SMALL = td3.TD3Config(hidden=(64, 64), discount=0.9, actor_lr=1e-3)


def _sample_task(key: jax.Array, n: int) -> tuple[jax.Array, jax.Array]:
    start_key, goal_key = jax.random.split(key)
    return (
        jax.random.uniform(start_key, (n, 2), minval=-1.0, maxval=1.0),
        jax.random.uniform(goal_key, (n, 2), minval=-1.0, maxval=1.0),
    )


def _step(pos: jax.Array, goal: jax.Array, action: jax.Array):
    next_pos = jnp.clip(pos + STEP * action, -1.0, 1.0)
    dist = jnp.linalg.norm(next_pos - goal, axis=-1)
    return next_pos, -dist, (dist < RADIUS).astype(jnp.float32)


def evaluate(config: td3.TD3Config, actor_params, key: jax.Array) -> jax.Array:
    """Fraction of random episodes whose deterministic policy reaches the goal."""
    pos, goal = _sample_task(key, EVAL_EPISODES)

    def body(carry, _):
        pos, reached = carry
        next_pos, _, success = _step(pos, goal, td3.act(config, actor_params, pos, goal))
        pos = jnp.where(reached[:, None], pos, next_pos)
        return (pos, jnp.maximum(reached, success > 0)), None

    (_, reached), _ = jax.lax.scan(
        body, (pos, jnp.zeros(EVAL_EPISODES, bool)), None, length=HORIZON
    )
    return jnp.mean(reached)


def train(config: td3.TD3Config, key: jax.Array) -> jax.Array:
    """Pure ``train(key) -> eval success``: NUM_ENVS envs, one update per vectorised step."""
    init_key, task_key, eval_key, loop_key = jax.random.split(key, 4)
    state = td3.init(init_key, config, obs_dim=2, goal_dim=2, action_dim=2)
    pos, goal = _sample_task(task_key, NUM_ENVS)
    example = td3.Transition(
        obs=pos[0],
        goal=goal[0],
        action=pos[0],
        reward=pos[0, 0],
        next_obs=pos[0],
        next_goal=goal[0],
        done=pos[0, 0],
    )
    buffer = replay.init(example, capacity=NUM_ENVS * ITERATIONS)

    def iteration(carry, it):
        state, buffer, pos, goal, t, key = carry
        key, act_key, rand_key, reset_key, sample_key, update_key = jax.random.split(key, 6)
        policy = td3.explore(config, state.actor_params, pos, goal, act_key, EXPLORE_SIGMA)
        uniform = jax.random.uniform(rand_key, pos.shape, minval=-1.0, maxval=1.0)
        action = jnp.where(it < WARMUP, uniform, policy)
        next_pos, reward, done = _step(pos, goal, action)
        buffer = replay.add(buffer, td3.Transition(pos, goal, action, reward, next_pos, goal, done))
        batch = replay.sample(buffer, sample_key, 128)
        new_state, _ = td3.update(config, state, batch, update_key)
        state = jax.tree.map(lambda a, b: jnp.where(it < WARMUP, a, b), state, new_state)
        # reset on success or time-out (a time-out is stored as non-terminal above)
        t = t + 1
        reset = (done > 0) | (t >= HORIZON)
        new_pos, new_goal = _sample_task(reset_key, NUM_ENVS)
        pos = jnp.where(reset[:, None], new_pos, next_pos)
        goal = jnp.where(reset[:, None], new_goal, goal)
        t = jnp.where(reset, 0, t)
        return (state, buffer, pos, goal, t, key), None

    carry = (state, buffer, pos, goal, jnp.zeros(NUM_ENVS, jnp.int32), loop_key)
    (state, *_), _ = jax.lax.scan(iteration, carry, jnp.arange(ITERATIONS))
    return evaluate(config, state.actor_params, eval_key)


def _train_seeds(config: td3.TD3Config) -> np.ndarray:
    keys = jax.random.split(jax.random.key(0), 3)
    return np.asarray(jax.jit(jax.vmap(functools.partial(train, config)))(keys))


def test_td3_reaches_goals_for_three_seeds():
    success = _train_seeds(SMALL)
    assert (success >= 0.9).all(), success


def test_td3_with_frozen_actor_does_not_reach_goals():
    # actor_lr = 0 is TD3 with the actor gradient stopped: the critic learns, the policy cannot.
    success = _train_seeds(
        td3.TD3Config(hidden=SMALL.hidden, discount=SMALL.discount, actor_lr=0.0)
    )
    assert (success < 0.5).all(), success


# --- the update's parts, one behaviour each
OBS, GOAL, ACT, B = 3, 2, 2, 32
TINY = td3.TD3Config(hidden=(16, 16))


def _batch(key: jax.Array, done: float = 0.0) -> td3.Transition:
    k = jax.random.split(key, 6)
    return td3.Transition(
        obs=jax.random.normal(k[0], (B, OBS)),
        goal=jax.random.normal(k[1], (B, GOAL)),
        action=jax.random.uniform(k[2], (B, ACT), minval=-1.0, maxval=1.0),
        reward=jax.random.normal(k[3], (B,)),
        next_obs=jax.random.normal(k[4], (B, OBS)),
        next_goal=jax.random.normal(k[5], (B, GOAL)),
        done=jnp.full((B,), done),
    )


def _changed(a, b) -> bool:
    return any(
        not np.array_equal(x, y)
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
    )


def test_policy_freq_delays_actor_and_targets_but_not_critic():
    config = td3.TD3Config(hidden=(16, 16), policy_freq=2)
    state = td3.init(jax.random.key(0), config, OBS, GOAL, ACT)
    step = jax.jit(lambda s, k: td3.update(config, s, _batch(k), k))
    first, m1 = step(state, jax.random.key(1))
    assert _changed(first.critic_params, state.critic_params)
    assert not _changed(first.actor_params, state.actor_params)
    assert not _changed(first.target_actor_params, state.target_actor_params)
    assert not _changed(first.target_critic_params, state.target_critic_params)
    assert float(m1["actor_updated"]) == 0.0
    second, m2 = step(first, jax.random.key(2))
    assert _changed(second.actor_params, first.actor_params)
    assert _changed(second.target_actor_params, first.target_actor_params)
    assert _changed(second.target_critic_params, first.target_critic_params)
    assert float(m2["actor_updated"]) == 1.0
    assert int(second.step) == 2


def test_higl_default_updates_actor_every_call_and_polyak_averages_targets():
    config = td3.TD3Config(hidden=(16, 16), tau=0.1)
    assert td3.TD3Config().policy_freq == 1  # HIGL: no actor delay at either level
    state = td3.init(jax.random.key(0), config, OBS, GOAL, ACT)
    step = jax.jit(lambda s, b, k: td3.update(config, s, b, k))
    new, metrics = step(state, _batch(jax.random.key(1)), jax.random.key(2))
    assert float(metrics["actor_updated"]) == 1.0
    expected = jax.tree.map(
        lambda p, t: 0.1 * p + 0.9 * t, new.critic_params, state.target_critic_params
    )
    for got, want in zip(
        jax.tree.leaves(new.target_critic_params), jax.tree.leaves(expected), strict=True
    ):
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("huber", [True, False])
def test_critic_target_and_loss_match_clipped_double_q(huber):
    config = td3.TD3Config(hidden=(16, 16), policy_noise=0.0, huber=huber, discount=0.9)
    state = td3.init(jax.random.key(0), config, OBS, GOAL, ACT)
    batch = _batch(jax.random.key(1))
    batch = batch._replace(done=(jnp.arange(B) % 2).astype(jnp.float32))
    _, metrics = td3.update(config, state, batch, jax.random.key(2))
    next_a = td3.act(config, state.target_actor_params, batch.next_obs, batch.next_goal)
    t1, t2 = td3.q_values(
        config, state.target_critic_params, batch.next_obs, batch.next_goal, next_a
    )
    target = batch.reward + 0.9 * (1 - batch.done) * jnp.minimum(t1, t2)
    q1, q2 = td3.q_values(config, state.critic_params, batch.obs, batch.goal, batch.action)

    def loss(q):
        err = q - target
        if huber:  # torch SmoothL1Loss, beta = 1
            return jnp.mean(jnp.where(jnp.abs(err) < 1, 0.5 * err**2, jnp.abs(err) - 0.5))
        return jnp.mean(err**2)

    np.testing.assert_allclose(metrics["target_q_mean"], jnp.mean(target), rtol=1e-5)
    np.testing.assert_allclose(metrics["critic_loss"], loss(q1) + loss(q2), rtol=1e-5)
    np.testing.assert_allclose(metrics["q_mean"], jnp.mean(q1), rtol=1e-5)


def test_target_smoothing_noise_is_clipped_in_absolute_units():
    # With a huge noise std the clipped noise is +-noise_clip; the noisy action is clipped to
    # +-scale. HIGL (noise_scaled=False) therefore smooths the manager by +-0.5, not +-5.
    for noise_scaled, expected_shift in ((False, 0.5), (True, 5.0)):
        config = td3.TD3Config(
            hidden=(16, 16),
            action_scale=10.0,
            policy_noise=1e6,
            noise_clip=0.5,
            noise_scaled=noise_scaled,
            discount=1.0,
        )
        state = td3.init(jax.random.key(0), config, OBS, GOAL, ACT)
        batch = _batch(jax.random.key(1))._replace(reward=jnp.zeros(B))
        _, metrics = td3.update(config, state, batch, jax.random.key(2))
        base = td3.act(config, state.target_actor_params, batch.next_obs, batch.next_goal)
        noise = jax.random.normal(jax.random.key(2), base.shape)
        shifted = jnp.clip(base + expected_shift * jnp.sign(noise), -10.0, 10.0)
        t1, t2 = td3.q_values(
            config, state.target_critic_params, batch.next_obs, batch.next_goal, shifted
        )
        np.testing.assert_allclose(
            metrics["target_q_mean"], jnp.mean(jnp.minimum(t1, t2)), rtol=1e-5
        )


def test_critic_weight_decay_is_coupled_l2_like_torch_adam():
    # torch Adam(weight_decay) steps by -lr * (g + wd p) / |g + wd p| on its first update.
    config = td3.TD3Config(hidden=(16, 16), critic_weight_decay=50.0, critic_lr=1e-3)
    state = td3.init(jax.random.key(0), config, OBS, GOAL, ACT)
    batch = _batch(jax.random.key(1))
    new, _ = td3.update(config, state, batch, jax.random.key(2))
    noise = jnp.clip(0.2 * jax.random.normal(jax.random.key(2), batch.action.shape), -0.5, 0.5)
    next_a = jnp.clip(
        td3.act(config, state.target_actor_params, batch.next_obs, batch.next_goal) + noise, -1, 1
    )
    t1, t2 = td3.q_values(
        config, state.target_critic_params, batch.next_obs, batch.next_goal, next_a
    )
    target = batch.reward + 0.99 * jnp.minimum(t1, t2)

    def loss(params):
        q1, q2 = td3.q_values(config, params, batch.obs, batch.goal, batch.action)
        return jnp.mean(optax.huber_loss(q1, target)) + jnp.mean(optax.huber_loss(q2, target))

    grads = jax.grad(loss)(state.critic_params)
    coupled = jax.tree.map(lambda g, p: g + 50.0 * p, grads, state.critic_params)
    for g, p0, p1 in zip(
        jax.tree.leaves(coupled),
        jax.tree.leaves(state.critic_params),
        jax.tree.leaves(new.critic_params),
        strict=True,
    ):
        np.testing.assert_allclose(p1 - p0, -1e-3 * g / (jnp.abs(g) + 1e-8), atol=1e-6)


def test_actor_extra_loss_is_added_and_shapes_the_policy():
    config = td3.TD3Config(hidden=(16, 16), actor_lr=1e-2)
    batch = _batch(jax.random.key(1))
    seen = {}

    def pull_to_half(actions):
        seen["shape"] = actions.shape
        return 100.0 * jnp.mean((actions - 0.5) ** 2)

    def run(extra):
        state = td3.init(jax.random.key(0), config, OBS, GOAL, ACT)

        def body(state, key):
            return td3.update(config, state, batch, key, actor_extra_loss=extra)

        state, metrics = jax.lax.scan(body, state, jax.random.split(jax.random.key(3), 200))
        return td3.act(config, state.actor_params, batch.obs, batch.goal), metrics

    pulled, metrics = run(pull_to_half)
    free, _ = run(None)
    assert seen["shape"] == (B, ACT)
    assert float(metrics["actor_extra_loss"][0]) > 0.0
    assert float(jnp.max(jnp.abs(pulled - 0.5))) < 0.05
    assert float(jnp.max(jnp.abs(free - 0.5))) > 0.1


def test_act_and_q_values_take_any_leading_dims_and_scale():
    config = td3.TD3Config(hidden=(16, 16), action_scale=10.0)
    state = td3.init(jax.random.key(0), config, OBS, GOAL, ACT)
    obs, goal = jnp.ones((3, 4, OBS)) * 5.0, jnp.ones((3, 4, GOAL))
    action = td3.act(config, state.actor_params, obs, goal)
    assert action.shape == (3, 4, ACT)
    assert float(jnp.max(jnp.abs(action))) <= 10.0
    q1, q2 = td3.q_values(config, state.critic_params, obs, goal, action)
    assert q1.shape == q2.shape == (3, 4)
    single = td3.act(config, state.actor_params, obs[0, 0], goal[0, 0])
    assert single.shape == (ACT,)


def test_masked_obs_dims_hides_the_first_entries_like_higl_no_xy():
    config = td3.TD3Config(hidden=(16, 16), masked_obs_dims=2)
    state = td3.init(jax.random.key(0), config, OBS, GOAL, ACT)
    obs = jax.random.normal(jax.random.key(1), (5, OBS))
    moved = obs.at[:, :2].add(100.0)
    goal = jnp.zeros((5, GOAL))
    np.testing.assert_array_equal(
        td3.act(config, state.actor_params, obs, goal),
        td3.act(config, state.actor_params, moved, goal),
    )
    changed = obs.at[:, 2].add(1.0)
    assert _changed(
        td3.act(config, state.actor_params, obs, goal),
        td3.act(config, state.actor_params, changed, goal),
    )


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(ValueError, match="policy_freq"):
        td3.TD3Config(policy_freq=0)
    with pytest.raises(ValueError, match="hidden"):
        td3.TD3Config(hidden=())
    with pytest.raises(TypeError, match="obs_dim"):
        td3.init(jax.random.key(0), TINY, 2.0, GOAL, ACT)
    with pytest.raises(ValueError, match="masked_obs_dims"):
        td3.init(jax.random.key(0), td3.TD3Config(hidden=(4,), masked_obs_dims=5), OBS, GOAL, ACT)
    state = td3.init(jax.random.key(0), TINY, OBS, GOAL, ACT)
    one = jax.tree.map(lambda x: x[0], _batch(jax.random.key(1)))
    with pytest.raises(ValueError, match="leading"):
        td3.update(TINY, state, one, jax.random.key(2))


def test_torch_adam_matches_optax_coupled_l2_adam():
    params = {"w": jax.random.normal(jax.random.key(0), (4, 3)), "b": jnp.ones(3)}
    ours = td3.torch_adam(1e-2, weight_decay=0.1)
    ref = optax.chain(optax.add_decayed_weights(0.1), optax.adam(1e-2))
    p1 = p2 = params
    s1, s2 = ours.init(params), ref.init(params)
    for i in range(5):
        grads = jax.tree.map(functools.partial(lambda x, f: jnp.sin(x * f), f=i + 1.0), p1)
        u1, s1 = ours.update(grads, s1, p1)
        u2, s2 = ref.update(grads, s2, p2)
        p1, p2 = optax.apply_updates(p1, u1), optax.apply_updates(p2, u2)
    for a, b in zip(jax.tree.leaves(p1), jax.tree.leaves(p2), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)
