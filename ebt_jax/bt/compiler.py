"""Validate a tree and encode it as arrays: node kinds, parameters, subtree ranges, in pre-order.

A `Program` holds numpy arrays of length `max_nodes` (pre-order, padded with NOP nodes) plus a
static `LeafTable` of leaf functions. Two programs over the same leaf table and `max_nodes` have
identical pytree structure and shapes, so they stack (`bt.stack`) and vmap, and `jax.jit` reuses
one compilation for all of them (node names are carried for display only and are not part of a
program's identity).
"""

from __future__ import annotations

import enum
from collections.abc import Sequence as SequenceType
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ebt_jax.bt import nodes as n


class Kind(enum.IntEnum):
    """Node kinds as encoded in `Program.kind`."""

    NOP = 0  # padding beyond the tree's last node
    CONDITION = 1
    ACTION = 2
    SEQUENCE = 3
    SELECTOR = 4
    PARALLEL = 5
    INVERTER = 6
    SUCCESS_IS_RUNNING = 7
    SUCCESS_IS_FAILURE = 8
    FAILURE_IS_SUCCESS = 9
    FAILURE_IS_RUNNING = 10
    RUNNING_IS_FAILURE = 11
    RUNNING_IS_SUCCESS = 12
    PASS_THROUGH = 13
    REPEAT = 14
    RETRY = 15
    REPEAT_UNTIL_N = 16
    TIMEOUT = 17
    ONESHOT = 18


NUM_KINDS = len(Kind)
LEAF_KINDS = (Kind.CONDITION, Kind.ACTION)
COMPOSITE_KINDS = (Kind.SEQUENCE, Kind.SELECTOR, Kind.PARALLEL)
# Decorators that only remap the child's status: kind -> (INVALID, RUNNING, SUCCESS, FAILURE) map.
_I, _R, _S, _F = (int(s) for s in n.Status)
STATUS_MAPS = {
    Kind.INVERTER: (_I, _R, _F, _S),
    Kind.SUCCESS_IS_RUNNING: (_I, _R, _R, _F),
    Kind.SUCCESS_IS_FAILURE: (_I, _R, _F, _F),
    Kind.FAILURE_IS_SUCCESS: (_I, _R, _S, _S),
    Kind.FAILURE_IS_RUNNING: (_I, _R, _S, _R),
    Kind.RUNNING_IS_FAILURE: (_I, _F, _S, _F),
    Kind.RUNNING_IS_SUCCESS: (_I, _S, _S, _F),
    Kind.PASS_THROUGH: (_I, _R, _S, _F),
}
DECORATOR_KINDS = (*STATUS_MAPS, Kind.REPEAT, Kind.RETRY, Kind.REPEAT_UNTIL_N, Kind.TIMEOUT)
DECORATOR_KINDS = (*DECORATOR_KINDS, Kind.ONESHOT)

_CLASS_KIND = {
    n.Condition: Kind.CONDITION,
    n.Action: Kind.ACTION,
    n.Sequence: Kind.SEQUENCE,
    n.Fallback: Kind.SELECTOR,
    n.Parallel: Kind.PARALLEL,
    n.Inverter: Kind.INVERTER,
    n.SuccessIsRunning: Kind.SUCCESS_IS_RUNNING,
    n.SuccessIsFailure: Kind.SUCCESS_IS_FAILURE,
    n.FailureIsSuccess: Kind.FAILURE_IS_SUCCESS,
    n.FailureIsRunning: Kind.FAILURE_IS_RUNNING,
    n.RunningIsFailure: Kind.RUNNING_IS_FAILURE,
    n.RunningIsSuccess: Kind.RUNNING_IS_SUCCESS,
    n.PassThrough: Kind.PASS_THROUGH,
    n.Repeat: Kind.REPEAT,
    n.Retry: Kind.RETRY,
    n.RepeatUntilNSuccesses: Kind.REPEAT_UNTIL_N,
    n.Timeout: Kind.TIMEOUT,
    n.OneShot: Kind.ONESHOT,
}

# Parallel policy parameter.
PAR_SUCCESS_ON_ONE = 0
PAR_SUCCESS_ON_ALL = 1
PAR_SUCCESS_ON_ALL_SYNC = 2

# Schedule step phases.
PHASE_ENTER = 0
PHASE_CLOSE = 1


