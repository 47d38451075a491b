"""Rewards, subgoal transition and the HIGL landmark loss against hand-computed values."""

import jax
import jax.numpy as jnp
import numpy as np

from ebt_jax.hrl.losses import (
    high_level_reward,
    landmark_loss,
    low_level_reward,
    pseudo_landmark,
    subgoal_transition,
)


def test_subgoal_transition_keeps_the_absolute_target_fixed():
    ag = jnp.asarray([[1.0, 2.0]])
    sg = jnp.asarray([[3.0, -1.0]])
    nxt = jnp.asarray([[1.5, 1.0]])
    new = subgoal_transition(ag, sg, nxt)
    np.testing.assert_allclose(np.asarray(nxt + new), np.asarray(ag + sg))


def test_low_level_reward_distance_and_safety_penalty():
    ag = jnp.asarray([[0.0, 0.0], [0.0, 0.0]])
    sg = jnp.asarray([[3.0, 4.0], [3.0, 4.0]])
    nxt = jnp.zeros((2, 2))
    violation = jnp.asarray([1.0, 0.0])  # the env's verdict: the first step violates
    np.testing.assert_allclose(np.asarray(low_level_reward(ag, sg, nxt, violation)), [-5.0, -5.0])
    np.testing.assert_allclose(
        np.asarray(low_level_reward(ag, sg, nxt, violation, safe=True)), [-15.0, -5.0]
    )


def test_high_level_reward_scale_penalty_and_mask():
    r = -jnp.arange(10.0)[None].repeat(2, 0)  # sum -45
    unsafe = jnp.asarray([True, False])
    np.testing.assert_allclose(np.asarray(high_level_reward(r, unsafe)), [-4.5, -4.5], rtol=1e-6)
    np.testing.assert_allclose(
        np.asarray(high_level_reward(r, unsafe, safe=True)), [-14.5, -4.5], rtol=1e-6
    )
    mask = jnp.arange(10)[None] < 3  # sum of first 3 = -3
    np.testing.assert_allclose(
        np.asarray(high_level_reward(r, unsafe, step_mask=mask)), [-0.3, -0.3], rtol=1e-5
    )


def test_pseudo_landmark_steps_delta_towards_landmark():
    ag = jnp.asarray([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [0.0, 0.0]])
    lm = jnp.asarray([[3.0, 4.0], [1.0, 1.0], [jnp.inf, jnp.inf], [0.0, 0.1]])
    p = np.asarray(pseudo_landmark(ag, lm, 0.5))
    np.testing.assert_allclose(p[0], [0.3, 0.4], rtol=1e-6)
    np.testing.assert_allclose(p[1], [1.0, 1.0])  # zero direction
    np.testing.assert_allclose(p[2], [2.0, 2.0])  # planner not ready (inf landmark)
    np.testing.assert_allclose(p[3], [0.0, 0.5], rtol=1e-6)  # overshoots a close landmark, as HIGL
    q = np.asarray(
        pseudo_landmark(ag, lm, 0.5, landmark_valid=jnp.asarray([False, True, True, True]))
    )
    np.testing.assert_allclose(q[0], [0.0, 0.0])


def test_landmark_loss_matches_formula_and_has_finite_gradients():
    rng = np.random.default_rng(0)
    proj = jnp.asarray(rng.normal(size=(2, 8)), jnp.float32)

    def phi(x):
        return jnp.tanh(x @ proj)

    ag = jnp.asarray(rng.uniform(-2, 10, (16, 2)), jnp.float32)
    sg = jnp.asarray(rng.uniform(-10, 10, (16, 2)), jnp.float32)
    lm = jnp.asarray(rng.uniform(-2, 10, (16, 2)), jnp.float32)
    got = landmark_loss(phi, ag, sg, lm)
    a, s, l_ = map(np.asarray, (ag, sg, lm))
    u = (l_ - a) / np.linalg.norm(l_ - a, axis=-1, keepdims=True)
    pl = a + 0.5 * u
    d = np.linalg.norm(
        np.tanh(pl @ np.asarray(proj)) - np.tanh((a + s) @ np.asarray(proj)) + 1e-6, axis=-1
    )
    want = 20.0 * np.mean(np.maximum(d - 1.1, 0.0))
    np.testing.assert_allclose(float(got), want, rtol=1e-5)
    assert want > 0
    # Gradient w.r.t. the subgoal exists, is finite, and moving along it lowers the loss.
    g = jax.grad(lambda s_: landmark_loss(phi, ag, s_, lm))(sg)
    assert np.all(np.isfinite(np.asarray(g)))
    assert float(landmark_loss(phi, ag, sg - 0.05 * g, lm)) < float(got)
    # Subgoal exactly at the pseudo landmark: zero loss, finite gradient.
    sg0 = pseudo_landmark(ag, lm) - ag
    assert float(landmark_loss(phi, ag, sg0, lm)) == 0.0
    g0 = jax.grad(lambda s_: landmark_loss(phi, ag, s_, lm))(sg0)
    assert np.all(np.isfinite(np.asarray(g0)))
