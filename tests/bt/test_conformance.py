"""py_trees 2.6.0 conformance on random trees: every node's status after every tick.

Random trees (seeded, depth <= 5, every node kind, <= 20 nodes) with scripted leaves are ticked
by py_trees and by ebt-jax; statuses, per-leaf call counts and the order of action ticks (a
running hash on the blackboard) must agree on every tick. The 1,000-tree batch runs as one
compiled vmap over stacked programs (the traced path); a few trees also run through the
specialised path (program closed over).
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import py_trees
import pytest
from jax import lax

from ebt_jax import bt
from ebt_jax.bt import runtime
from ebt_jax.bt.conformance import (
    count_nodes,
    depth,
    make_blackboard,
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


def _run(program, cond, act, join="auto", packed=False):
    """Tick one program TICKS times; statuses [T, N], calls [T, La], trail [T]."""
    return run_ebt(program, cond, act, TICKS, join, packed)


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


@pytest.mark.parametrize("join", ["stack", "pack", "pack_split", "pack_shared"])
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


@pytest.mark.parametrize("join", ["stack", "pack_split"])
def test_packed_state_matches_py_trees(cases, join):
    """A state carried packed (`bt.pack_state`) ticks as the unpacked one: the specialised path
    on the largest trees (more than one word), the traced path on a vmapped batch."""
    largest = sorted(range(len(cases)), key=lambda i: -cases[i][3].num_nodes)[:2]
    for k in largest:
        spec, cond, act, program, ref = cases[k]
        run = jax.jit(functools.partial(_run, program, join=join, packed=True))
        status, calls, trail = run(cond, act)
        n = program.num_nodes
        np.testing.assert_array_equal(np.asarray(status)[:, :n], ref["status"], err_msg=str(spec))
        np.testing.assert_array_equal(np.asarray(calls), ref["calls"])
        np.testing.assert_array_equal(np.asarray(trail), ref["trail"])
    some = cases[:: len(cases) // 50]
    programs = bt.stack([c[3] for c in some])
    conds, acts = (jnp.asarray(np.stack([c[i] for c in some])) for i in (1, 2))
    run = jax.vmap(lambda p, c, a: _run(p, c, a, join, True))
    status = np.asarray(jax.jit(run)(programs, conds, acts)[0])
    for k, (spec, _, _, program, ref) in enumerate(some):
        np.testing.assert_array_equal(status[k, :, : program.num_nodes], ref["status"], str(spec))


@pytest.mark.parametrize("max_nodes", [1, 5, 20, 127, 128, 1000])
def test_pack_state_round_trips(max_nodes):
    """pack_state / unpack_state keep every status and cursor (entries 2 + cursor bits wide,
    several to a word) over leading axes; a state with the wrong number of words is refused."""
    rng = np.random.default_rng(max_nodes)
    shape = (3, 2, max_nodes)
    state = bt.TreeState(
        status=jnp.asarray(rng.integers(0, 4, shape), jnp.int8),
        cursor=jnp.asarray(rng.integers(0, max_nodes, shape), runtime.cursor_dtype(max_nodes)),
        count=jnp.asarray(rng.integers(0, 9, shape), jnp.int32),
    )
    packed = bt.pack_state(state)
    bits = 2 + max(1, max_nodes.bit_length())
    assert len(packed.words) == -(-max_nodes // (32 // bits))
    assert all(w.shape == (3, 2) and w.dtype == jnp.uint32 for w in packed.words)
    back = bt.unpack_state(packed)
    for name in ("status", "cursor", "count"):
        np.testing.assert_array_equal(getattr(back, name), getattr(state, name))
        assert getattr(back, name).dtype == getattr(state, name).dtype
    with pytest.raises(ValueError, match="words"):
        bt.unpack_state(packed.replace(words=packed.words + (packed.words[0],)))
    with pytest.raises(ValueError, match="uint32"):
        bt.unpack_state(packed.replace(words=tuple(w.astype(jnp.int32) for w in packed.words)))


def test_packed_state_through_tick_batch(cases):
    """tick_batch takes and returns a packed state, with the unpacked state's results."""
    spec, cond, act, program, _ = max(cases, key=lambda c: c[3].num_nodes)
    B = 4
    bbs = jax.vmap(lambda _: make_blackboard(cond, act))(jnp.arange(B))
    bbs = dict(bbs, t=jnp.zeros((B,), jnp.int32))
    states = jax.vmap(lambda _: bt.init(program))(jnp.arange(B))
    mask = jnp.asarray([True, False, True, True])
    root, new, _, trace = bt.tick_batch(program, states, bbs, mask=mask)
    root_p, new_p, _, trace_p = bt.tick_batch(program, bt.pack_state(states), bbs, mask=mask)
    assert isinstance(new_p, bt.PackedTreeState)
    np.testing.assert_array_equal(root_p, root)
    np.testing.assert_array_equal(trace_p.status, trace.status)
    np.testing.assert_array_equal(bt.unpack_state(new_p).cursor, new.cursor)