class LeafTable:
    """Ordered, static table of leaf nodes shared by programs that must stack.

    Leaves are identified by name; a program may use any subset, each at most once.
    """

    def __init__(self, leaves: SequenceType[n.Condition | n.Action]):
        leaves = tuple(leaves)
        names = [leaf.name for leaf in leaves]
        for leaf in leaves:
            if not isinstance(leaf, n.Condition | n.Action):
                raise TypeError(f"LeafTable: {leaf!r} is not a bt.Condition or bt.Action")
        dup = sorted({x for x in names if names.count(x) > 1})
        if dup:
            raise ValueError(f"LeafTable: duplicate leaf names {dup}")
        self.leaves = leaves
        self.index = {leaf.name: i for i, leaf in enumerate(leaves)}

    def __len__(self) -> int:
        return len(self.leaves)

    def __repr__(self) -> str:
        return f"LeafTable({[leaf.name for leaf in self.leaves]})"


class _Names(tuple):
    """Node names, carried for display; equal to any other _Names so they never split a jit cache."""

    def __eq__(self, other: object) -> bool:
        return True if isinstance(other, _Names) else tuple(self) == other

    def __ne__(self, other: object) -> bool:
        return not self.__eq__(other)

    def __hash__(self) -> int:
        return 0


_ARRAY_FIELDS = (
    "kind",
    "parent",
    "parent_kind",
    "end",
    "param",
    "leaf",
    "step_node",
    "step_branch",
)


@jax.tree_util.register_pytree_node_class
class Program:
    """A compiled tree: int32 arrays of shape [max_nodes] (pre-order) and [2 * max_nodes] (schedule).

    kind: Kind per node (NOP for padding); parent: parent index (-1 for the root and padding);
    parent_kind: kind of the parent (NOP for the root); end: subtree end, the subtree of node i
    is [i, end[i]); param: memory flag (Sequence/Fallback), policy (Parallel, OneShot), n (Repeat,
    Retry, RepeatUntilNSuccesses, Timeout); leaf: index in the leaf table (-1 if not a leaf);
    step_node / step_branch: the fixed (node, enter/close) schedule of one tick.
    Static: `leaves` (LeafTable), `max_nodes`; `node_names` (pre-order, display only).
    Leading batch axes are allowed after `bt.stack`.
    """

    def __init__(self, arrays: dict[str, Any], leaves: LeafTable, max_nodes: int, node_names):
        for name in _ARRAY_FIELDS:
            setattr(self, name, arrays[name])
        self.leaves = leaves
        self.max_nodes = max_nodes
        self.node_names = node_names if isinstance(node_names, _Names) else _Names(node_names)

    def tree_flatten(self):
        return tuple(getattr(self, f) for f in _ARRAY_FIELDS), (
            self.leaves,
            self.max_nodes,
            self.node_names,
        )

    @classmethod
    def tree_unflatten(cls, aux, children):
        leaves, max_nodes, names = aux
        return cls(dict(zip(_ARRAY_FIELDS, children, strict=True)), leaves, max_nodes, names)

    @property
    def num_nodes(self) -> int:
        """Number of real (non-padding) nodes of an unstacked program."""
        if self.node_names and not isinstance(self.node_names[0], str):
            raise ValueError("num_nodes: this program is stacked; use bt.index(program, i)")
        return len(self.node_names)

    def node_index(self, name: str) -> int:
        """Pre-order index of the node called `name`."""
        try:
            return list(self.node_names).index(name)
        except ValueError:
            raise KeyError(f"no node named {name!r} in this program") from None

    def __repr__(self) -> str:
        return f"Program(nodes={list(self.node_names)}, max_nodes={self.max_nodes})"


def _kind_of(node: Any, path: str) -> Kind:
    for cls, kind in _CLASS_KIND.items():
        if type(node) is cls:
            return kind
    for cls, kind in _CLASS_KIND.items():
        if isinstance(node, cls):
            return kind
    raise TypeError(f"{path}: unknown node kind {type(node).__name__} ({node!r})")


