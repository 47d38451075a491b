"""The higl agent learns: on an open room with a near goal, eval success rises far above a random policy's.

Same code path as the paper runs (kinematic twin, small nets, a few more manager updates per
transition so that it fits a CPU test budget). A broken learner (e.g. a manager that ignores the
goal, or a low level that never learns to follow subgoals) stays near the random policy's rate.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ebt_jax.envs import PointMaze
from ebt_jax.train import HostConfig, Trainer, preset

OPEN_ROOM = ("11111", "1r001", "10001", "10001", "11111")
GOAL = (4.0, 4.0)
T = 100


def random_policy_success(env, episodes=64, seed=0):
    def episode(key):
        k_reset, k_act = jax.random.split(key)
        s = env.reset(k_reset, goal=jnp.asarray(GOAL))

        def step(carry, kk):
            s, hit = carry
            s = env.step(s, jax.random.uniform(kk, (2,), minval=-1.0, maxval=1.0))
            return (s, jnp.maximum(hit, s.metrics["success"])), None

        (_, hit), _ = jax.lax.scan(step, (s, jnp.float32(0)), jax.random.split(k_act, T))
        return hit

    return float(
        jnp.mean(jax.jit(jax.vmap(episode))(jax.random.split(jax.random.PRNGKey(seed), episodes)))
    )


def test_higl_learns_open_room_goal(tmp_path):
    cfg = preset(
        "tiny",
        "higl",
        # seeds 0, 1 and 2 reach 1.0 by 4k, 6k and 6k steps and stay there to 36k (measured
        # 2026-12-18); with the actors frozen (lr 0) the success stays near the random rate
        total_steps=16_000,
        eval_every_steps=2_000,
        eval_episodes=10,
        num_envs=4,
        low_updates_per_step=0.5,
        high_updates_per_subgoal=4.0,
        rnd_updates_per_step=0.05,
    )
    cfg = dataclasses.replace(
        cfg,
        env=dataclasses.replace(cfg.env, layout=OPEN_ROOM, episode_length=T, eval_goal=GOAL),
        agent=dataclasses.replace(
            cfg.agent,
            hidden=(64, 64),
            batch_size=64,
            actor_lr=3e-4,
            critic_lr=3e-3,
            planner_start_step=6_000,
            adj_every_steps=4_000,
            initial_sample=200,
            low_buffer_size=40_000,
            high_buffer_size=4_000,
            n_landmark_novelty=0,
        ),
    )
    env = PointMaze.from_config(cfg.env)
    host = HostConfig(out_dir=str(tmp_path), checkpoint=False)
    _, history = Trainer(cfg, host, env=env, log=lambda s: None).fit()
    success = np.array([np.mean(h["eval/success"]) for h in history])
    baseline = random_policy_success(env)
    assert success[0] <= 0.3, f"the untrained agent already succeeds: {success}"
    assert baseline <= 0.3, baseline
    assert success[-3:].max() >= 0.8, (
        f"eval success never rose: {success.round(2)} (random policy {baseline:.2f})"
    )
    assert success[-3:].mean() >= baseline + 0.4, (success.round(2), baseline)
