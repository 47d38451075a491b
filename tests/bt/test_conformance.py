"""py_trees 2.6.0 conformance on random trees: every node's status after every tick.

Random trees (seeded, depth <= 5, every node kind, <= 20 nodes) with scripted leaves are ticked
by py_trees and by ebt-jax; statuses, per-leaf call counts and the order of action ticks (a
running hash on the blackboard) must agree on every tick. The 1,000-tree batch runs as one
compiled vmap over stacked programs (the traced path); a few trees also run through the
specialised path (program closed over).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ebt_jax import bt
from ebt_jax.bt.conformance import (
    count_nodes,
    depth,
    make_leaf_table,
    random_script,
    random_spec,
    run_ebt,
    run_py_trees,
    tick_clock,
    to_ebt,
)

NUM_C, NUM_A, MAX_NODES, TICKS = 6, 6, 20, 8
NUM_TREES = 1000


@pytest.fixture(scope="module")
def table():
    return make_leaf_table(NUM_C, NUM_A)


@pytest.fixture(scope="module")
def cases(table):
    """(spec, cond, act, program, py_trees reference) for NUM_TREES random trees."""
    rng = np.random.default_rng(20261214)
    out = []
    with tick_clock() as set_clock:
        for _ in range(NUM_TREES):
            spec = random_spec(rng, NUM_C, NUM_A, MAX_NODES)
            cond, act = random_script(rng, NUM_C, NUM_A, TICKS)
            ref = run_py_trees(spec, cond, act, TICKS, set_clock)
            program = bt.compile(to_ebt(spec, table), max_nodes=MAX_NODES, leaves=table)
            out.append((spec, cond, act, program, ref))
    return out


def _run(program, cond, act, join="auto"):
    """Tick one program TICKS times; statuses [T, N], calls [T, La], trail [T]."""
    return run_ebt(program, cond, act, TICKS, join)


def test_random_trees_cover_every_kind_and_depth(cases):
    kinds = set()
    for _, _, _, program, _ in cases:
        kinds |= set(np.asarray(program.kind)[: program.num_nodes].tolist())
    assert kinds == set(range(1, len(bt.Kind)))
    depths = [depth(spec) for spec, *_ in cases]
    assert max(depths) == 5 and min(depths) >= 1
    assert max(count_nodes(spec) for spec, *_ in cases) <= MAX_NODES


def test_batched_random_trees_match_py_trees(cases):
    programs = bt.stack([c[3] for c in cases])
    conds = jnp.asarray(np.stack([c[1] for c in cases]))
    acts = jnp.asarray(np.stack([c[2] for c in cases]))
    status, calls, trail = jax.jit(jax.vmap(_run))(programs, conds, acts)
    status, calls, trail = np.asarray(status), np.asarray(calls), np.asarray(trail)
    bad = []
    for k, (spec, _, _, program, ref) in enumerate(cases):
        n = program.num_nodes
        if not (
            np.array_equal(status[k, :, :n], ref["status"])
            and np.array_equal(calls[k], ref["calls"])
            and np.array_equal(trail[k], ref["trail"])
        ):
            bad.append((k, spec))
        assert (status[k, :, n:] == 0).all()
    assert not bad, f"{len(bad)} trees differ from py_trees, first: {bad[0]}"


@pytest.mark.parametrize("join", ["stack", "pack"])
@pytest.mark.parametrize("k", range(3))
def test_specialised_path_matches_py_trees(cases, k, join):
    # The largest trees: more than 16 nodes packs statuses into two words.
    largest = sorted(range(len(cases)), key=lambda i: -cases[i][3].num_nodes)
    spec, cond, act, program, ref = cases[largest[k]]
    assert program.num_nodes > 16
    status, calls, trail = jax.jit(lambda c, a: _run(program, c, a, join))(cond, act)
    n = program.num_nodes
    np.testing.assert_array_equal(np.asarray(status)[:, :n], ref["status"], err_msg=str(spec))
    np.testing.assert_array_equal(np.asarray(calls), ref["calls"])
    np.testing.assert_array_equal(np.asarray(trail), ref["trail"])
