"""Execution cost of the Fig. 3 tree (SPEC §I, issue 12): tree-executed env steps/s over
policy-executed env steps/s, same components, same batch, same env.

    python -m benchmarks.ebt [--batch 2500] [--episode-length 500] [--backends kinematic,mjx]
                             [--hidden 300,300] [--repeats 3] [--results-dir DIR]

The workload is Table I's: `batch` episodes of `episode_length` steps to goal (0, 8), HIGL-sized
networks (300-300) and 20 coverage landmarks. The networks are freshly initialised, not trained
(no checkpoint is needed): their episodes do not reach the goal, so every episode runs its full
length under both executors, the same work per step as a trained agent's failing episode, and
the most steps a batch can take. Landmarks are FPS picks among free-space points with delta
clearance (a stand-in for replay states). Steps/s counts the env steps actually taken; the executors are timed alternately, each at
its fastest of `repeats` runs (the machine may be shared).
Rows: `execution_{tree,policy}_{backend}` env steps/s; ratios `tree_vs_policy_execution_{backend}`
and `tree_vs_policy_execution` (the smallest over the backends run). Writes
benchmarks/results/ebt.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks._common import time_fn, write_results
from ebt_jax.agents import agent_config, ebt
from ebt_jax.agents.ebt import execute
from ebt_jax.agents.higl import make_higl
from ebt_jax.envs import PointMaze
from ebt_jax.train import preset

GOAL = (0.0, 8.0)


def components_for(env: PointMaze, hidden: tuple[int, ...], seed: int = 0) -> ebt.Components:
    """Fresh higl_safe networks of width `hidden` and 20 coverage landmarks in `env`."""
    train_cfg = preset("paper", "higl_safe")
    train_cfg = dataclasses.replace(train_cfg, agent=agent_config("higl_safe", hidden=hidden))
    agent = make_higl(train_cfg, env)
    cfg = agent.config
    k_agent, k_pool, k_fps = jax.random.split(jax.random.PRNGKey(seed), 3)
    state = agent.init(k_agent)
    pool_xy = env.maze.sample_free(k_pool, (cfg.initial_sample,), 0.0)
    pool = jnp.zeros((cfg.initial_sample, env.observation_size)).at[:, :2].set(pool_xy)
    landmarks = ebt.coverage_landmarks(pool, env.keeps_delta, k_fps, cfg.n_landmark_coverage)
    return ebt.from_higl(agent, state, landmarks)


def measure(backend: str, batch: int, episode_length: int, hidden, repeats: int) -> dict:
    """{executor: env steps/s} for one backend: the two executors timed alternately (a busy
    machine slows both alike), each at its fastest of `repeats` runs."""
    env = PointMaze(backend=backend, sensors=True, episode_length=episode_length)
    comp = components_for(env, hidden)
    goal, key = jnp.asarray(GOAL, jnp.float32), jax.random.PRNGKey(1)

    def runner(executor):
        def fn(c, g, k):
            return execute._run_jit(
                c,
                g,
                k,
                executor=executor,
                env=env,
                num_episodes=batch,
                config=ebt.ExecConfig(),
                record=False,
            )

        return fn

    fns = {executor: runner(executor) for executor in ebt.EXECUTORS}
    steps = {
        e: float(np.sum(np.asarray(fn(comp, goal, key).stats["steps"]))) for e, fn in fns.items()
    }
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(repeats):
        for executor, fn in fns.items():
            seconds = time_fn(fn, comp, goal, key, repeats=1, warmup=0)
            best[executor] = min(best[executor], seconds)
    return {e: steps[e] / best[e] for e in fns}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batch", type=int, default=2500)
    p.add_argument("--episode-length", type=int, default=500)
    p.add_argument("--backends", default="kinematic,mjx")
    p.add_argument("--hidden", default="300,300")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--results-dir", default=None)
    args = p.parse_args(argv)
    hidden = tuple(int(h) for h in args.hidden.split(","))
    rows, ratios = [], {}
    for backend in args.backends.split(","):
        sps = measure(backend, args.batch, args.episode_length, hidden, args.repeats)
        for executor, value in sps.items():
            rows.append(
                {
                    "name": f"execution_{executor}_{backend}",
                    "batch": args.batch,
                    "value": value,
                    "unit": "env steps/s",
                }
            )
        ratios[f"tree_vs_policy_execution_{backend}"] = sps["tree"] / sps["policy"]
    ratios["tree_vs_policy_execution"] = min(ratios.values())
    path = write_results("ebt", rows, ratios, results_dir=args.results_dir)
    # The workload beside the SPEC §I keys (rows carry only the batch size).
    payload = json.loads(path.read_text())
    payload["workload"] = {
        "episode_length": args.episode_length,
        "hidden": list(hidden),
        "landmarks": 20,
        "goal": list(GOAL),
        "networks": "freshly initialised (no goal reached: every episode runs its full length)",
        "repeats": args.repeats,
    }
    path.write_text(json.dumps(payload, indent=2) + "\n")
    return ratios


if __name__ == "__main__":
    main()
