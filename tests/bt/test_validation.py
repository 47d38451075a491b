"""Malformed trees and leaves raise a clear error naming the node, before any tick is traced."""

import jax.numpy as jnp
import pytest

from ebt_jax import bt

BB = {"x": jnp.int32(0), "v": jnp.zeros(3, jnp.float32)}


def ok_cond(name="c"):
    return bt.Condition(name, lambda b: b["x"] > 0)


def ok_act(name="a"):
    return bt.Action(name, lambda b: (jnp.int8(bt.Status.SUCCESS), b))


@pytest.mark.parametrize(
    "tree, match",
    [
        (bt.Sequence("empty_seq", []), "Sequence 'empty_seq'.*at least one child"),
        (bt.Fallback("empty_sel", []), "Fallback 'empty_sel'.*at least one child"),
        (bt.Parallel("empty_par", []), "Parallel 'empty_par'.*at least one child"),
        (bt.Inverter("inv", [ok_cond(), ok_act()]), "Inverter 'inv'.*exactly one child, got 2"),
        (bt.Inverter("inv0", []), "Inverter 'inv0'.*exactly one child, got 0"),
        (bt.Sequence("s", [ok_cond("dup"), ok_act("dup")]), "duplicate node names \\['dup'\\]"),
        (bt.Repeat("rep", ok_act(), 0), "Repeat 'rep'.*n must be an integer >= 1"),
        (bt.Retry("retry", ok_act(), -1), "Retry 'retry'.*n must be"),
        (bt.RepeatUntilNSuccesses("RepN", ok_act(), 0), "RepeatUntilNSuccesses 'RepN'"),
        (bt.Timeout("to", ok_act(), 0), "Timeout 'to'.*ticks must be"),
        (bt.Repeat("rep_f", ok_act(), 1.5), "Repeat 'rep_f'"),
    ],
)
def test_malformed_trees_raise_naming_the_node(tree, match):
    with pytest.raises(ValueError, match=match):
        bt.compile(tree)


def test_unknown_node_kind_is_a_type_error():
    with pytest.raises(TypeError, match="Sequence 'seq'.*not a bt node"):
        bt.compile(bt.Sequence("seq", [ok_cond(), "oops"]))
    with pytest.raises(TypeError, match="unknown node kind"):
        bt.compile(object())


def test_too_many_nodes_for_the_budget():
    tree = bt.Sequence("root", [ok_cond(), ok_act()])
    with pytest.raises(ValueError, match="'root' has 3 nodes, more than max_nodes=2"):
        bt.compile(tree, max_nodes=2)
    assert bt.compile(tree, max_nodes=3).kind.shape == (3,)


@pytest.mark.parametrize(
    "leaf, match",
    [
        (bt.Condition("vec?", lambda b: b["v"] > 0), "Condition 'vec\\?'.*boolean scalar"),
        (bt.Condition("float?", lambda b: b["v"][0]), "Condition 'float\\?'.*boolean scalar"),
        (
            bt.Action("no_tuple", lambda b: jnp.int8(2)),
            "Action 'no_tuple'.*\\(status, blackboard\\)",
        ),
        (
            bt.Action("float_status", lambda b: (jnp.float32(2), b)),
            "Action 'float_status'.*integer scalar",
        ),
        (
            bt.Action("vec_status", lambda b: (jnp.zeros(2, jnp.int8), b)),
            "Action 'vec_status'.*integer scalar",
        ),
        (
            bt.Action("dtype", lambda b: (jnp.int8(2), {**b, "x": b["x"] * 1.5})),
            "Action 'dtype'.*\\['x'\\].*int32\\[\\] to float32\\[\\]",
        ),
        (
            bt.Action("shape", lambda b: (jnp.int8(2), {**b, "v": b["v"][:2]})),
            "Action 'shape'.*\\['v'\\]",
        ),
        (bt.Action("struct", lambda b: (jnp.int8(2), {"x": b["x"]})), "Action 'struct'.*structure"),
        (bt.Action("crash", lambda b: (jnp.int8(2), b["missing"])), "Action 'crash'.*fails"),
    ],
)
def test_bad_leaf_outputs_raise_at_compile_and_init(leaf, match):
    tree = bt.Sequence("root", [ok_cond(), leaf])
    with pytest.raises(TypeError, match=match):
        bt.compile(tree, example_blackboard=BB)
    program = bt.compile(tree)  # without an example, structure only
    with pytest.raises(TypeError, match=match):
        bt.init(program, BB)


def test_good_tree_validates():
    program = bt.compile(bt.Sequence("root", [ok_cond(), ok_act()]), example_blackboard=BB)
    state = bt.init(program, BB)
    assert state.status.shape == (3,) and program.node_names == ("root", "c", "a")


def test_leaf_table_mismatches_are_rejected():
    a = ok_act("a")
    table = bt.LeafTable([a])
    with pytest.raises(ValueError, match="Condition 'c' is not in the leaf table"):
        bt.compile(bt.Sequence("root", [ok_cond(), a]), leaves=table)
    with pytest.raises(ValueError, match="duplicate leaf names"):
        bt.LeafTable([ok_act("a"), ok_act("a")])
    p1 = bt.compile(bt.Sequence("r1", [a]), max_nodes=4, leaves=table)
    p2 = bt.compile(bt.Sequence("r2", [a]), max_nodes=5, leaves=table)
    with pytest.raises(ValueError, match="max_nodes"):
        bt.stack([p1, p2])
    with pytest.raises(ValueError, match="stacked"):
        bt.tick(bt.stack([p1, p1]), bt.init(p1), BB)


def test_oneshot_policy_is_checked_naming_the_node():
    with pytest.raises(ValueError, match="OneShot 'once': policy must be a bt.OneShotPolicy"):
        bt.OneShot("once", ok_act(), 7)


def test_parallel_policy_type_is_checked():
    with pytest.raises(TypeError, match="Parallel 'p'.*policy"):
        bt.Parallel("p", [ok_act()], policy="all")
