"""bt.tick_batch: vmap(tick) semantics, but a leaf is computed only when some element ticks it."""

import jax
import jax.extend
import jax.numpy as jnp
import numpy as np
import py_trees
import pytest
from jax import lax

from ebt_jax import bt
from ebt_jax.bt.conformance import (
    make_blackboard,
    make_leaf_table,
    random_script,
    random_spec,
    run_py_trees,
    to_ebt,
)

NUM_C, NUM_A, MAX_NODES, TICKS, BATCH = 6, 6, 20, 8, 5


def _init_batch(program, batch):
    return jax.vmap(lambda _: bt.init(program))(jnp.arange(batch))


@pytest.mark.parametrize("compact", [None, 2, (1, 3)])
def test_tick_batch_matches_py_trees_on_random_trees(compact):
    """compact=2 of 5 copies: actions run skipped, gathered (1-2 copies) or whole (3-5);
    compact=(1, 3): gathered into 1 (1 copy) or 3 (2-3 copies), or whole (4-5)."""
    rng = np.random.default_rng(20261215)
    table = make_leaf_table(NUM_C, NUM_A)
    mp = pytest.MonkeyPatch()
    checked = 0
    try:
        for _ in range(6):
            spec = random_spec(rng, NUM_C, NUM_A, MAX_NODES)
            scripts = [random_script(rng, NUM_C, NUM_A, TICKS) for _ in range(BATCH)]
            program = bt.compile(to_ebt(spec, table), max_nodes=MAX_NODES, leaves=table)
            bbs = jax.tree.map(
                lambda *xs: jnp.stack(xs), *[make_blackboard(c, a) for c, a in scripts]
            )

            def body(carry, t, program=program):
                state, b = carry
                b = dict(b, t=jnp.full((BATCH,), t, jnp.int32))
                _, state, b, trace = bt.tick_batch(program, state, b, compact=compact)
                return (state, b), (trace.status, b["calls"], b["trail"])

            run = jax.jit(lambda s, b, body=body: lax.scan(body, (s, b), jnp.arange(TICKS))[1])
            status, calls, trail = (np.asarray(x) for x in run(_init_batch(program, BATCH), bbs))
            n = program.num_nodes
            for e, (cond, act) in enumerate(scripts):
                ref = run_py_trees(
                    spec,
                    cond,
                    act,
                    TICKS,
                    lambda clock: mp.setattr(py_trees.decorators, "time", clock),
                )
                np.testing.assert_array_equal(status[:, e, :n], ref["status"], err_msg=str(spec))
                np.testing.assert_array_equal(calls[:, e], ref["calls"])
                np.testing.assert_array_equal(trail[:, e], ref["trail"])
                checked += 1
    finally:
        mp.undo()
    assert checked == 6 * BATCH


def _guarded_tree(calls=None):
    """Fallback [ready?, Expensive]: Expensive runs only where ready? fails."""

    def expensive(b):
        if calls is not None:
            jax.debug.callback(lambda: calls.append(1))
        return jnp.int8(bt.Status.SUCCESS), dict(b, x=jnp.sin(b["x"]) + 1.0)

    return bt.Fallback(
        "sel", [bt.Condition("ready?", lambda b: b["ready"]), bt.Action("Expensive", expensive)]
    )


def _bbs(ready):
    ready = jnp.asarray(ready)
    return {"ready": ready, "x": jnp.arange(ready.shape[0], dtype=jnp.float32)}


def _primitive_sites(jaxpr, name, inside_cond=False):
    """(count at this level or in non-cond sub-jaxprs, count inside cond branches) of `name`."""
    outside, inside = 0, 0
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == name:
            if inside_cond:
                inside += 1
            else:
                outside += 1
        for sub in jax.extend.core.jaxprs_in_params(eqn.params):
            o, i = _primitive_sites(sub, name, inside_cond or eqn.primitive.name == "cond")
            outside, inside = outside + o, inside + i
    return outside, inside


def test_expensive_leaf_sits_inside_a_cond_in_the_compiled_tick():
    example = {"ready": jnp.bool_(True), "x": jnp.float32(0)}
    program = bt.compile(_guarded_tree(), example_blackboard=example)
    state, bbs = _init_batch(program, 4), _bbs([True, False, True, True])
    batched = jax.make_jaxpr(lambda s, b: bt.tick_batch(program, s, b))(state, bbs).jaxpr
    assert _primitive_sites(batched, "sin") == (0, 1)
    # Negative control: under plain vmap the leaf runs outside any cond (a select).
    plain = jax.make_jaxpr(jax.vmap(lambda s, b: bt.tick(program, s, b)))(state, bbs).jaxpr
    assert _primitive_sites(plain, "sin")[0] == 1


