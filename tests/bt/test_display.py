"""Text trees, Graphviz dot, py_trees conversion and BehaviorTree.CPP v4 XML."""

import xml.etree.ElementTree as ET

import jax.numpy as jnp
import py_trees
import pytest

from ebt_jax import bt
from ebt_jax.agents.ebt.demo import fig3_tree, run_demo, stub_blackboard, stub_leaves


@pytest.fixture(scope="module")
def fig3():
    program = bt.compile(fig3_tree(stub_leaves()), example_blackboard=stub_blackboard())
    _, _, _, trace = bt.tick(program, bt.init(program), stub_blackboard())
    return program, trace


SMALL = bt.Sequence(
    "root",
    [
        bt.Fallback(
            "sel", [bt.Condition("c?", lambda b: b), bt.Action("a", lambda b: (2, b))], memory=True
        ),
        bt.Inverter("inv", bt.Condition("d?", lambda b: b)),
        bt.Parallel("par", [bt.Action("p", lambda b: (1, b))], bt.SuccessOnOne()),
    ],
    memory=False,
)


def test_unicode_tree_shows_py_trees_symbols_and_statuses():
    program = bt.compile(SMALL)
    status = [1, 2, 3, 2, 0, 3, 2, 1, 1]
    text = bt.unicode_tree(program, status)
    lines = text.splitlines()
    assert lines[0] == "[-] root [*]"
    assert lines[1] == "    {o} sel [✓]"
    assert lines[2] == "        --> c? [✕]"
    assert lines[4] == "    -^- inv [-]"
    assert lines[6] == "    /_/ par [✓]"
    assert len(lines) == program.num_nodes
    assert bt.unicode_tree(program).splitlines()[0] == "[-] root"


def test_ascii_tree_uses_ascii_marks():
    program = bt.compile(SMALL)
    lines = bt.ascii_tree(program, [1, 2, 3, 2, 0, 3, 2, 1, 1]).splitlines()
    assert lines[1] == "    {o} sel [o]" and lines[2] == "        --> c? [x]"
    assert all(ord(ch) < 128 for ch in "".join(lines))


def test_unicode_tree_of_a_fig3_tick(fig3):
    program, trace = fig3
    text = bt.unicode_tree(program, trace.status)
    assert text.splitlines()[0] == "{-} root [*]"
    assert "            {-} FollowLk [*]" in text
    assert "                --> SafeMoveTo [*]" in text
    assert "        --> CompLkGraph [✓]" in text


def test_dot_tree_has_nodes_edges_shapes_and_colours(fig3):
    program, trace = fig3
    dot = bt.dot_tree(program, trace.status)
    assert dot.startswith("digraph behaviour_tree {")
    assert 'n0 [label="root", shape=box, style=filled, fillcolor=lightblue];' in dot
    assert "n0 -> n1;" in dot and "n0 -> n4;" in dot
    assert dot.count("->") == program.num_nodes - 1
    assert 'label="LkGraph?", shape=ellipse' in dot
    assert "octagon" in dot  # fallbacks
    plain = bt.dot_tree(bt.compile(bt.Retry("r", bt.Action("x", lambda b: (2, b)), 3)))
    assert '"r\\n(Retry)"' in plain and "fillcolor" not in plain


def test_to_py_trees_rebuilds_the_structure():
    tree = bt.Sequence(
        "root",
        [
            bt.Fallback("sel", [bt.Condition("c?", lambda b: b)], memory=True),
            bt.Parallel(
                "par", [bt.Action("p", lambda b: (1, b))], bt.SuccessOnAll(synchronise=False)
            ),
            bt.Timeout("to", bt.Action("t", lambda b: (1, b)), 4),
            bt.RepeatUntilNSuccesses("RepN", bt.Action("r", lambda b: (1, b)), 3),
            bt.OneShot(
                "once", bt.Action("o", lambda b: (1, b)), bt.OneShotPolicy.ON_SUCCESSFUL_COMPLETION
            ),
        ],
        memory=True,
    )
    root = bt.to_py_trees(bt.compile(tree))
    assert isinstance(root, py_trees.composites.Sequence) and root.memory and root.name == "root"
    sel, par, to, repn, once = root.children
    assert isinstance(sel, py_trees.composites.Selector) and sel.memory
    assert isinstance(par.policy, py_trees.common.ParallelPolicy.SuccessOnAll)
    assert not par.policy.synchronise
    assert isinstance(to, py_trees.decorators.Timeout) and to.duration == 4.0
    assert repn.num_success == 3 and repn.children[0].name == "r"
    assert once.policy == py_trees.common.OneShotPolicy.ON_SUCCESSFUL_COMPLETION
    assert isinstance(sel.children[0], py_trees.behaviours.Dummy)
    assert [n.name for n in root.iterate()][-1] == "root"


def test_btcpp_v4_xml(fig3):
    program, _ = fig3
    xml = bt.to_btcpp_xml(program)
    root = ET.fromstring(xml)
    assert root.tag == "root" and root.get("BTCPP_format") == "4"
    tree = root.find("BehaviorTree")
    top = tree[0]
    assert top.tag == "Sequence" and top.get("name") == "root"  # memory sequence
    assert [c.tag for c in top] == ["ReactiveFallback", "ReactiveFallback"]
    assert top[0][0].tag == "Condition" and top[0][0].get("ID") == "LkGraph?"
    follow = tree.find(".//Sequence[@name='FollowLk']")
    assert [c.get("name") for c in follow] == ["EnsureSG", "SafeMoveTo"]
    ids = {(el.tag, el.get("ID")) for el in root.find("TreeNodesModel")}
    assert ("Action", "SafeMoveTo") in ids and ("Condition", "Done?") in ids
    custom = bt.to_btcpp_xml(bt.compile(bt.Timeout("to", bt.Action("x", lambda b: (2, b)), 5)))
    el = ET.fromstring(custom).find(".//Decorator")
    assert el.get("ID") == "Timeout" and el.get("ticks") == "5"
    model = ET.fromstring(custom).find("TreeNodesModel/Decorator[@ID='Timeout']/input_port")
    assert model.get("name") == "ticks"


def test_run_demo_prints_tree_at_several_ticks():
    text = run_demo(batch=3, ticks=6)
    assert text.count("{-} root [") == 4
    assert "tick 0: env 0" in text and "SafeMoveTo" in text
    assert "environments reached the goal in 6 ticks" in text


def test_display_rejects_short_status():
    program = bt.compile(SMALL)
    with pytest.raises(ValueError, match="status has 2 entries"):
        bt.unicode_tree(program, jnp.zeros(2, jnp.int8))
