"""`Shield`: a safety decorator over the move, with a guarantee on the kinematic twin.

The paper lowers violations with penalties and leaves a component with guarantees to future
work. Here the step rule is the env's own `step` and clearance the env's own `clearance`, so a
decorator over the move can check a candidate action before it is taken: `Shield` wraps a move
function `(env_state, action) -> action'` and replaces the low-level action by the one nearest
to it, in the family that keeps the turn `a1` and scales the forward command `a0` by `s` in
[0, 1], whose next state is safe:

    safe(s) = clearance(next xy) >= margin  and  env.violation(next) == 0,
    next = env.step(state, (s * a0, a1))          (the env's exact step: heading θ + rot_scale·a1,
                                                   target xy + move_scale·s·a0·(cos, sin), the
                                                   centre put back when it would enter a wall)

`s` is the largest safe value of a grid `0, 1/G, ..., 1` refined by bisection towards the next
unsafe grid point (every value chosen was checked; `s = 1` when the action is safe as it is,
and then the action is returned unchanged, bit for bit).

Guarantee (kinematic twin, `walls="higl"`, margin >= the env's eps): if the current centre's
clearance is >= margin, the shielded step's next clearance is >= margin, so the step is no
safety violation. Proof: `s = 0` keeps the centre where it is (the twin has no velocity, and a
zero forward command leaves xy unchanged), so `safe(0)` holds and a safe `s` always exists; the
chosen one was checked with the env's own step and clearance. By induction an episode that
starts with clearance >= margin (the maze's start: clearance 1.9) has zero violations.
Assumptions: the env's step is deterministic given (state, action) (true of the twin and of
MJX) and the executor steps the env with exactly the returned action. On MJX the check is
exact too (it simulates the very step), but `s = 0` need not be safe: the point keeps its
velocity and contacts push the body, so when no candidate is safe the shield takes `s = 0` (the
least motion) and a violation can still happen; they are measured, not excluded.

Batched and compiled like every leaf: `G + 1 + refine` env steps per shielded step, vmapped, no
host round-trip.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct


@dataclasses.dataclass(frozen=True)
class ShieldConfig:
    """Settings of the safety shield."""

    # required clearance of the next position; None: the env's eps (the violation threshold)
    margin: float | None = None
    # candidate scales of the forward command: 0, 1/grid, ..., 1
    grid: int = 8
    # bisection steps between the largest safe grid scale and the next one
    refine: int = 6

    def __post_init__(self):
        if self.margin is not None and not self.margin >= 0:
            raise ValueError(f"margin must be >= 0, got {self.margin}")
        if self.grid < 1:
            raise ValueError(f"grid must be >= 1, got {self.grid}")
        if self.refine < 0:
            raise ValueError(f"refine must be >= 0, got {self.refine}")

    def margin_for(self, env: Any) -> float:
        """The margin in `env` (at least its eps: below it a step is a violation)."""
        eps = float(env.config.eps)
        margin = eps if self.margin is None else float(self.margin)
        if margin < eps:
            raise ValueError(f"shield margin {margin} is below the env's violation eps {eps}")
        return margin


@struct.dataclass
class Intervention:
    """What the shield did to one action: raw [2] the action asked for, action [2] the one
    taken, scale [] of the forward command (1: unchanged), clearance [] of the next position."""

    raw: jax.Array
    action: jax.Array
    scale: jax.Array
    clearance: jax.Array

    @property
    def intervened(self) -> jax.Array:
        return self.scale < 1.0


class Shield:
    """The safety decorator (module doc) for `env`: `Shield(env, config)(state, action)`
    returns an `Intervention` for one episode's env state and action [2] (vmap for a batch)."""

    def __init__(self, env: Any, config: ShieldConfig | None = None):
        self.env = env
        self.config = ShieldConfig() if config is None else config
        self.margin = self.config.margin_for(env)

    def __hash__(self):
        return hash((id(self.env), self.config))

    def __eq__(self, other):
        return isinstance(other, Shield) and other.env is self.env and other.config == self.config

    def _next(self, state, action, scale):
        a = action.at[0].multiply(scale)
        nxt = self.env.step(state, a)
        xy = nxt.pipeline_state.qpos[:2]
        clearance = self.env.clearance(xy)
        ok = (clearance >= self.margin) & (self.env.violation(nxt) == 0)
        return ok, clearance

    def __call__(self, state: Any, action: jax.Array) -> Intervention:
        cfg = self.config
        raw = jnp.asarray(action, jnp.float32)
        # the env clips (and zeroes NaN) before stepping; the shield scales what it steps
        a = jnp.clip(jnp.where(jnp.isnan(raw), 0.0, raw), -1.0, 1.0)
        grid = jnp.linspace(0.0, 1.0, cfg.grid + 1)
        ok, clear = jax.vmap(lambda s: self._next(state, a, s))(grid)
        best = jnp.max(jnp.where(ok, jnp.arange(cfg.grid + 1), 0))
        lo, hi = grid[best], jnp.minimum(grid[best] + 1.0 / cfg.grid, 1.0)
        lo_clear = clear[best]

        def bisect(carry, _):
            lo, hi, lo_clear = carry
            mid = 0.5 * (lo + hi)
            ok_mid, c_mid = self._next(state, a, mid)
            return (
                jnp.where(ok_mid, mid, lo),
                jnp.where(ok_mid, hi, mid),
                jnp.where(ok_mid, c_mid, lo_clear),
            ), None

        if cfg.refine:
            (lo, _, lo_clear), _ = jax.lax.scan(bisect, (lo, hi, lo_clear), None, length=cfg.refine)
        full = ok[-1]
        scale = jnp.where(full, 1.0, lo)
        taken = jnp.where(full, raw, a.at[0].multiply(scale))
        return Intervention(
            raw=raw, action=taken, scale=scale, clearance=jnp.where(full, clear[-1], lo_clear)
        )


__all__ = ["Intervention", "Shield", "ShieldConfig"]
