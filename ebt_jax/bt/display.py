"""Views of a compiled program: unicode/ascii text trees with statuses (py_trees look), Graphviz
dot, a py_trees tree, and BehaviorTree.CPP v4 XML (for Groot2)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from ebt_jax.bt.compiler import (
    KIND_NAMES,
    PAR_SUCCESS_ON_ALL,
    PAR_SUCCESS_ON_ALL_SYNC,
    PAR_SUCCESS_ON_ONE,
    Kind,
    Program,
)
from ebt_jax.bt.nodes import OneShotPolicy, Status

UNICODE_MARKS = {
    Status.SUCCESS: "\u2713",
    Status.FAILURE: "\u2715",
    Status.INVALID: "-",
    Status.RUNNING: "*",
}
ASCII_MARKS = {Status.SUCCESS: "o", Status.FAILURE: "x", Status.INVALID: "-", Status.RUNNING: "*"}

# decorator kinds' display names: the compiler's names of every non-composite, non-leaf kind
DECORATOR_NAMES = {
    k: v for k, v in KIND_NAMES.items() if k not in (Kind.SEQUENCE, Kind.SELECTOR, Kind.PARALLEL)
}


class _Tree:
    """Host-side view of one (unstacked) program: kinds, params, children lists."""

    def __init__(self, program: Program):
        kind = np.asarray(program.kind)
        if kind.ndim != 1:
            raise ValueError(
                f"display: program is stacked (shape {kind.shape}); use bt.index(program, i)"
            )
        self.names = list(program.node_names)
        count = len(self.names)
        self.kind = [Kind(int(k)) for k in kind[:count]]
        self.param = [int(p) for p in np.asarray(program.param)[:count]]
        parent = np.asarray(program.parent)[:count]
        self.kids: list[list[int]] = [[] for _ in range(count)]
        self.depth = [0] * count
        for i in range(1, count):
            self.kids[int(parent[i])].append(i)
            self.depth[i] = self.depth[int(parent[i])] + 1
        self.leaf = [int(j) for j in np.asarray(program.leaf)[:count]]
        self.leaves = program.leaves


def _status_list(program: Program, status: Any) -> list[Status] | None:
    if status is None:
        return None
    arr = np.asarray(status).reshape(-1)
    count = len(program.node_names)
    if arr.shape[0] < count:
        raise ValueError(f"status has {arr.shape[0]} entries, the program {count} nodes")
    return [Status(int(s)) for s in arr[:count]]


def _symbol(tree: _Tree, i: int) -> str:
    k, p = tree.kind[i], tree.param[i]
    if k == Kind.SEQUENCE:
        return "{-}" if p else "[-]"
    if k == Kind.SELECTOR:
        return "{o}" if p else "[o]"
    if k == Kind.PARALLEL:
        return "/_/"
    if k in (Kind.CONDITION, Kind.ACTION):
        return "-->"
    return "-^-"


def _text_tree(program: Program, status: Any, marks: Mapping[Status, str]) -> str:
    tree = _Tree(program)
    sts = _status_list(program, status)
    lines = []
    for i, name in enumerate(tree.names):
        line = "    " * tree.depth[i] + f"{_symbol(tree, i)} {name}"
        if sts is not None:
            line += f" [{marks[sts[i]]}]"
        lines.append(line)
    return "\n".join(lines) + "\n"


def unicode_tree(program: Program, status: Any = None) -> str:
    """py_trees-style unicode tree; with `status` (int [>= num_nodes], e.g. `trace.status`) each
    node shows its mark: ✓ SUCCESS, ✕ FAILURE, * RUNNING, - INVALID."""
    return _text_tree(program, status, UNICODE_MARKS)


def ascii_tree(program: Program, status: Any = None) -> str:
    """py_trees-style ascii tree; marks o SUCCESS, x FAILURE, * RUNNING, - INVALID."""
    return _text_tree(program, status, ASCII_MARKS)


_DOT_SHAPES = {
    Kind.SEQUENCE: "box",
    Kind.SELECTOR: "octagon",
    Kind.PARALLEL: "parallelogram",
    Kind.CONDITION: "ellipse",
    Kind.ACTION: "ellipse",
}
_DOT_FILL = {
    Status.SUCCESS: "green",
    Status.FAILURE: "red",
    Status.RUNNING: "lightblue",
    Status.INVALID: "white",
}


def _dot_quote(s: str) -> str:
    escaped = s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return '"' + escaped + '"'


def dot_tree(program: Program, status: Any = None) -> str:
    """Graphviz dot source of the tree (py_trees shapes: Sequence box, Selector octagon,
    Parallel parallelogram, decorators and leaves ellipses); with `status`, nodes are filled
    green/red/blue/white for SUCCESS/FAILURE/RUNNING/INVALID."""
    tree = _Tree(program)
    sts = _status_list(program, status)
    out = ["digraph behaviour_tree {", "  ordering=out;", '  node [fontname="Helvetica"];']
    for i, name in enumerate(tree.names):
        k = tree.kind[i]
        shape = _DOT_SHAPES.get(k, "ellipse")
        label = name
        if k in DECORATOR_NAMES:
            label = f"{name}\n({DECORATOR_NAMES[k]})"
        attrs = [f"label={_dot_quote(label)}", f"shape={shape}"]
        if k == Kind.CONDITION:
            attrs.append("style=dashed")
        if sts is not None:
            attrs += ["style=filled" if k != Kind.CONDITION else 'style="filled,dashed"']
            attrs.append(f"fillcolor={_DOT_FILL[sts[i]]}")
        out.append(f"  n{i} [{', '.join(attrs)}];")
    for i, kids in enumerate(tree.kids):
        for j in kids:
            out.append(f"  n{i} -> n{j};")
    out.append("}")
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------------------------------------
# py_trees


def _py_trees_classes():
    import py_trees

    class RepeatUntilNSuccesses(py_trees.decorators.Decorator):
        """py_trees twin of bt.RepeatUntilNSuccesses: SUCCESS after n child successes."""

        def __init__(self, name: str, child: Any, num_success: int):
            super().__init__(name=name, child=child)
            self.num_success = num_success
            self.success = 0

        def initialise(self) -> None:
            self.success = 0

        def update(self) -> Any:
            if self.decorated.status == py_trees.common.Status.SUCCESS:
                self.success += 1
                if self.success >= self.num_success:
                    return py_trees.common.Status.SUCCESS
            return py_trees.common.Status.RUNNING

    return py_trees, RepeatUntilNSuccesses


def to_py_trees(
    program: Program,
    leaves: Mapping[str, Any] | Callable[[str, bool], Any] | None = None,
) -> Any:
    """The same tree as a `py_trees` tree (root behaviour).

    leaves: py_trees behaviours by leaf name, or a factory `(name, is_condition) -> behaviour`;
    default `py_trees.behaviours.Dummy(name)` placeholders (structure only). Timeout becomes
    py_trees' wall-clock Timeout with duration = ticks seconds (equal at one tick per second);
    RepeatUntilNSuccesses becomes an equivalent py_trees Decorator subclass.
    """
    py_trees, RepN = _py_trees_classes()
    tree = _Tree(program)
    d = py_trees.decorators

    def leaf(i: int) -> Any:
        name = tree.names[i]
        if leaves is None:
            return py_trees.behaviours.Dummy(name)
        if callable(leaves) and not isinstance(leaves, Mapping):
            return leaves(name, tree.kind[i] == Kind.CONDITION)
        if name not in leaves:
            raise KeyError(f"to_py_trees: no behaviour given for leaf {name!r}")
        return leaves[name]

    def build(i: int) -> Any:
        k, p, name = tree.kind[i], tree.param[i], tree.names[i]
        if k in (Kind.CONDITION, Kind.ACTION):
            return leaf(i)
        kids = [build(j) for j in tree.kids[i]]
        if k == Kind.SEQUENCE:
            return py_trees.composites.Sequence(name, memory=bool(p), children=kids)
        if k == Kind.SELECTOR:
            return py_trees.composites.Selector(name, memory=bool(p), children=kids)
        if k == Kind.PARALLEL:
            pol = py_trees.common.ParallelPolicy
            if p == PAR_SUCCESS_ON_ONE:
                policy = pol.SuccessOnOne()
            else:
                policy = pol.SuccessOnAll(synchronise=p == PAR_SUCCESS_ON_ALL_SYNC)
            return py_trees.composites.Parallel(name, policy=policy, children=kids)
        (child,) = kids
        if k == Kind.REPEAT:
            return d.Repeat(name, child, num_success=p)
        if k == Kind.RETRY:
            return d.Retry(name, child, num_failures=p)
        if k == Kind.REPEAT_UNTIL_N:
            return RepN(name, child, num_success=p)
        if k == Kind.TIMEOUT:
            return d.Timeout(name, child, duration=float(p))
        if k == Kind.ONESHOT:
            policy = (
                py_trees.common.OneShotPolicy.ON_COMPLETION
                if p == OneShotPolicy.ON_COMPLETION
                else py_trees.common.OneShotPolicy.ON_SUCCESSFUL_COMPLETION
            )
            return d.OneShot(name, child, policy=policy)
        return getattr(d, DECORATOR_NAMES[k])(name=name, child=child)

    return build(0)


# ---------------------------------------------------------------------------------------------
# BehaviorTree.CPP v4

# BT.CPP v4 built-ins with the same semantics; other decorators are declared custom nodes.
BTCPP_DECORATORS = {
    Kind.INVERTER: "Inverter",
    Kind.FAILURE_IS_SUCCESS: "ForceSuccess",  # BT.CPP ForceSuccess: FAILURE -> SUCCESS
    Kind.SUCCESS_IS_FAILURE: "ForceFailure",  # BT.CPP ForceFailure: SUCCESS -> FAILURE
}
# Sequence / Fallback by memory flag: memory ones resume at the running child (BT.CPP's plain
# Sequence / Fallback), memoryless ones restart every tick (BT.CPP's Reactive*).
BTCPP_COMPOSITES = {
    (Kind.SEQUENCE, 1): "Sequence",
    (Kind.SEQUENCE, 0): "ReactiveSequence",
    (Kind.SELECTOR, 1): "Fallback",
    (Kind.SELECTOR, 0): "ReactiveFallback",
}
# py_trees' SuccessOnAll(synchronise=False) re-ticks children that already succeeded, which
# BT.CPP's Parallel (it skips completed children, i.e. synchronised) does not: a custom control.
BTCPP_PARALLEL_UNSYNCHRONISED = "ParallelSuccessOnAll"
# Custom decorators' port: the parameter's attribute name by kind.
BTCPP_PORTS = {
    Kind.REPEAT: "n",
    Kind.RETRY: "n",
    Kind.REPEAT_UNTIL_N: "n",
    Kind.TIMEOUT: "ticks",
    Kind.ONESHOT: "policy",
}


def to_btcpp_xml(program: Program, tree_id: str = "MainTree") -> str:
    """BehaviorTree.CPP v4 XML (`BTCPP_format="4"`), loadable in Groot2.

    Memory Sequence/Fallback -> Sequence/Fallback, memoryless -> ReactiveSequence/
    ReactiveFallback; Parallel SuccessOnOne -> Parallel success_count="1", SuccessOnAll
    (synchronised) -> Parallel success_count=<children>, both failure_count="1"; SuccessOnAll
    unsynchronised -> the custom control `ParallelSuccessOnAll`; decorators without a BT.CPP
    equivalent of py_trees semantics (Repeat and Retry complete once per tick in py_trees,
    BT.CPP loops inside one tick) are custom nodes declared in TreeNodesModel. Leaves are
    `<Condition ID=…>` / `<Action ID=…>` with ID the leaf-table entry and name the node's
    (leaf names like "LkGraph?" are not XML tags). `bt.read_btcpp_xml` reads it back.
    """
    tree = _Tree(program)
    root = ET.Element("root", BTCPP_format="4", main_tree_to_execute=tree_id)
    main = ET.SubElement(root, "BehaviorTree", ID=tree_id)
    model: dict[tuple[str, str], dict[str, str]] = {}

    def build(parent: ET.Element, i: int) -> None:
        k, p, name = tree.kind[i], tree.param[i], tree.names[i]
        if k in (Kind.CONDITION, Kind.ACTION):
            tag = "Condition" if k == Kind.CONDITION else "Action"
            entry = tree.leaves.leaves[tree.leaf[i]].name
            ET.SubElement(parent, tag, ID=entry, name=name)
            model[(tag, entry)] = {}
            return
        if (k, p) in BTCPP_COMPOSITES:
            el = ET.SubElement(parent, BTCPP_COMPOSITES[(k, p)], name=name)
        elif k == Kind.PARALLEL and p == PAR_SUCCESS_ON_ALL:
            el = ET.SubElement(parent, "Control", ID=BTCPP_PARALLEL_UNSYNCHRONISED, name=name)
            model[("Control", BTCPP_PARALLEL_UNSYNCHRONISED)] = {}
        elif k == Kind.PARALLEL:
            count = len(tree.kids[i])
            success = "1" if p == PAR_SUCCESS_ON_ONE else str(count)
            el = ET.SubElement(
                parent, "Parallel", name=name, success_count=success, failure_count="1"
            )
        elif k in BTCPP_DECORATORS:
            el = ET.SubElement(parent, BTCPP_DECORATORS[k], name=name)
        else:
            custom = DECORATOR_NAMES[k]
            attrs = {"name": name}
            ports: dict[str, str] = {}
            if k in BTCPP_PORTS:
                port = BTCPP_PORTS[k]
                if k == Kind.ONESHOT:
                    attrs[port] = OneShotPolicy(p).name.lower()
                    ports[port] = "string"
                else:
                    attrs[port] = str(p)
                    ports[port] = "int"
            el = ET.SubElement(parent, "Decorator", ID=custom, **attrs)
            model[("Decorator", custom)] = ports
        for j in tree.kids[i]:
            build(el, j)

    build(main, 0)
    nodes_model = ET.SubElement(root, "TreeNodesModel")
    for (tag, node_id), ports in sorted(model.items()):
        el = ET.SubElement(nodes_model, tag, ID=node_id)
        for port, ptype in ports.items():
            ET.SubElement(el, "input_port", name=port, type=ptype)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


__all__ = ["ascii_tree", "dot_tree", "to_btcpp_xml", "to_py_trees", "unicode_tree"]
