"""BehaviorTree.CPP XML read back over a leaf table (`bt.read_btcpp_xml`, `bt.read_tree_file`):
the round trip with `bt.to_btcpp_xml`, and a one-line error naming the file for every bad input."""

import os

import jax
import numpy as np
import pytest

from ebt_jax import bt
from ebt_jax.agents.ebt import execute
from ebt_jax.evolve import operators as op

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
EVOLVED_XML = os.path.join(ROOT, "experiments", "results", "evolve_best.xml")
EVOLVED_TXT = os.path.join(ROOT, "experiments", "results", "evolve_best.txt")
# every non-leaf kind with every parameter class the writer distinguishes
ALL_PRIMITIVES = (
    ("SEQUENCE", 0), ("SEQUENCE", 1), ("SELECTOR", 0), ("SELECTOR", 1),
    ("PARALLEL", 0), ("PARALLEL", 1), ("PARALLEL", 2),
    ("INVERTER", 0), ("SUCCESS_IS_RUNNING", 0), ("SUCCESS_IS_FAILURE", 0),
    ("FAILURE_IS_SUCCESS", 0), ("FAILURE_IS_RUNNING", 0), ("RUNNING_IS_FAILURE", 0),
    ("RUNNING_IS_SUCCESS", 0), ("PASS_THROUGH", 0), ("REPEAT", 3), ("RETRY", 2),
    ("REPEAT_UNTIL_N", 2), ("TIMEOUT", 10), ("ONESHOT", 1), ("ONESHOT", 2),
)  # fmt: skip


def _encoding(program):
    return {k: np.asarray(v)[: program.num_nodes] for k, v in bt.encoding(program).items()}


def _one_child_parallels_as_success_on_one(program):
    """The encoding with SuccessOnAll(synchronise) Parallels of one child as SuccessOnOne: the
    same tree (both succeed when the child does), one XML form (success_count 1)."""
    enc = _encoding(program)
    one = (enc["kind"] == bt.Kind.PARALLEL) & (enc["arity"] == 1)
    enc["param"] = np.where(one & (enc["param"] == 2), 0, enc["param"])
    return enc


def test_fig3_round_trips_with_its_names_and_encoding():
    table = execute.structure_table()
    fig3 = execute.fig3_structure()
    xml = bt.to_btcpp_xml(fig3)
    back = bt.read_btcpp_xml(xml, table)
    assert bt.to_btcpp_xml(back) == xml
    assert tuple(back.node_names) == tuple(fig3.node_names)
    for k, v in _encoding(back).items():
        np.testing.assert_array_equal(v, _encoding(fig3)[k])
    assert back.leaves is table and back.max_nodes == fig3.num_nodes


def test_random_trees_of_every_kind_round_trip():
    """Random trees as `ebt-jax evolve` breeds them (repeated leaves included, named "X (2)"),
    drawn from every composite and decorator: XML -> tree -> the same XML and encoding."""
    table = execute.structure_table()
    alphabet = op.Alphabet.of(table, primitives=ALL_PRIMITIVES, max_children=3)
    genomes = op.initial_population(jax.random.PRNGKey(0), alphabet, 16, 48, 0.6)
    kinds = set()
    for i in range(48):
        program = op.to_program(op.host(jax.tree.map(lambda x, i=i: x[i], genomes)), table)
        xml = bt.to_btcpp_xml(program, tree_id="EvolvedTree")
        back = bt.read_btcpp_xml(xml, table, source=f"genome {i}")
        assert bt.to_btcpp_xml(back, tree_id="EvolvedTree") == xml
        assert tuple(back.node_names) == tuple(program.node_names)
        want = _one_child_parallels_as_success_on_one(program)
        for k, v in _encoding(back).items():
            np.testing.assert_array_equal(v, want[k], err_msg=f"genome {i}: {k}")
        kinds |= set(_encoding(program)["kind"].tolist())
    assert len(kinds) >= 12  # the draw reached most kinds, not just a few


def test_the_evolve_commands_file_reads_back():
    program = execute.read_tree(EVOLVED_XML)
    with open(EVOLVED_XML) as f:
        assert bt.to_btcpp_xml(program, tree_id="EvolvedTree") == f.read()
    assert program.num_nodes == bt.complexity(program)["nodes"]


