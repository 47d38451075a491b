"""The safety shield's one-step property on a backend: violations after raw and shielded steps.

Random states near the walls (three quarters within one move of the margin) with random
headings and actions (and, on MJX, HIGL's initial velocity noise), one step each: how many raw
steps would violate, how many shielded steps do. On the kinematic twin the shield guarantees
zero (``ebt_jax.agents.ebt.shield``); on MJX it checks the very step the env will take, but a
state whose zero-forward step is itself unsafe (velocity, contact pushes) has no safe candidate.
Writes ``experiments/results/shield_<backend>.json``.

    python experiments/shield_mjx.py --backend mjx --states 256
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from typing import Literal

import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@dataclasses.dataclass(frozen=True)
class Config:
    """One shielded step from many random states."""

    # physics backend
    backend: Literal["mjx", "kinematic"] = "mjx"
    # random states
    states: int = 256
    # shield margin (None: the env's eps)
    margin: float | None = None
    # random key
    seed: int = 0
    # output directory
    out_dir: str = "experiments/results"


def measure(cfg: Config) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from ebt_jax.agents.ebt.shield import Shield, ShieldConfig
    from ebt_jax.envs import PointMaze

    if cfg.states < 1:
        raise ValueError(f"states must be >= 1, got {cfg.states}")
    env = PointMaze(backend=cfg.backend, sensors=True)
    shield = Shield(env, ShieldConfig(margin=cfg.margin))
    m = shield.margin
    k_xy, k_th, k_a, k_v = jax.random.split(jax.random.PRNGKey(cfg.seed), 4)
    n = cfg.states
    pool = np.asarray(env.maze.sample_free(k_xy, (20 * n,), m))
    near = pool[np.asarray(env.clearance(jnp.asarray(pool))) < m + 0.2]
    xy = jnp.asarray(np.concatenate([near[: 3 * n // 4], pool[: n - 3 * n // 4]]))
    theta = jax.random.uniform(k_th, (n,), minval=-np.pi, maxval=np.pi)
    qvel = 0.1 * jax.random.normal(k_v, (n, 3)) if cfg.backend == "mjx" else jnp.zeros((n, 3))
    qpos = jnp.concatenate([xy, theta[:, None]], axis=1)
    states = jax.vmap(lambda q, v: env.reset_to(q, jnp.zeros(2), qvel=v))(qpos, qvel)
    actions = jax.random.uniform(k_a, (n, 2), minval=-1.0, maxval=1.0)

    @jax.jit
    def one(states, actions):
        iv = jax.vmap(shield)(states, actions)
        raw = jax.vmap(env.step)(states, actions)
        safe = jax.vmap(env.step)(states, iv.action)
        zero = jax.vmap(env.step)(states, actions.at[:, 0].set(0.0))
        return (
            iv,
            raw.metrics["safety/violations"],
            safe.metrics["safety/violations"],
            (zero.metrics["safety/violations"]),
        )

    t0 = time.perf_counter()
    iv, raw_v, safe_v, zero_v = jax.device_get(one(states, actions))
    wall = time.perf_counter() - t0
    out = {
        "backend": cfg.backend,
        "walls": env.walls,
        "states": n,
        "margin": m,
        "eps": float(env.config.eps),
        "raw_violations": int(np.sum(raw_v)),
        "shielded_violations": int(np.sum(safe_v)),
        "interventions": int(np.sum(iv.scale < 1)),
        # states whose zero-forward step already violates: no candidate of the shield is safe
        "zero_forward_violations": int(np.sum(zero_v)),
        "shielded_violations_with_a_safe_zero_forward_step": int(np.sum(safe_v * (1 - zero_v))),
        "wall_s": wall,
    }
    os.makedirs(cfg.out_dir, exist_ok=True)
    path = os.path.join(cfg.out_dir, f"shield_{cfg.backend}.json")
    with open(path, "w") as f:
        json.dump(out, f, indent=1)
    print(json.dumps(out, indent=1))
    print(f"wrote {path}")
    return out


if __name__ == "__main__":
    measure(tyro.cli(Config, description=__doc__))