def test_pack_split_puts_the_packed_words_behind_a_barrier(cases):
    """The join modes differ only in the program handed to XLA: pack_split's words pass an
    optimisation barrier (which XLA keeps through GPU fusion), pack's do not."""
    _, cond, act, program, _ = max(cases, key=lambda case: case[3].num_nodes)

    def lowered(join):
        return jax.jit(lambda c, a: _run(program, c, a, join)).lower(cond, act).as_text()

    assert "optimization_barrier" in lowered("pack_split")
    assert "optimization_barrier" not in lowered("pack")
    # pack_shared: the status and cursor vectors come out of one barrier'd set of words, so the
    # tick has one barrier fewer than pack_split's (status, cursor and ticked flags: three)
    split, shared = lowered("pack_split"), lowered("pack_shared")
    assert split.count("optimization_barrier") == shared.count("optimization_barrier") + 1


def test_pack_shared_joins_separately_when_an_entry_outgrows_a_word(cases):
    """A shared entry is 2 status bits and the cursor's bits: past 32 bits it cannot be packed,
    and the two vectors are joined apart (the same values as stacking them)."""
    program = max(cases, key=lambda case: case[3].num_nodes)[3]
    store = runtime._Static(program, join="pack_shared")
    n = store.size
    status = [jnp.int8(i % 4) for i in range(n)]
    cursor = [jnp.int32((7 * i) % n) for i in range(n)]
    s_base, c_base = jnp.zeros(n, jnp.int8), jnp.zeros(n, jnp.int32)
    s_items, c_items = store.split(s_base), store.split(c_base)
    for cursor_bits in (max(1, n.bit_length()), 31):
        got_s, got_c = store.join_status_cursor(
            (status, s_base, s_items, jnp.int8), (cursor, c_base, c_items, jnp.int32), cursor_bits
        )
        np.testing.assert_array_equal(got_s, np.arange(n) % 4)
        np.testing.assert_array_equal(got_c, (7 * np.arange(n)) % n)
    with pytest.raises(ValueError, match="1 to 32 bits"):
        runtime._pack_unpack(cursor, 33, jnp.int32)


# ---------------------------------------------------------------------------------------------
# Structure as data: random trees (leaves reused) encoded, assembled on device, stacked and
# ticked as one mixed-shape population, against py_trees.

NUM_ENCODED = 150


@pytest.fixture(scope="module")
def encoded_cases(table):
    """(spec, cond, act, compiled program, py_trees reference) with leaves drawn with reuse."""
    rng = np.random.default_rng(20261218)
    out = []
    mp = pytest.MonkeyPatch()
    try:
        for _ in range(NUM_ENCODED):
            spec = random_spec(rng, NUM_C, NUM_A, MAX_NODES, reuse=True)
            cond, _ = random_script(rng, NUM_C, NUM_A, TICKS)
            # an action used by several nodes may be called up to once per node per tick
            _, act = random_script(rng, NUM_C, NUM_A, TICKS * MAX_NODES)
            ref = run_py_trees(
                spec, cond, act, TICKS, lambda clock: mp.setattr(py_trees.decorators, "time", clock)
            )
            program = bt.compile(to_ebt(spec, table), max_nodes=MAX_NODES, leaves=table)
            out.append((spec, cond, act, program, ref))
    finally:
        mp.undo()
    return out


