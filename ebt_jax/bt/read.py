"""Trees from text: BehaviorTree.CPP v4 XML, as `bt.to_btcpp_xml` writes it, over a leaf table.

`read_btcpp_xml(text, leaves)` turns the XML into a pre-order encoding (kind, param, leaf,
arity) and `bt.assemble`s it with the XML's node names, so `to_btcpp_xml(read_btcpp_xml(x))`
is `x` for every tree the writer writes (read back by the leaf-table entry in each leaf's
`ID`). Every problem (malformed XML, an unknown node kind or leaf, a leaf of the wrong kind, a
decorator without exactly one child, an empty composite, a bad parameter, duplicate names, a
tree over the node budget) is one `TreeFileError` line naming the source and the node, raised
before anything is compiled.

Only the XML is read. The text displays (`bt.unicode_tree`, `bt.ascii_tree`) leave out the
Parallel policy and the decorators' kinds and parameters, so they do not determine a tree.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from ebt_jax.bt.compiler import (
    KIND_NAMES,
    LEAF_KINDS,
    PAR_SUCCESS_ON_ALL,
    PAR_SUCCESS_ON_ALL_SYNC,
    PAR_SUCCESS_ON_ONE,
    Kind,
    LeafTable,
    Program,
    assemble,
)
from ebt_jax.bt.display import (
    BTCPP_COMPOSITES,
    BTCPP_DECORATORS,
    BTCPP_PARALLEL_UNSYNCHRONISED,
    BTCPP_PORTS,
    DECORATOR_NAMES,
)
from ebt_jax.bt.nodes import Action, Condition, OneShotPolicy

_COMPOSITE_TAGS = {tag: kp for kp, tag in BTCPP_COMPOSITES.items()}
_DECORATOR_TAGS = {tag: k for k, tag in BTCPP_DECORATORS.items()}
_CUSTOM_DECORATORS = {name: k for k, name in DECORATOR_NAMES.items() if k not in BTCPP_DECORATORS}
_LEAF_TAGS = {"Condition": Kind.CONDITION, "Action": Kind.ACTION}
_ONESHOT_POLICIES = {p.name.lower(): int(p) for p in OneShotPolicy}


class TreeFileError(ValueError):
    """A tree file that does not describe a tree over the leaf table (one line: source, node,
    problem)."""


def _known_tags() -> str:
    tags = [*_LEAF_TAGS, *_COMPOSITE_TAGS, "Parallel", *_DECORATOR_TAGS]
    return ", ".join(tags + [f'Decorator ID="{n}"' for n in _CUSTOM_DECORATORS]) + (
        f', Control ID="{BTCPP_PARALLEL_UNSYNCHRONISED}"'
    )


def _count(el: ET.Element, port: str, where: str, fail) -> int:
    raw = el.get(port)
    if raw is None:
        fail(f"{where}: needs the attribute {port}=")
    try:
        value = int(raw)
    except ValueError:
        fail(f"{where}: {port}={raw!r} is not an integer")
    if value < 1:
        fail(f"{where}: {port} must be >= 1, got {value}")
    return value


def read_btcpp_xml(
    text: str, leaves: LeafTable, max_nodes: int | None = None, source: str = "<string>"
) -> Program:
    """The `Program` of BehaviorTree.CPP v4 XML `text` over `leaves` (module doc).

    The tree is `main_tree_to_execute`'s `<BehaviorTree>` (or the only one); leaves are
    `<Condition ID=…>` / `<Action ID=…>` with ID an entry of `leaves` of that kind; a node's
    `name` defaults to its ID or kind. max_nodes: the node budget (None: any size); the program
    has exactly the tree's nodes. source: what error messages name (e.g. the file's path).
    Raises `TreeFileError` (a ValueError) on any problem.
    """
    if not isinstance(leaves, LeafTable):
        raise TypeError(f"read_btcpp_xml: leaves must be a bt.LeafTable, got {leaves!r}")

    def fail(message: str):
        raise TreeFileError(f"{source}: {message}")

    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        fail(f"malformed XML ({e})")
    if root.tag != "root":
        fail(f"the document element is <{root.tag}>, BehaviorTree.CPP's is <root>")
    if root.get("BTCPP_format", "4") != "4":
        fail(f"BTCPP_format={root.get('BTCPP_format')!r}; version 4 is read")
    trees = root.findall("BehaviorTree")
    main = root.get("main_tree_to_execute")
    if main is not None:
        trees = [t for t in trees if t.get("ID") == main]
        if len(trees) != 1:
            fail(f"main_tree_to_execute={main!r} names {len(trees)} <BehaviorTree> elements")
    elif len(trees) != 1:
        fail(f"{len(trees)} <BehaviorTree> elements and no main_tree_to_execute")
    tree = trees[0]
    if len(tree) != 1:
        fail(f"<BehaviorTree ID={tree.get('ID')!r}> needs exactly one root node, got {len(tree)}")

    kind: list[int] = []
    param: list[int] = []
    leaf: list[int] = []
    arity: list[int] = []
    names: list[str | None] = []
    bases: list[str] = []

    def visit(el: ET.Element, path: str) -> None:
        tag, node_id, name = el.tag, el.get("ID"), el.get("name")
        attrs = "".join(f" {a}={v!r}" for a, v in (("ID", node_id), ("name", name)) if v)
        where = f"<{tag}{attrs}> ({path})"
        kids = list(el)
        j, p = -1, 0
        if tag in _LEAF_TAGS:
            k = _LEAF_TAGS[tag]
            if node_id not in leaves.index:
                known = [x.name for x in leaves.leaves]
                fail(f"{where}: unknown leaf {node_id!r}; the leaf table has {known}")
            j = leaves.index[node_id]
            want = Condition if k == Kind.CONDITION else Action
            if not isinstance(leaves.leaves[j], want):
                other = "Action" if k == Kind.CONDITION else "Condition"
                fail(f"{where}: leaf {node_id!r} is an {other}, not a {tag}")
            if kids:
                fail(f"{where}: a leaf has no children, got {len(kids)}")
            base = node_id
        elif (
            tag in _COMPOSITE_TAGS
            or tag == "Parallel"
            or (tag == "Control" and node_id == BTCPP_PARALLEL_UNSYNCHRONISED)
        ):
            if not kids:
                fail(f"{where}: an empty composite (a composite needs at least one child)")
            if tag in _COMPOSITE_TAGS:
                k, p = _COMPOSITE_TAGS[tag]
            elif tag == "Control":
                k, p = Kind.PARALLEL, PAR_SUCCESS_ON_ALL
            else:
                k = Kind.PARALLEL
                success = _count(el, "success_count", where, fail)
                failure = _count(el, "failure_count", where, fail)
                if failure != 1 or success not in (1, len(kids)):
                    fail(
                        f"{where}: success_count={success} failure_count={failure} with "
                        f"{len(kids)} children; py_trees' policies are success_count 1 "
                        f"(SuccessOnOne) or {len(kids)} (SuccessOnAll), failure_count 1"
                    )
                p = PAR_SUCCESS_ON_ONE if success == 1 else PAR_SUCCESS_ON_ALL_SYNC
            base = KIND_NAMES[k]
        elif tag in _DECORATOR_TAGS or (tag == "Decorator" and node_id in _CUSTOM_DECORATORS):
            k = _DECORATOR_TAGS[tag] if tag in _DECORATOR_TAGS else _CUSTOM_DECORATORS[node_id]
            if len(kids) != 1:
                fail(f"{where}: a decorator needs exactly one child, got {len(kids)}")
            if k == Kind.ONESHOT:
                raw = el.get("policy")
                if raw not in _ONESHOT_POLICIES:
                    fail(f"{where}: policy={raw!r}; choose one of {sorted(_ONESHOT_POLICIES)}")
                p = _ONESHOT_POLICIES[raw]
            elif k in BTCPP_PORTS:
                p = _count(el, BTCPP_PORTS[k], where, fail)
            base = KIND_NAMES[k]
        else:
            fail(f"{where}: unknown node kind; known: {_known_tags()}")
        kind.append(int(k))
        param.append(int(p))
        leaf.append(j)
        arity.append(len(kids) if k not in LEAF_KINDS else 0)
        names.append(name)
        bases.append(base)
        for c, child in enumerate(kids):
            visit(child, f"{path} > child {c}")

    visit(tree[0], "root")
    count = len(kind)
    if max_nodes is not None and count > max_nodes:
        fail(f"the tree has {count} nodes, more than the node budget of {max_nodes}")
    given = [n for n in names if n is not None]
    dup = sorted({n for n in given if given.count(n) > 1})
    if dup:
        fail(f"duplicate node names {dup}: every node needs a unique name")
    node_names = _fill_names(names, bases)
    arrays = {"kind": kind, "param": param, "leaf": leaf, "arity": arity}
    try:
        return assemble(
            **{f: np.asarray(v, np.int32) for f, v in arrays.items()},
            leaves=leaves,
            node_names=node_names,
        )
    except ValueError as e:  # not expected after the checks above; still named by file
        fail(str(e))


def _fill_names(names: list[str | None], bases: list[str]) -> list[str]:
    """Names for the nodes without one: their ID or kind, numbered where taken (as
    `bt.assemble` names nodes)."""
    taken = {n for n in names if n is not None}
    out = []
    for n, base in zip(names, bases, strict=True):
        if n is None:
            n, i = base, 1
            while n in taken:
                i += 1
                n = f"{base} ({i})"
            taken.add(n)
        out.append(n)
    return out


def read_tree_file(path: str, leaves: LeafTable, max_nodes: int | None = None) -> Program:
    """`read_btcpp_xml` of the file at `path` (errors name the file). A file that is not XML
    (e.g. a text display) is a `TreeFileError`: only BehaviorTree.CPP XML determines a tree."""
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except OSError as e:
        raise TreeFileError(f"{path}: cannot read the tree file ({e.strerror})") from None
    except UnicodeDecodeError:
        raise TreeFileError(f"{path}: not a UTF-8 text file") from None
    if not text.lstrip().startswith("<"):
        raise TreeFileError(
            f"{path}: not BehaviorTree.CPP XML; trees are read from the XML that "
            f"bt.to_btcpp_xml and `ebt-jax evolve` write (*.xml), not from text displays, "
            f"which leave out Parallel policies and decorator parameters"
        )
    return read_btcpp_xml(text, leaves, max_nodes, source=path)


__all__ = ["TreeFileError", "read_btcpp_xml", "read_tree_file"]
