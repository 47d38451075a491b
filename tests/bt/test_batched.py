"""Compiled, batched and structure-as-data ticks give the same results as unbatched ticks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax

from ebt_jax import bt
from ebt_jax.agents.ebt.demo import fig3_tree, stub_blackboard, stub_leaves
from ebt_jax.agents.ebt.tree import ACTIONS, CONDITIONS

TICKS = 8
# One compiled traced tick for every program of the same shapes (structure is data).
TRACED_TICK = jax.jit(bt.tick)


@pytest.fixture(scope="module")
def fig3():
    return bt.compile(fig3_tree(stub_leaves()), example_blackboard=stub_blackboard())


@pytest.fixture(scope="module")
def fig3_step(fig3):
    """The specialised (program closed over) tick, compiled once for the module."""
    return jax.jit(lambda s, b: bt.tick(fig3, s, b))


def _assert_tree_equal(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def _loop(step, state, bb, ticks=TICKS):
    out = []
    for _ in range(ticks):
        root, state, bb, trace = step(state, bb)
        out.append((root, trace, bb))
    return out


def test_jit_and_eager_ticks_agree(fig3, fig3_step):
    bb = stub_blackboard()
    eager = _loop(lambda s, b: bt.tick(fig3, s, b), bt.init(fig3), bb, ticks=3)
    closed = _loop(fig3_step, bt.init(fig3), bb, ticks=3)
    traced = _loop(lambda s, b: TRACED_TICK(fig3, s, b), bt.init(fig3), bb, ticks=3)
    _assert_tree_equal(eager, closed)
    _assert_tree_equal(eager, traced)
    statuses = {tuple(np.asarray(t.status)) for _, t, _ in eager}
    assert len(statuses) > 1  # the statuses do change over ticks


@pytest.mark.parametrize("batch", [1, 7, 4096])
def test_vmap_over_blackboards_matches_unbatched(fig3, fig3_step, batch):
    offsets = jnp.linspace(0.0, 3.0, batch)
    bbs = jax.vmap(stub_blackboard)(offsets)
    states = jax.vmap(lambda _: bt.init(fig3))(jnp.arange(batch))
    batched = _loop(jax.jit(jax.vmap(lambda s, b: bt.tick(fig3, s, b))), states, bbs)
    for env in sorted({0, batch // 2, batch - 1}):
        alone = _loop(fig3_step, bt.init(fig3), stub_blackboard(float(offsets[env])))
        _assert_tree_equal(jax.tree.map(lambda x, e=env: x[e], batched), alone)


def test_scan_stacks_traces(fig3, fig3_step):
    step = fig3_step

    def body(carry, _):
        root, state, bb, trace = bt.tick(fig3, *carry)
        return (state, bb), (root, trace)

    _, (roots, traces) = jax.jit(lambda s, b: lax.scan(body, (s, b), None, length=TICKS))(
        bt.init(fig3), stub_blackboard()
    )
    assert traces.status.shape == (TICKS, fig3.max_nodes) and traces.status.dtype == jnp.int8
    assert traces.ticked.shape == (TICKS, fig3.max_nodes) and traces.acted.shape == (TICKS,)
    looped = _loop(step, bt.init(fig3), stub_blackboard())
    for t, (root, trace, _) in enumerate(looped):
        np.testing.assert_array_equal(traces.status[t], trace.status)
        np.testing.assert_array_equal(traces.ticked[t], trace.ticked)
        assert int(traces.acted[t]) == int(trace.acted) and int(roots[t]) == int(root)
    names = [fig3.node_names[int(a)] for a in traces.acted if int(a) >= 0]
    assert "SafeMoveTo" in names and "GetLk" in names


def _variants():
    """Different structures over the Fig. 3 leaf table."""
    lv = stub_leaves()
    c = {n: bt.Condition(n, lv[n]) for n in CONDITIONS}
    a = {n: bt.Action(n, lv[n]) for n in ACTIONS}
    table = bt.LeafTable([*c.values(), *a.values()])
    fig3 = fig3_tree(lv)
    flat = bt.Sequence(
        "flat",
        [
            bt.Fallback("g", [c["LkGraph?"], a["CompLkGraph"]]),
            bt.Fallback("sg", [c["NotReadyForSG?"], a["SafeGetSG"]]),
            bt.Retry("retry", a["SafeMoveTo"], 2),
        ],
        memory=True,
    )
    par = bt.Parallel(
        "par",
        [
            bt.Inverter("inv", c["Done?"]),
            bt.Sequence("lk", [c["LkClose?"], a["GetLk"]], memory=False),
            bt.Sequence("mv", [a["SafeGetSG"], bt.Repeat("rep", a["SafeMoveTo"], 3)], memory=True),
        ],
        bt.SuccessOnOne(),
    )
    single = bt.Timeout("t", a["SafeMoveTo"], 2)
    return table, [fig3, flat, par, single]


def test_stacked_programs_vmap_matches_each_alone():
    table, trees = _variants()
    programs = [bt.compile(t, max_nodes=20, leaves=table) for t in trees]
    stacked = bt.stack(programs)
    assert stacked.kind.shape == (len(trees), 20)
    bbs = jax.vmap(stub_blackboard)(jnp.linspace(0.0, 1.0, len(trees)))
    states = jax.vmap(bt.init)(stacked)
    step = jax.jit(jax.vmap(bt.tick))
    batched = _loop(lambda s, b: step(stacked, s, b), states, bbs)
    for k, program in enumerate(programs):
        alone = _loop(
            lambda s, b, p=program: TRACED_TICK(p, s, b),
            bt.init(program),
            jax.tree.map(lambda x, k=k: x[k], bbs),
        )
        _assert_tree_equal(jax.tree.map(lambda x, k=k: x[k], batched), alone)
        assert tuple(bt.index(stacked, k).node_names) == tuple(program.node_names)


def test_no_recompilation_when_only_structure_changes():
    table, trees = _variants()
    programs = [bt.compile(t, max_nodes=20, leaves=table) for t in trees]
    traces = []

    def counted(program, state, bb):
        traces.append(1)
        return bt.tick(program, state, bb)

    step = jax.jit(counted)
    bb = stub_blackboard()
    for program in programs:
        root, *_ = step(program, bt.init(program), bb)
        jax.block_until_ready(root)
    assert len(traces) == 1
    if hasattr(step, "_cache_size"):  # private jax API: a second check where it exists
        assert step._cache_size() == 1


def test_unticked_leaf_never_changes_blackboard():
    def write(b):
        return jnp.int8(bt.Status.SUCCESS), {"x": b["x"] + 100}

    tree = bt.Fallback("sel", [bt.Condition("yes", lambda b: b["x"] >= 0), bt.Action("w", write)])
    program = bt.compile(tree, example_blackboard={"x": jnp.int32(0)})
    bbs = {"x": jnp.array([0, -1, 5, -7], jnp.int32)}
    states = jax.vmap(lambda _: bt.init(program))(jnp.arange(4))
    specialised = jax.jit(jax.vmap(lambda s, b: bt.tick(program, s, b)))
    traced = jax.jit(jax.vmap(bt.tick, in_axes=(None, 0, 0)))
    for fn in (specialised, lambda s, b: traced(program, s, b)):
        _, _, out, trace = fn(states, bbs)
        np.testing.assert_array_equal(out["x"], [0, 99, 5, 93])
        np.testing.assert_array_equal(trace.ticked[:, 2], [False, True, False, True])
        np.testing.assert_array_equal(trace.acted, [-1, 2, -1, 2])


def test_leaves_see_writes_of_earlier_leaves_in_the_same_tick():
    tree = bt.Sequence(
        "seq",
        [
            bt.Action("SafeGetSG", lambda b: (jnp.int8(bt.Status.SUCCESS), {"sg": b["sg"] + 1})),
            bt.Condition("sg_set?", lambda b: b["sg"] == 1),
        ],
    )
    program = bt.compile(tree, example_blackboard={"sg": jnp.int32(0)})
    root, _, bb, _ = bt.tick(program, bt.init(program), {"sg": jnp.int32(0)})
    assert int(root) == bt.Status.SUCCESS and int(bb["sg"]) == 1
    root, *_ = jax.jit(bt.tick)(program, bt.init(program), {"sg": jnp.int32(0)})
    assert int(root) == bt.Status.SUCCESS


def test_mixed_shape_population_ticks_each_member_as_alone():
    """Different structures (Fig. 3, three others, and two assembled from their encodings with
    leaves reused) as one stacked pytree: under jax.vmap(bt.tick) and under the mixed-shape
    bt.tick_batch, every member's every node status, ticked flags, acting node and blackboard
    on every tick equal its own specialised tick alone."""
    table, trees = _variants()
    programs = [bt.compile(t, max_nodes=20, leaves=table) for t in trees]
    code = bt.encoding(programs[1])
    # the same leaf entry twice: SafeMoveTo under a Sequence after the Retry of SafeMoveTo
    twice = {f: np.asarray(v).copy() for f, v in code.items()}
    n = programs[1].num_nodes
    move = table.index["SafeMoveTo"]
    twice["kind"][n], twice["leaf"][n] = bt.Kind.ACTION, move
    twice["arity"][0] += 1
    programs.append(bt.assemble(**twice, leaves=table))
    assert np.count_nonzero(np.asarray(programs[-1].leaf) == move) == 2
    stacked = bt.stack(programs)
    assert len({tuple(np.asarray(p.parent)) for p in programs}) == len(programs)
    batch = len(programs)
    bbs = jax.vmap(stub_blackboard)(jnp.linspace(0.0, 1.0, batch))
    states = jax.vmap(bt.init)(stacked)
    vmapped = _loop(lambda s, b: jax.jit(jax.vmap(bt.tick))(stacked, s, b), states, bbs)
    batched = _loop(jax.jit(lambda s, b: bt.tick_batch(stacked, s, b, compact=2)), states, bbs)
    for k, program in enumerate(programs):
        alone = _loop(
            jax.jit(lambda s, b, p=program: bt.tick(p, s, b)),
            bt.init(program),
            jax.tree.map(lambda x, k=k: x[k], bbs),
        )
        _assert_tree_equal(jax.tree.map(lambda x, k=k: x[k], vmapped), alone)
        _assert_tree_equal(jax.tree.map(lambda x, k=k: x[k], batched), alone)
    acted = {int(a) for _, tr, _ in batched for a in np.asarray(tr.acted)}
    assert len(acted) > 2  # members act through different nodes
