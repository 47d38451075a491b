"""Tree-tick overhead (docs/design.md#benchmarks): the paper's Fig. 3 tree ticked by `ebt_jax.bt` vs the same logic
written as plain `lax` code, with the same cheap stub leaves, batched with vmap inside a scan.

    python -m benchmarks.bt_tick [--batches 1,1024,65536] [--ticks 100] [--traced]
                                 [--join auto|stack|pack|pack_split|pack_shared] [--compare-join] [--ops]
                                 [--profile] [--dump-dir DIR]
                                 [--results-dir DIR]

Rows: env-ticks/s per batch for `tree` (compiled program closed over: the specialised path),
`lax`, `tree_packed` (as `tree`, its state carried as a `bt.PackedTreeState`: the per-node
vectors stay in the words the tick computes), optionally `tree_traced` (program passed as data:
one compilation for any structure, slow by design) and `tree_stack` / `tree_pack` /
`tree_pack_split` / `tree_pack_shared` (the specialised path with each way of rebuilding
per-node vectors, see ebt_jax.bt.runtime.JOIN_MODES, each checked against `lax`'s root
statuses). Ratios `tree_vs_lax` = tree time / lax time at the largest batch, `tree_packed_vs_lax`
and one for each further row. The versions are checked to give the same root statuses (and tree
and lax the same blackboards) first. `--ops`: also what each program compiles to on this device,
per tick (the scan body's top-level operations, one per kernel, counted as `benchmarks.train_ops`
counts them: rows `ops/<name>`; the operations inside its fusions, the per-element work a tick
recomputes: rows `fused/<name>`), ratios `tree_vs_lax_ops` and `tree_vs_lax_fused` at the largest
batch. `--profile`: each timed program at the largest batch run once more under `jax.profiler`
(`benchmarks.profile_chunk`'s reading of the trace: the device's kernels, or XLA's host thunks on
a CPU), per tick: wall-clock, kernels, kernel time, and the busy fraction (kernel time's union
over the wall-clock; well below 1, the tick waits on launches). Rows
`profile/{wall_us,kernels,kernel_us}/<name>` (per tick) and `profile/busy_fraction/<name>`, ratio
`tree_vs_lax_kernel_us`: where the tree's extra time goes, into kernels or between them.
`--dump-dir DIR`: the programs at the largest batch written there, each one's optimised HLO
(`bt_tick_<name>.hlo.txt`) and, with `--profile`, its kernels slowest first with their time and
launches per tick, the ops inside each fusion and its output shape (`bt_tick_<name>_kernels.json`).
Writes benchmarks/results/bt_tick.json.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import re
import tempfile
import time
from collections import defaultdict
from typing import Any, Literal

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
# the join modes --compare-join times, each as a row tree_<mode>
NAMED_JOINS = tuple(m for m in JOIN_MODES if m != "auto")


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


def make_runs(batch: int, ticks: int, join: str = "auto", packed: bool = False):
    """(tree, traced, lax) runs of `ticks` ticks over `batch` trees; `packed`: the tree's state
    is carried as a `bt.PackedTreeState`."""
    leaves = stub_leaves()
    example = stub_blackboard()
    program = bt.compile(fig3_tree(leaves), example_blackboard=example)
    bbs = jax.vmap(stub_blackboard)(jnp.linspace(0.0, 0.5, batch))
    states = jax.vmap(lambda _: bt.init(program))(jnp.arange(batch))
    if packed:
        states = bt.pack_state(states)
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

    # partials: callables without arguments that still expose their jitted function and inputs
    return (
        functools.partial(run_tree, states, bbs),
        functools.partial(run_traced, program, states, bbs),
        functools.partial(run_lax, mems, bbs),
    )


def compile_run(run: functools.partial) -> Any:
    """One of :func:`make_runs`' programs compiled ahead of time for its own inputs."""
    return run.func.lower(*run.args).compile()


def fused_ops(counter: Any, computation: str) -> int:
    """Ops inside one fused computation of a ``benchmarks.train_ops.Counter`` (nested fusions
    too; bookkeeping is none)."""
    from benchmarks.train_ops import BOOKKEEPING

    return sum(
        1 + (fused_ops(counter, i.attr("calls")) if i.opcode == "fusion" else 0)
        for i in counter.comps[computation]
        if i.opcode not in BOOKKEEPING
    )


