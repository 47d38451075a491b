"""Tree-tick overhead (docs/design.md#benchmarks): the paper's Fig. 3 tree ticked by `ebt_jax.bt` vs the same logic
written as plain `lax` code, with the same cheap stub leaves, batched with vmap inside a scan.

    python -m benchmarks.bt_tick [--batches 1,1024,65536] [--ticks 100] [--traced]
                                 [--join auto|stack|pack] [--compare-join]

Rows: env-ticks/s per batch for `tree` (compiled program closed over: the specialised path),
`lax`, optionally `tree_traced` (program passed as data: one compilation for any structure,
slow by design) and `tree_stack` / `tree_pack` (the specialised path with each way of
rebuilding per-node vectors, see ebt_jax.bt.runtime.JOIN_MODES). Ratio `tree_vs_lax` = tree
time / lax time at the largest batch. Both versions are checked to give the same root statuses
and blackboards first. Writes benchmarks/results/bt_tick.json.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
import tyro
from jax import lax

from benchmarks._common import device_name, time_fn, write_results
from ebt_jax import bt
from ebt_jax.agents.config import PerfConfig
from ebt_jax.agents.ebt.demo import StubNav, fig3_tree, stub_blackboard, stub_leaves
from ebt_jax.bt.runtime import JOIN_MODES

R, S, F = (int(bt.Status.RUNNING), int(bt.Status.SUCCESS), int(bt.Status.FAILURE))


def _sel(mask, new, old):
    return jax.tree.map(lambda a, b: jnp.where(mask, a, b), new, old)


def lax_tick(mem: jax.Array, b: StubNav, leaves) -> tuple[jax.Array, jax.Array, StubNav]:
    """Fig. 3 by hand: `mem` int32 [3] = (root resumes at ReachGoal, SwitchLk resumes at GetLk,
    FollowLk resumes at SafeMoveTo); returns (root status, mem, blackboard)."""
    root_at, switch_at, follow_at = mem[0] == 1, mem[1] == 1, mem[2] == 1
    # EnsureLkGraph = Fallback[LkGraph?, CompLkGraph], skipped while the root resumes later.
    e1 = ~root_at
    g = leaves["LkGraph?"](b)
    s_comp, b_comp = leaves["CompLkGraph"](b)
    b = _sel(e1 & ~g, b_comp, b)
    s1 = jnp.where(g, S, s_comp)
    stop1 = e1 & (s1 != S)
    # ReachGoal = Fallback[Done?, Navigate]
    e_nav = ~stop1 & ~leaves["Done?"](b)
    # Navigate = Fallback[SwitchLk, FollowLk]; SwitchLk = Sequence(memory)[LkClose?, GetLk]
    lc = leaves["LkClose?"](b)
    e_getlk = e_nav & (switch_at | lc)
    s_getlk, b_getlk = leaves["GetLk"](b)
    b = _sel(e_getlk, b_getlk, b)
    s_switch = jnp.where(switch_at | lc, s_getlk, F)
    # FollowLk = Sequence(memory)[EnsureSG, SafeMoveTo]; EnsureSG = Fallback[NotReadyForSG?, SafeGetSG]
    e_follow = e_nav & (s_switch == F)
    e_ens = e_follow & ~follow_at
    nr = leaves["NotReadyForSG?"](b)
    s_sg, b_sg = leaves["SafeGetSG"](b)
    b = _sel(e_ens & ~nr, b_sg, b)
    s_ens = jnp.where(nr, S, s_sg)
    go_move = follow_at | (s_ens == S)
    s_move, b_move = leaves["SafeMoveTo"](b)
    b = _sel(e_follow & go_move, b_move, b)
    s_follow = jnp.where(go_move, s_move, s_ens)
    s_nav = jnp.where(s_switch != F, s_switch, s_follow)
    s_reach = jnp.where(e_nav, s_nav, S)
    root = jnp.where(stop1, s1, s_reach).astype(jnp.int8)
    mem = jnp.stack(
        [
            (root == R) & ~stop1,
            e_getlk & (s_getlk == R),
            e_follow & go_move & (s_move == R),
        ]
    ).astype(jnp.int32)
    return root, mem, b


def make_runs(batch: int, ticks: int, join: str = "auto"):
    leaves = stub_leaves()
    example = stub_blackboard()
    program = bt.compile(fig3_tree(leaves), example_blackboard=example)
    bbs = jax.vmap(stub_blackboard)(jnp.linspace(0.0, 0.5, batch))
    states = jax.vmap(lambda _: bt.init(program))(jnp.arange(batch))
    mems = jnp.zeros((batch, 3), jnp.int32)

    @jax.jit
    def run_tree(states, bbs):
        step = jax.vmap(lambda s, b: bt.tick(program, s, b, join=join)[:3])

        def body(carry, _):
            root, s, b = step(*carry)
            return (s, b), root

        (s, b), roots = lax.scan(body, (states, bbs), None, length=ticks)
        return roots, b

    @jax.jit
    def run_traced(program, states, bbs):
        step = jax.vmap(lambda s, b: bt.tick(program, s, b)[:3])

        def body(carry, _):
            root, s, b = step(*carry)
            return (s, b), root

        (s, b), roots = lax.scan(body, (states, bbs), None, length=ticks)
        return roots, b

    @jax.jit
    def run_lax(mems, bbs):
        step = jax.vmap(lambda m, b: lax_tick(m, b, leaves))

        def body(carry, _):
            root, m, b = step(*carry)
            return (m, b), root

        (m, b), roots = lax.scan(body, (mems, bbs), None, length=ticks)
        return roots, b

    return (
        lambda: run_tree(states, bbs),
        lambda: run_traced(program, states, bbs),
        lambda: run_lax(mems, bbs),
    )


@dataclasses.dataclass(frozen=True)
class BtTickConfig:
    """Ticks per second of the compiled tree against a hand-written lax tick."""

    # comma-separated batch sizes (trees ticked in lockstep)
    batches: str = "1,1024,65536"
    # ticks per timed scan
    ticks: int = 100
    # timed repeats (median)
    repeats: int = 5
    # add tree_traced rows
    traced: bool = False
    # how the tree's tick rebuilds per-node vectors (PerfConfig.tick_join)
    join: Literal[JOIN_MODES] = PerfConfig().tick_join
    # add tree_stack and tree_pack rows
    compare_join: bool = False


def main(argv: list[str] | None = None) -> dict:
    args = tyro.cli(BtTickConfig, args=argv, description=__doc__.splitlines()[0])
    batches = [int(x) for x in args.batches.split(",") if x]
    if not batches or min(batches) < 1 or args.ticks < 1:
        raise ValueError(f"bt_tick: need batches >= 1 and ticks >= 1, got {batches}, {args.ticks}")
    rows, seconds = [], {}
    for batch in batches:
        tree_fn, traced_fn, lax_fn = make_runs(batch, args.ticks, args.join)
        # Same root statuses and final blackboards, or the comparison means nothing.
        (r_tree, b_tree), (r_lax, b_lax) = tree_fn(), lax_fn()
        np.testing.assert_array_equal(np.asarray(r_tree), np.asarray(r_lax))
        np.testing.assert_allclose(np.asarray(b_tree.pos), np.asarray(b_lax.pos), rtol=1e-6)
        timed = [("tree", tree_fn), ("lax", lax_fn)]
        if args.traced:
            timed.append(("tree_traced", traced_fn))
        if args.compare_join:
            for mode in ("stack", "pack"):
                fn = make_runs(batch, args.ticks, mode)[0]
                jax.block_until_ready(fn())  # compile under this mode
                timed.append((f"tree_{mode}", fn))
        for name, fn in timed:
            t = time_fn(fn, repeats=args.repeats)
            seconds[(name, batch)] = t
            rows.append(
                {
                    "name": name,
                    "batch": batch,
                    "value": batch * args.ticks / t,
                    "unit": "env_ticks/s",
                }
            )
    big = max(batches)
    ratios = {"tree_vs_lax": seconds[("tree", big)] / seconds[("lax", big)]}
    for name in ("tree_traced", "tree_stack", "tree_pack"):
        if (name, big) in seconds:
            ratios[f"{name}_vs_lax"] = seconds[(name, big)] / seconds[("lax", big)]
    print(f"device: {device_name()}, ticks per scan: {args.ticks}, join: {args.join}")
    write_results("bt_tick", rows, ratios)
    return {"rows": rows, "ratios": ratios}


if __name__ == "__main__":
    main()