def test_unsynchronised_parallel_is_a_custom_control_node():
    table = execute.structure_table()
    leaves = {leaf.name: leaf.fn for leaf in table.leaves}
    tree = bt.Parallel(
        "both",
        [bt.Action("GetLk", leaves["GetLk"]), bt.Action("SafeMoveTo", leaves["SafeMoveTo"])],
        bt.SuccessOnAll(synchronise=False),
    )
    xml = bt.to_btcpp_xml(bt.compile(tree, leaves=table))
    assert '<Control ID="ParallelSuccessOnAll" name="both">' in xml
    back = bt.read_btcpp_xml(xml, table)
    assert int(np.asarray(back.param)[0]) == 1  # PAR_SUCCESS_ON_ALL, not the synchronised 2


def _xml(body: str) -> str:
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n<root BTCPP_format="4" main_tree_to_execute="T">'
        f'<BehaviorTree ID="T">{body}</BehaviorTree></root>'
    )


MOVE = '<Action ID="SafeMoveTo" name="SafeMoveTo" />'
DONE = '<Condition ID="Done?" name="Done?" />'
DONE2 = '<Condition ID="Done?" name="d2" />'
GET = '<Action ID="GetLk" name="GetLk" />'


@pytest.mark.parametrize(
    "text, message",
    [
        ("<root><BehaviorTree ID='T'><Sequence>", "malformed XML"),
        (_xml(f'<Blackboard name="x">{MOVE}</Blackboard>'), "unknown node kind"),
        (_xml(f'<Decorator ID="Delay" name="d">{MOVE}</Decorator>'), "unknown node kind"),
        (_xml('<Sequence name="s"><Action ID="Fly" name="f" /></Sequence>'), "unknown leaf 'Fly'"),
        (_xml('<Sequence name="s"><Condition ID="GetLk" /></Sequence>'), "is an Action, not a Condition"),
        (_xml(f'<Inverter name="i">{MOVE}{DONE}</Inverter>'), "decorator needs exactly one child, got 2"),
        (_xml('<Inverter name="i" />'), "decorator needs exactly one child, got 0"),
        (_xml(f'<Sequence name="s"><Fallback name="f" />{MOVE}</Sequence>'), "empty composite"),
        (_xml(f'<Decorator ID="Repeat" name="r" n="0">{MOVE}</Decorator>'), "n must be >= 1"),
        (_xml(f'<Decorator ID="Timeout" name="t">{MOVE}</Decorator>'), "needs the attribute ticks="),
        (_xml(f'<Parallel name="p" success_count="2" failure_count="1">{MOVE}{DONE}{DONE2}</Parallel>'), "success_count=2"),
        (_xml(f'<Sequence name="s">{MOVE}<Action ID="GetLk" name="SafeMoveTo" /></Sequence>'), "duplicate node names"),
        (_xml(f"{MOVE}{DONE}"), "exactly one root node, got 2"),
        (_xml(f'<Sequence name="s">{MOVE}{DONE}{GET}</Sequence>'), "node budget of 3"),
    ],
)  # fmt: skip
def test_bad_trees_are_one_line_errors_naming_the_file(tmp_path, text, message):
    path = tmp_path / "mine.xml"
    path.write_text(text)
    with pytest.raises(bt.TreeFileError, match=message) as e:
        bt.read_tree_file(str(path), execute.structure_table(), max_nodes=3)
    assert str(e.value).startswith(f"{path}: ") and "\n" not in str(e.value)


def test_a_text_display_or_a_missing_file_is_refused():
    with pytest.raises(bt.TreeFileError, match="not BehaviorTree.CPP XML") as e:
        execute.read_tree(EVOLVED_TXT)
    assert str(e.value).startswith(EVOLVED_TXT) and "\n" not in str(e.value)
    with pytest.raises(bt.TreeFileError, match="cannot read the tree file"):
        execute.read_tree(os.path.join(ROOT, "no_such_tree.xml"))
    # a tree over the default node budget of a tree file
    leaf = '<Condition ID="Done?" name="d{}" />'
    body = "".join(leaf.format(i) for i in range(execute.MAX_TREE_NODES))
    with pytest.raises(ValueError, match=f"more than the node budget of {execute.MAX_TREE_NODES}"):
        bt.read_btcpp_xml(_xml(f'<Sequence name="s">{body}</Sequence>'), execute.structure_table(),
                          execute.MAX_TREE_NODES)  # fmt: skip


def test_names_default_to_the_id_or_kind():
    xml = _xml(
        f'<ReactiveSequence>{DONE}<Action ID="SafeMoveTo" /><Action ID="SafeMoveTo" /></ReactiveSequence>'
    )
    program = bt.read_btcpp_xml(xml, execute.structure_table())
    assert list(program.node_names) == ["Sequence", "Done?", "SafeMoveTo", "SafeMoveTo (2)"]
    assert int(np.asarray(program.param)[0]) == 0  # reactive: memoryless
