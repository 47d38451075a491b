"""Quick-start demo (`ebt-jax demo`): the paper's Fig. 3 execution tree with stub leaves, batched.

The stub blackboard is a toy navigation state (a point walking to a goal through a chain of
landmarks, with subgoals every `k` moves), so the statuses change over ticks the way the real
agent's do. `run_demo` ticks it under `jax.jit(jax.vmap(...))` inside `lax.scan`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct
from jax import lax

from ebt_jax import bt
from ebt_jax.agents.config import PerfConfig
from ebt_jax.agents.ebt.tree import ACTIONS, CONDITIONS, fig3_tree
from ebt_jax.bt import Status


@struct.dataclass
class StubNav:
    """Toy navigation blackboard; float32 arrays of shape [2] unless noted."""

    pos: jax.Array  # agent position
    goal: jax.Array  # final goal
    landmarks: jax.Array  # [M, 2] landmark chain ending at the goal
    lk_index: jax.Array  # int32 [] current landmark
    subgoal: jax.Array  # absolute subgoal
    moves: jax.Array  # int32 [] moves since the last subgoal
    graph: jax.Array  # bool [] landmark graph built


K = 3  # moves per subgoal (the paper's k = 10; small so the demo shows every branch)
STEP = 0.6  # distance moved per SafeMoveTo tick
LK_CLOSE = 1.0  # LkClose? radius (the paper's lk_close)
# Done? radius; larger than LK_CLOSE, as in the maze (2.5 vs 1.0), so Done? fires before
# LkClose? would keep re-selecting the goal (the last landmark) on every tick.
SUCCESS_RADIUS = 1.2


def stub_blackboard(offset: float = 0.0) -> StubNav:
    """A start at the origin (shifted by `offset`) with three landmarks towards (4, 4)."""
    lm = jnp.array([[1.5, 0.0], [3.0, 1.5], [4.0, 4.0]], jnp.float32)
    return StubNav(
        pos=jnp.array([offset, 0.0], jnp.float32),
        goal=lm[-1],
        landmarks=lm,
        lk_index=jnp.int32(0),
        subgoal=jnp.zeros(2, jnp.float32),
        moves=jnp.int32(K),
        graph=jnp.bool_(False),
    )


def _landmark(b: StubNav) -> jax.Array:
    return b.landmarks[b.lk_index]


def stub_leaves() -> dict[str, Callable[[StubNav], Any]]:
    """Cheap stand-ins for the paper's leaves on `StubNav`, keyed by Fig. 3 node name."""

    def get_lk(b: StubNav):
        last = b.landmarks.shape[0] - 1
        return jnp.int8(Status.SUCCESS), b.replace(lk_index=jnp.minimum(b.lk_index + 1, last))

    def safe_get_sg(b: StubNav):
        delta = jnp.clip(_landmark(b) - b.pos, -2.0, 2.0)
        return jnp.int8(Status.SUCCESS), b.replace(subgoal=b.pos + delta, moves=jnp.int32(0))

    def safe_move_to(b: StubNav):
        d = b.subgoal - b.pos
        dist = jnp.linalg.norm(d)
        pos = b.pos + d * jnp.minimum(1.0, STEP / jnp.maximum(dist, 1e-6))
        moves = b.moves + 1
        status = jnp.where(moves >= K, Status.SUCCESS, Status.RUNNING).astype(jnp.int8)
        return status, b.replace(pos=pos, moves=moves)

    return {
        "LkGraph?": lambda b: b.graph,
        "CompLkGraph": lambda b: (jnp.int8(Status.SUCCESS), b.replace(graph=jnp.bool_(True))),
        "Done?": lambda b: jnp.linalg.norm(b.pos - b.goal) < SUCCESS_RADIUS,
        "LkClose?": lambda b: jnp.linalg.norm(b.pos - _landmark(b)) < LK_CLOSE,
        # the stub walks straight to every landmark: none is ever unreachable
        "LkUnreachable?": lambda b: jnp.bool_(False),
        "GetLk": get_lk,
        "NotReadyForSG?": lambda b: b.moves < K,
        "SafeGetSG": safe_get_sg,
        "SafeMoveTo": safe_move_to,
    }


def run_demo(batch: int = 8, ticks: int = 12, perf: PerfConfig | None = None) -> str:
    """Tick the Fig. 3 tree for `batch` stub environments; the unicode tree of env 0 at a few
    ticks (and the position it reached) as one string, also printed. `perf.tick_join`: how the
    tick rebuilds its per-node vectors (the same statuses either way; None: the default)."""
    perf = PerfConfig() if perf is None else perf
    if batch < 1 or ticks < 1:
        raise ValueError(f"run_demo: batch and ticks must be >= 1, got {batch}, {ticks}")
    example = stub_blackboard()
    program = bt.compile(fig3_tree(stub_leaves()), example_blackboard=example)
    bbs = jax.vmap(stub_blackboard)(jnp.linspace(0.0, 0.5, batch))
    states = jax.vmap(lambda _: bt.init(program))(jnp.arange(batch))
    step = jax.jit(jax.vmap(lambda s, b: bt.tick(program, s, b, join=perf.tick_join)))

    def body(carry, _):
        s, b = carry
        _, s, b, trace = step(s, b)
        return (s, b), (trace, b.pos)

    (_, final), (traces, positions) = lax.scan(body, (states, bbs), None, length=ticks)
    shown = sorted({0, 1, ticks // 2, ticks - 1})
    parts = []
    for t in shown:
        status = traces.status[t, 0]
        x, y = (float(v) for v in positions[t, 0])
        header = f"tick {t}: env 0 at ({x:.2f}, {y:.2f}), last action: "
        acted = int(traces.acted[t, 0])
        header += program.node_names[acted] if acted >= 0 else "none"
        parts.append(header + "\n" + bt.unicode_tree(program, status))
    done = int(jnp.sum(jnp.linalg.norm(final.pos - final.goal, axis=-1) < SUCCESS_RADIUS))
    parts.append(f"{done}/{batch} environments reached the goal in {ticks} ticks")
    text = "\n".join(parts)
    print(text)
    return text


if __name__ == "__main__":
    run_demo()


__all__ = [
    "ACTIONS",
    "CONDITIONS",
    "StubNav",
    "fig3_tree",
    "run_demo",
    "stub_blackboard",
    "stub_leaves",
]
