"""Fuzz the behavior-tree interpreter: random trees against py_trees, malformed trees against
clear errors.

    python experiments/fuzz.py [--trees 10000 --malformed 1000 --max-depth 8] [--out experiments/results/fuzz.json]

1. ``trees`` random trees (every node kind and decorator of ``ebt_jax.bt``, depth up to
   ``max_depth``, scripted leaves: ``ebt_jax.bt.conformance``) are ticked ``ticks`` times by
   py_trees 2.6.0 and by ebt-jax (batches of ``batch`` stacked programs under one compiled
   ``jit(vmap(...))``); every node's status after every tick, every leaf's call count and the
   order of action ticks must agree.
2. ``malformed`` trees, each a random valid tree with one fault injected at a random node: an
   unknown node type, a composite without children, a decorator with none or two, a bad count
   (Repeat / Retry / RepeatUntilNSuccesses / Timeout), a bad Parallel or OneShot policy, a
   duplicate or empty name, a leaf outside the leaf table or with a non-callable fn. Each must
   raise ValueError or TypeError, at construction or ``bt.compile``, whose message names the
   node (or, for a child that is not a node at all, its parent).

Writes ``experiments/results/fuzz.json``.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import os
import sys
import time
from typing import Any

import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from ebt_jax import bt  # noqa: E402
from ebt_jax.bt import conformance as cf  # noqa: E402


@dataclasses.dataclass(frozen=True)
class FuzzConfig:
    """Options of the fuzzer."""

    # random valid trees checked against py_trees
    trees: int = 10_000
    # malformed trees that must be refused with a clear error
    malformed: int = 1_000
    # deepest tree (root = depth 1)
    max_depth: int = 8
    # no leaf above this depth (2: the root is a composite or decorator, never a lone leaf)
    min_depth: int = 2
    # node budget of a tree (its compiled arrays' size)
    max_nodes: int = 48
    # scripted conditions and actions of the leaf table (each used at most once per tree)
    num_conditions: int = 12
    num_actions: int = 12
    # ticks per tree
    ticks: int = 10
    # trees per compiled call (every batch has the same shapes: one compile)
    batch: int = 500
    # seed of the trees and scripts
    seed: int = 0
    # the result file
    out: str = "experiments/results/fuzz.json"


# ---- valid trees -----------------------------------------------------------------------------


def fuzz_valid(cfg: FuzzConfig, rng: np.random.Generator, table: bt.LeafTable) -> dict:
    run = jax.jit(jax.vmap(lambda p, c, a: cf.run_ebt(p, c, a, cfg.ticks)))
    kinds: collections.Counter = collections.Counter()
    depths: collections.Counter = collections.Counter()
    nodes = []
    agree, differ = 0, []
    with cf.tick_clock() as set_clock:
        for start in range(0, cfg.trees, cfg.batch):
            cases = []
            for _ in range(min(cfg.batch, cfg.trees - start)):
                spec = cf.random_spec(
                    rng,
                    cfg.num_conditions,
                    cfg.num_actions,
                    cfg.max_nodes,
                    cfg.max_depth,
                    cfg.min_depth,
                )
                cond, act = cf.random_script(rng, cfg.num_conditions, cfg.num_actions, cfg.ticks)
                ref = cf.run_py_trees(spec, cond, act, cfg.ticks, set_clock)
                program = bt.compile(cf.to_ebt(spec, table), max_nodes=cfg.max_nodes, leaves=table)
                cases.append((spec, cond, act, program, ref))
            status, calls, trail = jax.device_get(
                run(
                    bt.stack([c[3] for c in cases]),
                    jnp.asarray(np.stack([c[1] for c in cases])),
                    jnp.asarray(np.stack([c[2] for c in cases])),
                )
            )
            for k, (spec, _, _, program, ref) in enumerate(cases):
                n = program.num_nodes
                kinds.update(bt.Kind(int(x)).name for x in np.asarray(program.kind)[:n])
                depths[cf.depth(spec)] += 1
                nodes.append(n)
                same = (
                    np.array_equal(status[k, :, :n], ref["status"])
                    and np.array_equal(calls[k], ref["calls"])
                    and np.array_equal(trail[k], ref["trail"])
                    and bool((status[k, :, n:] == 0).all())
                )
                if same:
                    agree += 1
                elif len(differ) < 10:
                    differ.append(repr(spec))
            print(f"valid trees {start + len(cases):6d}/{cfg.trees}: {agree} agree", flush=True)
    return {
        "trees": cfg.trees,
        "agree": agree,
        "first_disagreements": differ,
        "node_kinds": dict(sorted(kinds.items())),
        "every_kind_seen": set(kinds) == {k.name for k in bt.Kind if k != 0},
        "depths": {str(d): depths[d] for d in sorted(depths)},
        "nodes": {"min": int(min(nodes)), "max": int(max(nodes)), "mean": float(np.mean(nodes))},
        "ticks": cfg.ticks,
    }


# ---- malformed trees -------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class UnknownNode(bt.Node):
    """A node type the interpreter does not know."""

    name: str


FAULTS = (
    "unknown_node_type",
    "not_a_node_child",
    "composite_without_children",
    "decorator_without_child",
    "decorator_with_two_children",
    "bad_count",
    "bad_parallel_policy",
    "bad_oneshot_policy",
    "duplicate_name",
    "empty_name",
    "leaf_not_in_table",
    "leaf_fn_not_callable",
)
COUNTED = (bt.Repeat, bt.Retry, bt.RepeatUntilNSuccesses, bt.Timeout)
BAD_COUNTS = (0, -1, -7, 2.5, "3", None, True)


def _walk(node, parent=None, slot=None):
    """(node, parent, index in the parent's children) in pre-order."""
    yield node, parent, slot
    for i, child in enumerate(node.children):
        yield from _walk(child, node, i)


def inject(root, fault: str, rng: np.random.Generator, i: int) -> tuple[Any, str]:
    """``root`` with ``fault`` at a random node: ``(tree or a builder, the name the error must
    contain)``. The tree's composites and decorators are fresh objects (leaves are the table's,
    never changed)."""
    if not root.children:  # a lone leaf: give the fault an inner node to sit under
        root = bt.Sequence(f"root_{i}", [root])
    where = list(_walk(root))
    inner = [w for w in where if w[0].children]
    pick = lambda pool: pool[int(rng.integers(len(pool)))]  # noqa: E731

    def put(parent, slot, new):
        if parent is None:
            return new
        kids = list(parent.children_)
        kids[slot] = new
        object.__setattr__(parent, "children_", tuple(kids))
        return root

    if fault == "unknown_node_type":
        node, parent, slot = pick(where)
        name = f"unknown_{i}"
        return put(parent, slot, UnknownNode(name)), name
    if fault == "not_a_node_child":
        node, parent, slot = pick(inner)
        kids = list(node.children_)
        kids[int(rng.integers(len(kids)))] = pick(["oops", 42, 3.5, {"name": "x"}, None])
        object.__setattr__(node, "children_", tuple(kids))
        return root, node.name
    if fault == "composite_without_children":
        node, parent, slot = pick(where)
        cls = pick([bt.Sequence, bt.Fallback, bt.Parallel])
        name = f"empty_{i}"
        return put(parent, slot, cls(name, [])), name
    if fault in ("decorator_without_child", "decorator_with_two_children"):
        node, parent, slot = pick(where)
        kids = [] if fault == "decorator_without_child" else [node, UnknownNode(f"second_{i}")]
        cls = pick([bt.Inverter, bt.PassThrough, bt.SuccessIsFailure, bt.FailureIsRunning])
        name = f"dec_{i}"
        return put(parent, slot, cls(name, kids)), name
    if fault == "bad_count":
        node, parent, slot = pick(where)
        cls = pick(list(COUNTED))
        name = f"count_{i}"
        return put(parent, slot, cls(name, node, pick(list(BAD_COUNTS)))), name
    if fault == "bad_parallel_policy":
        node, parent, slot = pick(where)
        name = f"par_{i}"
        bad = pick(["all", 3, bt.Status.SUCCESS, object()])
        return (lambda: put(parent, slot, bt.Parallel(name, [node], bad))), name
    if fault == "bad_oneshot_policy":
        node, parent, slot = pick(where)
        name = f"oneshot_{i}"
        bad = pick([7, -1, "sometimes", None])
        return (lambda: put(parent, slot, bt.OneShot(name, node, bad))), name
    if fault == "duplicate_name":
        node, parent, slot = pick(inner)
        other = pick([w[0] for w in where if w[0] is not node])
        object.__setattr__(node, "name", other.name)
        return root, other.name
    if fault == "empty_name":
        node, parent, slot = pick(inner)
        kids = list(node.children_)
        kids[int(rng.integers(len(kids)))] = bt.Condition(pick(["", 5, None]), lambda b: True)
        object.__setattr__(node, "children_", tuple(kids))
        return root, node.name
    if fault == "leaf_not_in_table":
        node, parent, slot = pick(where)
        name = f"C_extra_{i}"
        return put(parent, slot, bt.Condition(name, lambda b: True)), name
    if fault == "leaf_fn_not_callable":
        node, parent, slot = pick(where)
        name = f"A_bad_{i}"
        return put(parent, slot, bt.Action(name, pick([3, "go", None]))), name
    raise ValueError(f"unknown fault {fault!r}")


def fuzz_malformed(cfg: FuzzConfig, rng: np.random.Generator, table: bt.LeafTable) -> dict:
    per_fault: dict[str, dict] = {f: {"trees": 0, "clear": 0, "example": None} for f in FAULTS}
    unclear = []
    for i in range(cfg.malformed):
        fault = FAULTS[i % len(FAULTS)]
        spec = cf.random_spec(rng, cfg.num_conditions, cfg.num_actions, 16, 5)
        tree, expected = inject(cf.to_ebt(spec, table), fault, rng, i)
        error = None
        try:
            bt.compile(tree() if callable(tree) else tree, max_nodes=cfg.max_nodes, leaves=table)
        except Exception as e:  # only a ValueError or TypeError naming the node counts as clear
            error = e
        rec = per_fault[fault]
        rec["trees"] += 1
        clear = isinstance(error, ValueError | TypeError) and str(expected) in str(error)
        if clear:
            rec["clear"] += 1
            if rec["example"] is None:
                rec["example"] = f"{type(error).__name__}: {error}"
        elif len(unclear) < 20:
            unclear.append(
                {
                    "fault": fault,
                    "expected_name": str(expected),
                    "error": None if error is None else f"{type(error).__name__}: {error}",
                }  # fmt: skip
            )
    clear = sum(r["clear"] for r in per_fault.values())
    print(f"malformed trees: {clear}/{cfg.malformed} refused with a clear error", flush=True)
    return {
        "trees": cfg.malformed,
        "clear_errors": clear,
        "per_fault": per_fault,
        "unclear": unclear,
    }


def run(cfg: FuzzConfig) -> dict:
    if cfg.trees < 1 or cfg.malformed < 0 or cfg.batch < 1 or not 1 <= cfg.max_depth:
        raise SystemExit("fuzz: trees and batch must be >= 1, malformed >= 0, max_depth >= 1")
    t0 = time.perf_counter()
    rng = np.random.default_rng(cfg.seed)
    table = cf.make_leaf_table(cfg.num_conditions, cfg.num_actions)
    valid = fuzz_valid(cfg, rng, table)
    malformed = fuzz_malformed(cfg, rng, table)
    result = {
        "command": "python experiments/fuzz.py " + " ".join(sys.argv[1:]),
        "config": dataclasses.asdict(cfg),
        "reference": "py_trees 2.6.0",
        "device": jax.devices()[0].device_kind,
        "valid": valid,
        "malformed": malformed,
        "all_ok": valid["agree"] == cfg.trees
        and valid["every_kind_seen"]
        and malformed["clear_errors"] == cfg.malformed,
        "wall_clock_s": round(time.perf_counter() - t0, 1),
    }
    os.makedirs(os.path.dirname(os.path.abspath(cfg.out)), exist_ok=True)
    with open(cfg.out, "w") as f:
        json.dump(result, f, indent=1)
        f.write("\n")
    print(f"all_ok={result['all_ok']}; wrote {cfg.out}", flush=True)
    return result


def main(argv: list[str] | None = None) -> None:
    run(tyro.cli(FuzzConfig, args=argv, description=__doc__))


if __name__ == "__main__":
    main()