def compiled_ops(
    run: functools.partial, ticks: int, compiled: Any | None = None
) -> tuple[float, float]:
    """``(top-level ops, ops inside fusions)`` per tick of one of :func:`make_runs`' programs as
    this device compiles it (``benchmarks.train_ops.Counter``'s rules: a fusion is one op,
    bookkeeping is none, a loop counts its trip count times its body); ``compiled``: its
    :func:`compile_run`, when already made."""
    from benchmarks.train_ops import _TRIP, Counter

    text = (compiled or compile_run(run)).as_text()
    counter = Counter(text)
    ops = sum(counter.count().values())

    def inside(name: str) -> float:  # ops inside the fusions a computation runs, loops weighted
        total = 0.0
        for i in counter.comps[name]:
            if i.opcode == "fusion":
                total += fused_ops(counter, i.attr("calls"))
            elif i.opcode == "while":
                total += int(_TRIP.search(i.line).group(1)) * inside(i.attr("body"))
            elif i.opcode == "conditional":
                total += max(inside(b) for b in i.branches())
            elif i.opcode == "call":
                total += inside(i.attr("to_apply"))
        return total

    inner = inside(counter.entry)
    return ops / ticks, inner / ticks


def profiled(
    run: functools.partial, ticks: int, compiled: Any, unit: str = "tick"
) -> tuple[dict[str, float], list[dict]]:
    """Per tick of one of :func:`make_runs`' programs (``compiled``: its :func:`compile_run`;
    any partial of a jitted function over its arguments, with ``ticks`` the steps of one call
    and ``unit`` their name), run once under ``jax.profiler`` after a warm-up: ``wall_us``,
    ``kernels``, ``kernel_us`` and ``busy_fraction`` (see the module docstring); and its
    kernels, slowest first, each as ``{"op", "opcode", "us_per_tick", "launches_per_tick",
    "fused_ops", "shape", "source"}`` (its HLO instruction, the ops inside it when a fusion, its
    output shape, the JAX operation it came from; ``tick`` being ``unit``)."""
    from benchmarks.profile_chunk import busy_us, kernel_events, module_name, trace_events
    from benchmarks.train_ops import Counter

    text = compiled.as_text()
    module = module_name(text)
    counter = Counter(text)
    parts = counter.part_by_instruction()
    jax.block_until_ready(compiled(*run.args))
    with tempfile.TemporaryDirectory(prefix="bt_tick_trace_") as trace_dir:
        with jax.profiler.trace(trace_dir):
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(*run.args))
            wall = time.perf_counter() - t0
        kernels = kernel_events(trace_events(trace_dir), module, parts)
    if not kernels:
        raise RuntimeError(f"profile: the trace has no kernels of module {module}")
    summary = {
        "wall_us": wall * 1e6 / ticks,
        "kernels": len(kernels) / ticks,
        "kernel_us": sum(e["dur"] for e in kernels) / ticks,
        "busy_fraction": busy_us(kernels) / (wall * 1e6),
    }
    time_us: dict[str, float] = defaultdict(float)
    launches: dict[str, int] = defaultdict(int)
    for e in kernels:
        time_us[e["op"]] += e["dur"]
        launches[e["op"]] += 1
    table = []
    for op in sorted(time_us, key=lambda o: -time_us[o]):
        ins = parts[op][1]
        shape = re.match(
            r"\s*(?:ROOT\s+)?%?[\w.\-]+\s*=\s*(.*?)\s+" + re.escape(ins.opcode), ins.line
        )
        table.append(
            {
                "op": op,
                "opcode": ins.opcode,
                f"us_per_{unit}": time_us[op] / ticks,
                f"launches_per_{unit}": launches[op] / ticks,
                "fused_ops": fused_ops(counter, ins.attr("calls")) if ins.opcode == "fusion" else 1,
                "shape": shape.group(1) if shape else "",
                "source": ins.op_name,
            }
        )
    return summary, table


PROFILE_UNITS = {
    "wall_us": "µs per tick (traced run)",
    "kernels": "kernels per tick",
    "kernel_us": "kernel µs per tick",
    "busy_fraction": "kernel time's union / wall-clock",
}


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
    # add tree_stack, tree_pack and tree_pack_split rows
    compare_join: bool = False
    # add each program's compiled operations per tick (rows ops/*, fused/*)
    ops: bool = False
    # trace each program once at the largest batch (rows profile/*)
    profile: bool = False
    # write each compiled program's optimised HLO at the largest batch into this folder
    # (bt_tick_<name>.hlo.txt; with --ops or --profile), and with --profile its kernels, slowest
    # first (bt_tick_<name>_kernels.json): what to read when the tree's tick costs more than lax's
    dump_dir: str | None = None
    # where the results file goes (None: benchmarks/results)
    results_dir: str | None = None


