"""Learner micro-benchmarks: TD3 update throughput (one seed vs a vmapped seed axis) and the planner.

Section 1 (``td3_rows``): one TD3 step = sample a batch of 128 from an on-device replay buffer
+ ``td3.update`` (HIGL's 300-300 MLPs, low-level sizes: obs 7, goal 2, action 2). ``updates``
steps run under one ``lax.scan`` inside one jit; timed per seed and vmapped over ``seeds`` seeds.
Section 2 (``planner_rows``): ``ebt_jax.hrl.planner.plan`` over 40 landmarks (20 coverage + 20
novelty) and 128 current states / goals, with edge values from the low-level TD3 critic.

    python benchmarks/learners.py                              # defaults (GPU)
    python benchmarks/learners.py --updates 50 --seeds 1 4     # quick CPU run

Writes ``benchmarks/results/learners.json`` (docs/design.md#benchmarks). Ratio ``td3_vmap_speedup``: updates/s
over all vmapped seeds divided by updates/s of one seed (largest seed count);
``td3_paired_vs_separate``: updates/s with ``paired_passes=True`` over separate passes (largest
seed count).
"""

from __future__ import annotations

import dataclasses
import functools
import os
import sys

import jax
import jax.numpy as jnp
import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks._common import row, time_fn, write_results  # noqa: E402
from ebt_jax.rl import replay, td3  # noqa: E402

OBS_DIM, GOAL_DIM, ACTION_DIM = 7, 2, 2  # PointMaze low level: obs 7, relative subgoal 2, action 2
BATCH_SIZE = 128  # HIGL ctrl_batch_size / man_batch_size
BUFFER_SIZE = 20_000  # pre-filled items the batches are sampled from
NUM_LANDMARKS = 40  # HIGL: 20 coverage + 20 novelty landmarks
NUM_GOALS = 128  # one planner query per manager batch element


# --- section 1: TD3 update throughput ----------------------------------------------------------
def _example() -> td3.Transition:
    return td3.Transition(
        obs=jnp.zeros(OBS_DIM),
        goal=jnp.zeros(GOAL_DIM),
        action=jnp.zeros(ACTION_DIM),
        reward=jnp.zeros(()),
        next_obs=jnp.zeros(OBS_DIM),
        next_goal=jnp.zeros(GOAL_DIM),
        done=jnp.zeros(()),
    )


def _setup(config: td3.TD3Config, key: jax.Array) -> tuple[td3.TD3State, replay.ReplayBuffer]:
    """A fresh learner and a full buffer of random transitions for one seed."""
    init_key, data_key = jax.random.split(key)
    k = jax.random.split(data_key, 5)
    items = td3.Transition(
        obs=jax.random.normal(k[0], (BUFFER_SIZE, OBS_DIM)),
        goal=jax.random.normal(k[1], (BUFFER_SIZE, GOAL_DIM)),
        action=jax.random.uniform(k[2], (BUFFER_SIZE, ACTION_DIM), minval=-1.0, maxval=1.0),
        reward=-jax.random.uniform(k[3], (BUFFER_SIZE,)),
        next_obs=jax.random.normal(k[4], (BUFFER_SIZE, OBS_DIM)),
        next_goal=jax.random.normal(k[1], (BUFFER_SIZE, GOAL_DIM)),
        done=jnp.zeros((BUFFER_SIZE,)),
    )
    buffer = replay.add(replay.init(_example(), BUFFER_SIZE), items)
    return td3.init(init_key, config, OBS_DIM, GOAL_DIM, ACTION_DIM), buffer


def _run_updates(
    config: td3.TD3Config,
    updates: int,
    state: td3.TD3State,
    buffer: replay.ReplayBuffer,
    key: jax.Array,
) -> tuple[td3.TD3State, jax.Array]:
    """``updates`` x (sample 128 + TD3 update) under one scan; returns the state and last loss."""

    def body(state, key):
        sample_key, update_key = jax.random.split(key)
        batch = replay.sample(buffer, sample_key, BATCH_SIZE)
        state, metrics = td3.update(config, state, batch, update_key)
        return state, metrics["critic_loss"]

    state, losses = jax.lax.scan(body, state, jax.random.split(key, updates))
    return state, losses[-1]