def test_expensive_leaf_does_not_run_when_no_element_ticks_it():
    calls = []
    example = {"ready": jnp.bool_(True), "x": jnp.float32(0)}
    program = bt.compile(_guarded_tree(calls), example_blackboard=example)
    calls.clear()  # validation traced the leaf; count runs from here
    batched = jax.jit(lambda s, b: bt.tick_batch(program, s, b))
    plain = jax.jit(jax.vmap(lambda s, b: bt.tick(program, s, b)))
    state = _init_batch(program, 4)
    _, _, out, trace = batched(state, _bbs([True] * 4))
    jax.effects_barrier()
    assert calls == [] and not bool(trace.ticked[:, 2].any())
    np.testing.assert_array_equal(out["x"], [0.0, 1.0, 2.0, 3.0])
    _, _, out, trace = batched(state, _bbs([True, False, True, True]))
    jax.effects_barrier()
    assert len(calls) >= 1
    np.testing.assert_allclose(out["x"], [0.0, np.sin(1.0) + 1.0, 2.0, 3.0], rtol=1e-6)
    np.testing.assert_array_equal(trace.ticked[:, 2], [False, True, False, False])
    calls.clear()
    plain(state, _bbs([True] * 4))
    jax.effects_barrier()
    assert len(calls) >= 1  # plain vmap runs it although no element ticks it


def _sin_shapes(program, state, compact) -> list[tuple[int, ...]]:
    """The batch shapes the guarded tree's expensive action (its ``sin``) is traced at, sorted:
    one per branch the compacted tick can take."""
    jaxpr = jax.make_jaxpr(lambda s, b: bt.tick_batch(program, s, b, compact=compact))(
        state, _bbs([True] * 6)
    ).jaxpr
    shapes = []

    def visit(jx):
        for eqn in jx.eqns:
            if eqn.primitive.name == "sin":
                shapes.append(tuple(eqn.outvars[0].aval.shape))
            for sub in jax.extend.core.jaxprs_in_params(eqn.params):
                visit(sub)

    visit(jaxpr)
    return sorted(shapes)


def test_compact_runs_an_action_on_the_gathered_copies_only():
    example = {"ready": jnp.bool_(True), "x": jnp.float32(0)}
    program = bt.compile(_guarded_tree(), example_blackboard=example)
    state = _init_batch(program, 6)
    gathered = jax.jit(lambda s, b: bt.tick_batch(program, s, b, compact=2))
    # the gathered branch and the whole-batch branch
    assert _sin_shapes(program, state, compact=2) == [(2,), (6,)]
    x = np.arange(6, dtype=np.float32)
    for ready in ([True] * 6, [True, False, True, True, True, True], [False, True, False] * 2,
                  [False] * 6):  # fmt: skip
        _, _, out, trace = gathered(state, _bbs(ready))
        expected = np.where(ready, x, np.sin(x) + 1.0)
        np.testing.assert_allclose(out["x"], expected, rtol=1e-6)
        np.testing.assert_array_equal(trace.ticked[:, 2], ~np.asarray(ready))
    with pytest.raises(ValueError, match="compact must be a positive int"):
        bt.tick_batch(program, state, _bbs([True] * 6), compact=0)
    with pytest.raises(ValueError, match="compact must be a positive int"):
        bt.tick_batch(program, state, _bbs([True] * 6), compact=(2, 0))


def test_compact_sizes_gather_into_the_smallest_that_holds_the_ticking_copies():
    example = {"ready": jnp.bool_(True), "x": jnp.float32(0)}
    program = bt.compile(_guarded_tree(), example_blackboard=example)
    state = _init_batch(program, 6)
    # 6 is the batch itself (never gathered); the sizes are sorted
    tiers = (4, 1, 6)
    assert _sin_shapes(program, state, compact=tiers) == [(1,), (4,), (6,)]
    calls = []

    def counted_expensive(b):
        # a callback of a batched value runs once per row of the batch it is vmapped over
        jax.debug.callback(lambda _: calls.append(1), b["x"])
        return jnp.int8(bt.Status.SUCCESS), dict(b, x=jnp.sin(b["x"]) + 1.0)

    counted = bt.compile(
        bt.Fallback(
            "sel",
            [
                bt.Condition("ready?", lambda b: b["ready"]),
                bt.Action("Expensive", counted_expensive),
            ],
        ),
        example_blackboard=example,
    )
    gathered = jax.jit(lambda s, b: bt.tick_batch(counted, s, b, compact=tiers))
    x = np.arange(6, dtype=np.float32)
    # copies ticking the action -> rows it runs on (its callback runs once per row)
    for ticking, rows in ((0, 0), (1, 1), (2, 4), (4, 4), (5, 6), (6, 6)):
        ready = np.arange(6) >= ticking  # the first `ticking` copies tick the action
        calls.clear()
        _, _, out, trace = gathered(state, _bbs(list(ready)))
        jax.effects_barrier()
        assert len(calls) == rows, (ticking, len(calls))
        np.testing.assert_allclose(out["x"], np.where(ready, x, np.sin(x) + 1.0), rtol=1e-6)
        np.testing.assert_array_equal(trace.ticked[:, 2], ~ready)