def _stacked_encoding(cases):
    codes = [bt.encoding(c[3]) for c in cases]
    return {f: jnp.asarray(np.stack([e[f] for e in codes])) for f in codes[0]}


def test_encoding_round_trips_on_host_and_device(encoded_cases, table):
    leaf_counts = [
        np.bincount(np.asarray(c[3].leaf)[np.asarray(c[3].leaf) >= 0]).max() for c in encoded_cases
    ]
    assert max(leaf_counts) >= 3  # leaves do repeat
    codes = _stacked_encoding(encoded_cases)
    on_device = jax.jit(lambda e: bt.assemble(**e, leaves=table))(codes)
    for k, (_, _, _, program, _) in enumerate(encoded_cases):
        host = bt.assemble(**bt.encoding(program), leaves=table)
        for f in runtime.c._ARRAY_FIELDS:
            np.testing.assert_array_equal(getattr(host, f), getattr(program, f), err_msg=f)
            np.testing.assert_array_equal(getattr(on_device, f)[k], getattr(program, f))
        assert bt.complexity(host) == bt.complexity(to_ebt(encoded_cases[k][0], table))


@pytest.mark.parametrize("path", ["vmap", "tick_batch"])
def test_device_assembled_population_matches_py_trees(encoded_cases, table, path):
    codes = _stacked_encoding(encoded_cases)
    conds = jnp.asarray(np.stack([c[1] for c in encoded_cases]))
    acts = jnp.asarray(np.stack([c[2] for c in encoded_cases]))

    def run_population(codes, conds, acts):
        programs = bt.assemble(**codes, leaves=table)  # traced: structure as data
        if path == "vmap":
            return jax.vmap(_run)(programs, conds, acts)
        bb = jax.vmap(make_blackboard)(conds, acts)
        batch = conds.shape[0]

        def body(carry, t):
            state, b = carry
            b = dict(b, t=jnp.full((batch,), t, jnp.int32))
            _, state, b, trace = bt.tick_batch(programs, state, b, compact=batch // 8)
            return (state, b), (trace.status, b["calls"], b["trail"])

        return lax.scan(body, (bt.init(programs), bb), jnp.arange(TICKS))[1]

    out = jax.jit(run_population)(codes, conds, acts)
    status, calls, trail = (np.asarray(x) for x in out)
    if path == "tick_batch":  # scan stacks time first
        status, calls, trail = (np.swapaxes(x, 0, 1) for x in (status, calls, trail))
    shapes = {tuple(np.asarray(c[3].parent)) for c in encoded_cases}
    assert len(shapes) > NUM_ENCODED // 2  # a population of many different shapes
    assert len({c[3].num_nodes for c in encoded_cases}) >= 10
    bad = []
    for k, (spec, _, _, program, ref) in enumerate(encoded_cases):
        n = program.num_nodes
        if not (
            np.array_equal(status[k, :, :n], ref["status"])
            and np.array_equal(calls[k], ref["calls"])
            and np.array_equal(trail[k], ref["trail"])
            and (status[k, :, n:] == 0).all()
        ):
            bad.append((k, spec))
    assert not bad, f"{len(bad)} trees differ from py_trees, first: {bad[0]}"


@pytest.mark.parametrize(("backend", "mode"), [("cpu", "stack"), ("gpu", "pack_shared")])
def test_auto_join_is_the_measured_fastest_of_its_backend(monkeypatch, backend, mode):
    """`join="auto"` takes stack on CPU and pack_shared on accelerators (benchmarks/README.md,
    "Tick join mode"); a named mode is kept and an unknown one refused by name."""
    monkeypatch.setattr(runtime.jax, "default_backend", lambda: backend)
    assert runtime.resolve_join("auto") == mode
    assert runtime.resolve_join("pack") == "pack"
    with pytest.raises(ValueError, match="join must be one of"):
        runtime.resolve_join("packed")