def td3_rows(seed_counts: list[int], updates: int, repeats: int) -> tuple[list[dict], dict]:
    """Rows ``td3_updates_per_s`` (all seeds together) and ``td3_us_per_update`` per seed count,
    with separate passes, and the same as ``td3_paired_*`` with each online network paired with
    its target (``paired_passes=True``, the GPU's "auto"); same numbers, other kernels."""
    rows, per_s = [], {}
    for prefix, paired in (("td3", False), ("td3_paired", True)):
        # HIGL: 300-300, Huber, coupled L2, policy_freq 1
        config = td3.TD3Config(paired_passes=paired)
        for seeds in seed_counts:
            keys = jax.random.split(jax.random.key(0), seeds)
            run = functools.partial(_run_updates, config, updates)
            if seeds == 1:
                state, buffer = jax.jit(functools.partial(_setup, config))(keys[0])
                fn, args = jax.jit(run), (state, buffer, keys[0])
            else:
                state, buffer = jax.jit(jax.vmap(functools.partial(_setup, config)))(keys)
                fn, args = jax.jit(jax.vmap(run)), (state, buffer, keys)
            seconds = time_fn(fn, *args, repeats=repeats, warmup=1)
            total = seeds * updates / seconds
            per_s[prefix, seeds] = total
            rows.append(row(f"{prefix}_updates_per_s", seeds, total, "updates/s"))
            us = 1e6 * seconds / updates
            rows.append(row(f"{prefix}_us_per_update", seeds, us, "us/step (all seeds)"))
    ratios = {}
    largest = max(seed_counts)
    if 1 in seed_counts and largest > 1:
        ratios["td3_vmap_speedup"] = per_s["td3", largest] / per_s["td3", 1]
    ratios["td3_paired_vs_separate"] = per_s["td3_paired", largest] / per_s["td3", largest]
    return rows, ratios


# --- section 2: planner timing --------------------------------------------------------------
def planner_rows(repeats: int) -> tuple[list[dict], dict]:
    """Rows ``planner_ms`` (soft and hard max-plus) for 40 landmarks + 128 goals."""
    from ebt_jax.hrl import planner  # hrl builds on rl; imported here so section 1 stands alone

    config = td3.TD3Config(discount=0.95, masked_obs_dims=2)  # HIGL controller: no_xy
    state = td3.init(jax.random.key(1), config, OBS_DIM, GOAL_DIM, ACTION_DIM)

    def state_pair_value(st, x: jax.Array, y: jax.Array) -> jax.Array:
        """HIGL ``pairwise_value``: min twin low-level Q of reaching y from x, [P, 2] -> [P]."""
        obs = jnp.concatenate([x, jnp.zeros(x.shape[:-1] + (OBS_DIM - 2,))], axis=-1)
        rel = y - x
        action = td3.act(config, st.actor_params, obs, rel)
        q1, q2 = td3.q_values(config, st.critic_params, obs, rel, action)
        return jnp.minimum(q1, q2)

    pair_value = functools.partial(state_pair_value, state)

    k = jax.random.split(jax.random.key(2), 3)
    landmarks = jax.random.uniform(k[0], (NUM_LANDMARKS, 2), minval=-4.0, maxval=20.0)
    current = jax.random.uniform(k[1], (NUM_GOALS, 2), minval=-4.0, maxval=20.0)
    goals = jax.random.uniform(k[2], (NUM_GOALS, 2), minval=-4.0, maxval=20.0)
    rows = []
    for method in ("soft", "hard"):
        pcfg = planner.PlannerConfig(method=method)
        fn = jax.jit(lambda lm, cur, g, pcfg=pcfg: planner.plan(pair_value, lm, cur, g, pcfg))
        seconds = time_fn(fn, landmarks, current, goals, repeats=repeats, warmup=1)
        rows.append(row(f"planner_{method}_ms", NUM_GOALS, 1e3 * seconds, "ms/plan"))
    # As the trainer runs it: vmapped over a seed axis (here 1 seed, the parameters batched), the
    # pair values in one pass or in passes of at most PlannerConfig.value_pass_rows rows.
    seeded = jax.tree.map(lambda a: a[None], state)

    def seeded_plan(st, lm, cur, g, pcfg):
        return planner.plan(functools.partial(state_pair_value, st), lm, cur, g, pcfg)

    args = (seeded, landmarks[None], current[None], goals[None])
    for label, pass_rows in (("one_pass", None), ("passes_4096", 4096), ("passes_2048", 2048)):
        pcfg = planner.PlannerConfig(value_pass_rows=pass_rows)
        fn = jax.jit(jax.vmap(functools.partial(seeded_plan, pcfg=pcfg)))
        seconds = time_fn(fn, *args, repeats=repeats, warmup=1)
        rows.append(row(f"planner_soft_vmap_{label}_ms", NUM_GOALS, 1e3 * seconds, "ms/plan"))
    return rows, {}


@dataclasses.dataclass(frozen=True)
class LearnersConfig:
    """TD3 update throughput (one seed vs vmapped seeds) and the planner."""

    # seed counts
    seeds: tuple[int, ...] = (1, 16)
    # TD3 updates per timed call
    updates: int = 500
    # timed calls (median)
    repeats: int = 5
    # skip section 2 (the planner)
    no_planner: bool = False
    # where the results file goes (None: benchmarks/results)
    results_dir: str | None = None


def main(argv: list[str] | None = None) -> dict:
    args = tyro.cli(LearnersConfig, args=argv, description=__doc__.splitlines()[0])
    if args.updates < 1 or any(s < 1 for s in args.seeds):
        raise ValueError("--updates and --seeds must be >= 1")
    rows, ratios = td3_rows(sorted(set(args.seeds)), args.updates, args.repeats)
    if not args.no_planner:
        p_rows, p_ratios = planner_rows(args.repeats)
        rows, ratios = rows + p_rows, ratios | p_ratios
    write_results("learners", rows, ratios, results_dir=args.results_dir)
    return {"rows": rows, "ratios": ratios}


if __name__ == "__main__":
    main()