def test_tick_batch_equals_vmap_tick_on_the_fig3_demo():
    from ebt_jax.agents.ebt.demo import fig3_tree, stub_blackboard, stub_leaves

    program = bt.compile(fig3_tree(stub_leaves()), example_blackboard=stub_blackboard())
    bbs = jax.vmap(stub_blackboard)(jnp.linspace(0.0, 3.0, 7))
    s1 = s2 = _init_batch(program, 7)
    b1 = b2 = bbs
    plain = jax.jit(jax.vmap(lambda s, b: bt.tick(program, s, b)))
    batched = jax.jit(lambda s, b: bt.tick_batch(program, s, b))
    for _ in range(12):
        r1, s1, b1, t1 = plain(s1, b1)
        r2, s2, b2, t2 = batched(s2, b2)
        for x, y in zip(
            jax.tree.leaves((r1, s1, b1, t1)), jax.tree.leaves((r2, s2, b2, t2)), strict=True
        ):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_masked_elements_are_not_ticked():
    example = {"ready": jnp.bool_(True), "x": jnp.float32(0)}
    program = bt.compile(_guarded_tree(), example_blackboard=example)
    state = _init_batch(program, 3)
    mask = jnp.array([True, False, True])
    root, new_state, out, trace = jax.jit(lambda s, b, m: bt.tick_batch(program, s, b, m))(
        state, _bbs([False, False, True]), mask
    )
    np.testing.assert_array_equal(trace.ticked[1], np.zeros(3, bool))
    np.testing.assert_array_equal(new_state.status[1], state.status[1])
    np.testing.assert_array_equal(trace.acted, [2, -1, -1])
    np.testing.assert_array_equal(root, [bt.Status.SUCCESS, bt.Status.INVALID, bt.Status.SUCCESS])
    np.testing.assert_allclose(out["x"], [1.0, 1.0, 2.0])


def test_tick_batch_rejects_bad_inputs():
    example = {"ready": jnp.bool_(True), "x": jnp.float32(0)}
    program = bt.compile(_guarded_tree(), example_blackboard=example)
    state = _init_batch(program, 3)
    with pytest.raises(ValueError, match="leading batch axis of 3"):
        bt.tick_batch(program, state, {"ready": jnp.ones(3, bool), "x": jnp.float32(0)})
    with pytest.raises(ValueError, match=r"expected \(B, 3\)"):
        bt.tick_batch(program, bt.init(program), _bbs([True] * 3))
    with pytest.raises(ValueError, match="mask must have shape"):
        bt.tick_batch(program, state, _bbs([True] * 3), jnp.ones(2, bool))
    with pytest.raises(ValueError, match=r"2 stacked programs for a batch of 3"):
        bt.tick_batch(bt.stack([program, program]), state, _bbs([True] * 3))
    # a traced program (one structure for the batch) ticks as the concrete one
    traced = jax.jit(bt.tick_batch)(program, state, _bbs([True, False, True]))
    concrete = bt.tick_batch(program, state, _bbs([True, False, True]))
    for a, b in zip(jax.tree.leaves(traced), jax.tree.leaves(concrete), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_ends_its_tick_follows_what_a_status_makes_each_ancestor_tick_next():
    def act(name):
        return bt.Action(name, lambda b: (jnp.int8(bt.Status.RUNNING), b))

    cond = bt.Condition("c", lambda b: b > 0)
    ok = (bt.Status.SUCCESS, bt.Status.RUNNING)

    def ends(tree, returns=ok):
        return bt.ends_its_tick(bt.compile(tree), "m", returns)

    # last child of a Sequence, anywhere in a Selector (it never fails): nothing after it
    assert ends(bt.Sequence("s", [cond, act("m")]))
    assert ends(bt.Selector("f", [bt.Sequence("s", [cond, act("m")]), act("x")]))
    # a Sequence goes on after its SUCCESS, a Selector after a FAILURE it may return
    assert not ends(bt.Sequence("s", [act("m"), act("x")]))
    assert ends(bt.Sequence("s", [act("m"), act("x")]), (bt.Status.RUNNING,))
    assert not ends(bt.Selector("f", [act("m"), act("x")]), (bt.Status.FAILURE,))
    # a Parallel ticks its other children; a decorator may turn the status
    assert not ends(bt.Parallel("p", [act("m"), act("x")]))
    assert not ends(bt.Sequence("s", [bt.Inverter("i", act("m")), act("x")]))
    # every node of the leaf counts; a leaf the program does not have: False
    assert not ends(bt.Sequence("s", [cond, bt.Selector("f", [act("m")]), act("m2")]))
    assert not bt.ends_its_tick(bt.compile(bt.Sequence("s", [cond, act("x")])), "m", ok)


def test_map_masked_computes_only_where_masked_whole_or_gathered():
    x = jnp.arange(6.0)
    mask = jnp.array([True, False, True, False, False, False])
    fn = jax.jit(
        lambda m, compact: bt.map_masked(lambda v: v * 10, m, x, -x, compact), static_argnums=1
    )
    want = np.where(np.asarray(mask), np.asarray(x) * 10, -np.asarray(x))
    for compact in ((), (2,), (1, 3)):
        np.testing.assert_array_equal(fn(mask, compact), want)  # 2 elements: gathered or whole
        np.testing.assert_array_equal(fn(jnp.zeros(6, bool), compact), -np.asarray(x))
    np.testing.assert_array_equal(bt.map_masked(lambda v: v + 1, True, x, x), np.asarray(x) + 1)