def _flatten(tree: n.Node) -> list[tuple[n.Node, Kind, int]]:
    """Validate node by node and list (node, kind, parent index) in pre-order."""
    out: list[tuple[n.Node, Kind, int]] = []

    def visit(node: Any, parent: int, path: str) -> None:
        kind = _kind_of(node, path)
        name = getattr(node, "name", None)
        if not isinstance(name, str) or not name:
            raise ValueError(f"{path}: node names must be non-empty strings, got {name!r}")
        where = f"{type(node).__name__} {name!r}"
        kids = node.children
        if kind in LEAF_KINDS:
            if not callable(node.fn):
                raise TypeError(f"{where}: fn must be callable, got {node.fn!r}")
        elif kind in COMPOSITE_KINDS:
            if len(kids) == 0:
                raise ValueError(f"{where}: a composite needs at least one child")
        else:
            if len(kids) != 1:
                raise ValueError(f"{where}: a decorator needs exactly one child, got {len(kids)}")
            if kind in (Kind.REPEAT, Kind.RETRY, Kind.REPEAT_UNTIL_N, Kind.TIMEOUT):
                count = node.n
                if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 1:
                    what = "ticks" if kind == Kind.TIMEOUT else "n"
                    raise ValueError(f"{where}: {what} must be an integer >= 1, got {count!r}")
        idx = len(out)
        out.append((node, kind, parent))
        for child in kids:
            if not isinstance(child, n.Node):
                raise TypeError(f"{where}: child {child!r} is not a bt node")
            visit(child, idx, f"{where} > child")

    visit(tree, -1, "tree root")
    names = [node.name for node, _, _ in out]
    dup = sorted({x for x in names if names.count(x) > 1})
    if dup:
        raise ValueError(f"duplicate node names {dup}: every node needs a unique name")
    return out


def _param(node: Any, kind: Kind) -> int:
    if kind in (Kind.SEQUENCE, Kind.SELECTOR):
        return int(node.memory)
    if kind == Kind.PARALLEL:
        if isinstance(node.policy, n.SuccessOnOne):
            return PAR_SUCCESS_ON_ONE
        return PAR_SUCCESS_ON_ALL_SYNC if node.policy.synchronise else PAR_SUCCESS_ON_ALL
    if kind == Kind.ONESHOT:
        return int(node.policy)
    if kind in (Kind.REPEAT, Kind.RETRY, Kind.REPEAT_UNTIL_N, Kind.TIMEOUT):
        return int(node.n)
    return 0


def compile(
    tree: n.Node,
    max_nodes: int | None = None,
    *,
    leaves: LeafTable | SequenceType[n.Condition | n.Action] | None = None,
    example_blackboard: Any = None,
) -> Program:
    """Validate `tree` and encode it as a `Program` (arrays of shape [max_nodes]).

    leaves: the shared leaf table (default: this tree's leaves in pre-order); every leaf of the
    tree must be in it under its name, with the same function. example_blackboard: if given,
    every leaf fn of the table is checked with `jax.eval_shape` (see `validate_leaves`).
    """
    flat = _flatten(tree)
    count = len(flat)
    if max_nodes is None:
        max_nodes = count
    if count > max_nodes:
        raise ValueError(
            f"tree {tree.name!r} has {count} nodes, more than max_nodes={max_nodes} "
            f"(the node budget)"
        )
    if leaves is None:
        leaves = LeafTable([node for node, kind, _ in flat if kind in LEAF_KINDS])
    elif not isinstance(leaves, LeafTable):
        leaves = LeafTable(leaves)
    size = max_nodes
    kind = np.zeros(size, np.int32)
    parent = np.full(size, -1, np.int32)
    parent_kind = np.zeros(size, np.int32)
    end = np.arange(size, dtype=np.int32) + 1
    param = np.zeros(size, np.int32)
    leaf = np.full(size, -1, np.int32)
    for i, (node, k, p) in enumerate(flat):
        kind[i] = k
        parent[i] = p
        parent_kind[i] = kind[p] if p >= 0 else Kind.NOP
        param[i] = _param(node, k)
        if k in LEAF_KINDS:
            j = leaves.index.get(node.name)
            if (
                j is None
                or leaves.leaves[j].fn is not node.fn
                or type(leaves.leaves[j]) is not type(node)
            ):
                raise ValueError(
                    f"{type(node).__name__} {node.name!r} is not in the leaf table {leaves!r} "
                    f"(same name, kind and fn required)"
                )
            leaf[i] = j
    for i in reversed(range(count)):
        if parent[i] >= 0:
            end[parent[i]] = max(end[parent[i]], end[i])
    # The schedule: enter every node in pre-order; close a non-leaf once its subtree is done,
    # innermost first. Leaves enter and return in one step.
    step_node = np.zeros(2 * size, np.int32)
    step_branch = np.zeros(2 * size, np.int32)  # 0 = NOP
    steps: list[tuple[int, int]] = []
    open_nodes: list[int] = []
    for i in range(count + 1):
        while open_nodes and end[open_nodes[-1]] <= i:
            steps.append((open_nodes.pop(), PHASE_CLOSE))
        if i == count:
            break
        steps.append((i, PHASE_ENTER))
        if kind[i] not in LEAF_KINDS:
            open_nodes.append(i)
    for s, (i, phase) in enumerate(steps):
        step_node[s] = i
        step_branch[s] = kind[i] + (NUM_KINDS if phase == PHASE_CLOSE else 0)
    arrays = dict(
        kind=kind,
        parent=parent,
        parent_kind=parent_kind,
        end=end,
        param=param,
        leaf=leaf,
        step_node=step_node,
        step_branch=step_branch,
    )
    program = Program(arrays, leaves, max_nodes, [node.name for node, _, _ in flat])
    if example_blackboard is not None:
        validate_leaves(leaves, example_blackboard)
    return program