def main(argv: list[str] | None = None) -> dict:
    args = tyro.cli(BtTickConfig, args=argv, description=__doc__.splitlines()[0])
    batches = [int(x) for x in args.batches.split(",") if x]
    if not batches or min(batches) < 1 or args.ticks < 1:
        raise ValueError(f"bt_tick: need batches >= 1 and ticks >= 1, got {batches}, {args.ticks}")
    if args.dump_dir is not None:
        if not (args.ops or args.profile):
            raise ValueError("bt_tick: --dump-dir writes the programs --ops or --profile compiles")
        os.makedirs(args.dump_dir, exist_ok=True)
    rows, seconds, counts, profiles = [], {}, {}, {}
    for batch in batches:
        tree_fn, traced_fn, lax_fn = make_runs(batch, args.ticks, args.join)
        # Same root statuses and final blackboards, or the comparison means nothing.
        (r_tree, b_tree), (r_lax, b_lax) = tree_fn(), lax_fn()
        np.testing.assert_array_equal(np.asarray(r_tree), np.asarray(r_lax))
        np.testing.assert_allclose(np.asarray(b_tree.pos), np.asarray(b_lax.pos), rtol=1e-6)
        packed_fn = make_runs(batch, args.ticks, args.join, packed=True)[0]
        np.testing.assert_array_equal(np.asarray(packed_fn()[0]), np.asarray(r_lax))
        timed = [("tree", tree_fn), ("lax", lax_fn), ("tree_packed", packed_fn)]
        if args.traced:
            timed.append(("tree_traced", traced_fn))
        if args.compare_join:
            for mode in NAMED_JOINS:
                fn = make_runs(batch, args.ticks, mode)[0]
                r_mode, _ = fn()  # compiled under this mode, and the same tick
                np.testing.assert_array_equal(np.asarray(r_mode), np.asarray(r_lax))
                timed.append((f"tree_{mode}", fn))
        profile = args.profile and batch == max(batches)
        compiled = {n: compile_run(fn) for n, fn in timed} if args.ops or profile else {}
        dump = args.dump_dir is not None and batch == max(batches)
        for name in compiled if dump else ():
            with open(os.path.join(args.dump_dir, f"bt_tick_{name}.hlo.txt"), "w") as f:
                f.write(compiled[name].as_text())
        for name, fn in timed if args.ops else ():
            ops, fused = compiled_ops(fn, args.ticks, compiled[name])
            counts[(name, batch)] = (ops, fused)
            rows.append({"name": f"ops/{name}", "batch": batch, "value": ops,
                         "unit": "top-level ops per tick"})  # fmt: skip
            rows.append({"name": f"fused/{name}", "batch": batch, "value": fused,
                         "unit": "ops inside fusions per tick"})  # fmt: skip
        for name, fn in timed if profile else ():
            profiles[name], kernels = profiled(fn, args.ticks, compiled[name])
            if dump:
                with open(os.path.join(args.dump_dir, f"bt_tick_{name}_kernels.json"), "w") as f:
                    json.dump(
                        {"batch": batch, "ticks": args.ticks, "kernels": kernels}, f, indent=1
                    )
            for key, value in profiles[name].items():
                rows.append({"name": f"profile/{key}/{name}", "batch": batch, "value": value,
                             "unit": PROFILE_UNITS[key]})  # fmt: skip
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
    for name in ["tree_packed", "tree_traced", *(f"tree_{m}" for m in NAMED_JOINS)]:
        if (name, big) in seconds:
            ratios[f"{name}_vs_lax"] = seconds[(name, big)] / seconds[("lax", big)]
    if args.ops:
        ratios["tree_vs_lax_ops"] = counts[("tree", big)][0] / counts[("lax", big)][0]
        ratios["tree_vs_lax_fused"] = counts[("tree", big)][1] / counts[("lax", big)][1]
    if args.profile:
        for name in ("tree", "tree_packed"):
            ratios[f"{name}_vs_lax_kernel_us"] = (
                profiles[name]["kernel_us"] / profiles["lax"]["kernel_us"]
            )
    print(f"device: {device_name()}, ticks per scan: {args.ticks}, join: {args.join}")
    write_results("bt_tick", rows, ratios, results_dir=args.results_dir)
    return {"rows": rows, "ratios": ratios}


if __name__ == "__main__":
    main()