def validate_leaves(leaves: LeafTable | Program, example_blackboard: Any) -> None:
    """Check every leaf fn on an example blackboard with `jax.eval_shape` (nothing is run).

    Condition fn -> bool[]; Action fn -> (integer status [], blackboard of the same structure,
    shapes and dtypes). Raises TypeError/ValueError naming the leaf.
    """
    table = leaves.leaves if isinstance(leaves, Program) else leaves
    bb_struct = jax.tree.structure(example_blackboard)
    bb_shapes = [(jnp.shape(x), jnp.result_type(x)) for x in jax.tree.leaves(example_blackboard)]
    for leaf in table.leaves:
        where = f"{type(leaf).__name__} {leaf.name!r}"
        try:
            out = jax.eval_shape(leaf.fn, example_blackboard)
        except Exception as e:  # re-raised with the leaf's name
            raise TypeError(f"{where}: fn fails on the example blackboard: {e}") from e
        if isinstance(leaf, n.Condition):
            if not (hasattr(out, "shape") and out.shape == () and out.dtype == jnp.bool_):
                raise TypeError(
                    f"{where}: fn must return a boolean scalar (shape (), dtype bool), got {out}"
                )
            continue
        if not (isinstance(out, tuple) and len(out) == 2):
            raise TypeError(f"{where}: fn must return (status, blackboard), got {out}")
        status, bb = out
        if not (
            hasattr(status, "shape")
            and status.shape == ()
            and jnp.issubdtype(status.dtype, jnp.integer)
        ):
            raise TypeError(
                f"{where}: status must be an integer scalar (a bt.Status), got {status}"
            )
        if jax.tree.structure(bb) != bb_struct:
            raise TypeError(
                f"{where}: returned blackboard structure {jax.tree.structure(bb)} differs from "
                f"the input's {bb_struct}"
            )
        got = [(x.shape, x.dtype) for x in jax.tree.leaves(bb)]
        for (s_in, d_in), (s_out, d_out), path in zip(
            bb_shapes, got, _paths(example_blackboard), strict=True
        ):
            if s_in != s_out or d_in != d_out:
                raise TypeError(
                    f"{where}: blackboard field {path} changes from {d_in}{list(s_in)} "
                    f"to {d_out}{list(s_out)}"
                )


def _paths(tree: Any) -> list[str]:
    return [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(tree)[0]]


def stack(programs: SequenceType[Program]) -> Program:
    """Stack programs of one leaf table and `max_nodes` along a new leading axis (for vmap).

    The result's `node_names` is the tuple of each program's names.
    """
    programs = list(programs)
    if not programs:
        raise ValueError("stack: no programs")
    first = programs[0]
    for i, p in enumerate(programs):
        if p.leaves is not first.leaves:
            raise ValueError(
                f"stack: program {i} uses another leaf table; compile all with leaves=<one table>"
            )
        if p.max_nodes != first.max_nodes:
            raise ValueError(
                f"stack: program {i} has max_nodes={p.max_nodes}, program 0 has {first.max_nodes}"
            )
    arrays = {f: np.stack([np.asarray(getattr(p, f)) for p in programs]) for f in _ARRAY_FIELDS}
    return Program(arrays, first.leaves, first.max_nodes, [tuple(p.node_names) for p in programs])


def index(program: Program, i: int) -> Program:
    """Program `i` of a stacked program, with its own node names."""
    arrays = {f: np.asarray(getattr(program, f))[i] for f in _ARRAY_FIELDS}
    return Program(arrays, program.leaves, program.max_nodes, program.node_names[i])
