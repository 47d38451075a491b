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


class LeafTable:
    """Ordered, static table of leaf nodes shared by programs that must stack.

    A tree's leaf node is the table entry of its name, or else the entry of its kind and fn
    (the same object): an entry may be used by any number of nodes, each uniquely named.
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
    tree must be in it, under its name or by its kind and function (see `LeafTable`). example_blackboard: if given,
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
    kind = np.zeros(max_nodes, np.int32)
    param = np.zeros(max_nodes, np.int32)
    leaf = np.full(max_nodes, -1, np.int32)
    arity = np.zeros(max_nodes, np.int32)
    for i, (node, k, p) in enumerate(flat):
        kind[i] = k
        param[i] = _param(node, k)
        if k in LEAF_KINDS:
            leaf[i] = _leaf_index(leaves, node)
        if p >= 0:
            arity[p] += 1
    arrays = structure_arrays(kind, param, leaf, arity, xp=np)
    program = Program(arrays, leaves, max_nodes, [node.name for node, _, _ in flat])
    if example_blackboard is not None:
        validate_leaves(leaves, example_blackboard)
    return program


def _leaf_index(leaves: LeafTable, node: n.Condition | n.Action) -> int:
    """The table entry of a leaf node: by name, else by kind and fn (see `LeafTable`)."""
    j = leaves.index.get(node.name)
    if j is not None:
        entry = leaves.leaves[j]
        if entry.fn is node.fn and type(entry) is type(node):
            return j
    else:
        for j, entry in enumerate(leaves.leaves):
            if entry.fn is node.fn and type(entry) is type(node):
                return j
    raise ValueError(
        f"{type(node).__name__} {node.name!r} is not in the leaf table {leaves!r} "
        f"(same name, kind and fn, or same kind and fn under another name, required)"
    )


def structure_arrays(kind: Any, param: Any, leaf: Any, arity: Any, xp: Any = jnp) -> dict:
    """Every `Program` array from the pre-order encoding (kind, param, leaf, arity) [..., N].

    The encoding of a tree over a fixed leaf table and node budget N: per node in pre-order its
    Kind (NOP after the last node), parameter (see `Program`), leaf-table index (-1 for
    non-leaves) and number of children. The rest follows: with S[j] = sum_{k<j} (arity_k - 1),
    the subtree of node i ends at the first e > i with S[e] = S[i] - 1; the parent of j is the
    last node before j whose subtree contains j; the schedule enters every node in pre-order and
    closes a non-leaf once its subtree is done, innermost first (sorted keys). Pure array code
    (`xp` = numpy or jax.numpy): under jit/vmap it turns a population of encodings into a
    population of programs on device. The encoding must be valid (`check_structure`).
    """
    kind, param, leaf, arity = (xp.asarray(a, xp.int32) for a in (kind, param, leaf, arity))
    if kind.ndim > 1:  # leading batch axes: one structure at a time
        if xp is np:
            flat = [a.reshape((-1, kind.shape[-1])) for a in (kind, param, leaf, arity)]
            rows = [structure_arrays(*r, xp=np) for r in zip(*flat, strict=True)]
            lead = kind.shape[:-1]
            return {f: np.stack([r[f] for r in rows]).reshape(lead + (-1,)) for f in _ARRAY_FIELDS}
        return jax.vmap(lambda *r: structure_arrays(*r, xp=xp))(kind, param, leaf, arity)
    size = kind.shape[-1]
    idx = xp.arange(size, dtype=xp.int32)
    real = kind != Kind.NOP
    need = xp.where(real, arity - 1, 0)
    s = xp.concatenate([xp.zeros(1, xp.int32), xp.cumsum(need).astype(xp.int32)])  # [N + 1]
    pos = xp.arange(size + 1, dtype=xp.int32)
    closes = (pos[None, :] > idx[:, None]) & (s[None, :] == s[:size, None] - 1)
    end = xp.where(real, xp.argmax(closes, axis=1).astype(xp.int32), idx + 1)
    contains = (idx[:, None] < idx[None, :]) & (end[:, None] > idx[None, :]) & real[:, None]
    parent = xp.max(xp.where(contains, idx[:, None], -1), axis=0).astype(xp.int32)
    parent = xp.where(real, parent, -1)
    parent_kind = xp.where(parent >= 0, kind[xp.maximum(parent, 0)], Kind.NOP).astype(xp.int32)
    is_leaf = (kind == Kind.CONDITION) | (kind == Kind.ACTION)
    width = 2 * size + 2
    never = (size + 2) * width
    enter_key = xp.where(real, idx * width + size + 1, never)
    close_key = xp.where(real & ~is_leaf, end * width + size - idx, never)
    keys = xp.concatenate([enter_key, close_key])
    order = xp.argsort(keys, stable=True) if xp is not np else np.argsort(keys, kind="stable")
    used = keys[order] < never
    nodes2 = xp.concatenate([idx, idx])
    branch2 = xp.concatenate([kind, kind + NUM_KINDS])
    return dict(
        kind=kind,
        parent=parent,
        parent_kind=parent_kind,
        end=end.astype(xp.int32),
        param=param,
        leaf=leaf,
        step_node=xp.where(used, nodes2[order], 0).astype(xp.int32),
        step_branch=xp.where(used, branch2[order], 0).astype(xp.int32),
    )


# Display names of non-leaf kinds (assembled programs name their nodes after them).
KIND_NAMES = {
    Kind.SEQUENCE: "Sequence",
    Kind.SELECTOR: "Fallback",
    Kind.PARALLEL: "Parallel",
    Kind.INVERTER: "Inverter",
    Kind.SUCCESS_IS_RUNNING: "SuccessIsRunning",
    Kind.SUCCESS_IS_FAILURE: "SuccessIsFailure",
    Kind.FAILURE_IS_SUCCESS: "FailureIsSuccess",
    Kind.FAILURE_IS_RUNNING: "FailureIsRunning",
    Kind.RUNNING_IS_FAILURE: "RunningIsFailure",
    Kind.RUNNING_IS_SUCCESS: "RunningIsSuccess",
    Kind.PASS_THROUGH: "PassThrough",
    Kind.REPEAT: "Repeat",
    Kind.RETRY: "Retry",
    Kind.REPEAT_UNTIL_N: "RepeatUntilNSuccesses",
    Kind.TIMEOUT: "Timeout",
    Kind.ONESHOT: "OneShot",
}
_COUNTED_KINDS = (Kind.REPEAT, Kind.RETRY, Kind.REPEAT_UNTIL_N, Kind.TIMEOUT)


def check_structure(kind: Any, param: Any, leaf: Any, arity: Any, leaves: LeafTable) -> int:
    """Check one pre-order encoding (host, numpy) and return its node count.

    ValueError naming the first bad node: unknown kind, a node after padding, a leaf whose
    index is not in the table or of the wrong kind, a non-leaf with a leaf index, a decorator
    without exactly one child, a composite without children, a bad parameter, or arities
    that do not make one tree.
    """
    kind, param, leaf, arity = (np.asarray(a) for a in (kind, param, leaf, arity))
    if kind.ndim != 1 or not (kind.shape == param.shape == leaf.shape == arity.shape):
        raise ValueError(
            f"structure: kind, param, leaf and arity must be 1-D of one length, got shapes "
            f"{[a.shape for a in (kind, param, leaf, arity)]}"
        )
    if kind.shape[0] == 0 or kind[0] == Kind.NOP:
        raise ValueError("structure: empty (node 0 is NOP)")
    count = int(np.argmin(kind != Kind.NOP)) if (kind == Kind.NOP).any() else kind.shape[0]
    if (kind[count:] != Kind.NOP).any():
        raise ValueError(f"structure: a node after the padding that starts at {count}")
    open_slots = 1
    for i in range(count):
        k, a, p, j = int(kind[i]), int(arity[i]), int(param[i]), int(leaf[i])
        where = f"structure node {i}"
        if not 0 < k < NUM_KINDS:
            raise ValueError(f"{where}: unknown kind {k}")
        k = Kind(k)
        if k in LEAF_KINDS:
            if not 0 <= j < len(leaves):
                raise ValueError(f"{where}: leaf index {j} is not in the table {leaves!r}")
            entry = leaves.leaves[j]
            want = n.Condition if k == Kind.CONDITION else n.Action
            if not isinstance(entry, want):
                raise ValueError(f"{where}: {k.name} but leaf {entry.name!r} is not a {want}")
            if a != 0:
                raise ValueError(f"{where}: a leaf has no children, got arity {a}")
        else:
            if j != -1:
                raise ValueError(f"{where}: {k.name} is not a leaf but has leaf index {j}")
            if k in COMPOSITE_KINDS and a < 1:
                raise ValueError(f"{where}: a composite needs at least one child, got {a}")
            if k in DECORATOR_KINDS and a != 1:
                raise ValueError(f"{where}: a decorator needs exactly one child, got {a}")
        if k in _COUNTED_KINDS and p < 1:
            raise ValueError(f"{where}: {k.name} needs a parameter >= 1, got {p}")
        if k in (Kind.SEQUENCE, Kind.SELECTOR) and p not in (0, 1):
            raise ValueError(f"{where}: {k.name} memory must be 0 or 1, got {p}")
        if k == Kind.PARALLEL and p not in (PAR_SUCCESS_ON_ONE, PAR_SUCCESS_ON_ALL, 2):
            raise ValueError(f"{where}: unknown Parallel policy {p}")
        if k == Kind.ONESHOT and p not in tuple(int(x) for x in n.OneShotPolicy):
            raise ValueError(f"{where}: unknown OneShot policy {p}")
        open_slots += a - 1
        if open_slots == 0 and i < count - 1:
            raise ValueError(f"structure: the tree ends at node {i}, before node {count - 1}")
    if open_slots != 0:
        raise ValueError(f"structure: {open_slots} children missing after node {count - 1}")
    return count


def assemble(
    kind: Any,
    param: Any,
    leaf: Any,
    arity: Any,
    leaves: LeafTable,
    node_names: SequenceType[str] | None = None,
) -> Program:
    """The `Program` of a pre-order encoding (see `structure_arrays`) over `leaves`.

    Concrete (numpy) 1-D arrays are checked (`check_structure`) and get node names (given, or
    the leaf's table name and the kind's name, numbered when repeated); traced or stacked arrays
    [..., N] are assembled as they are (valid by construction, e.g. genetic operators on
    device), with names for display left out. The result ticks, stacks and displays like a
    compiled program; `encoding(program)` gives the four arrays back.
    """
    if not isinstance(leaves, LeafTable):
        raise TypeError(f"assemble: leaves must be a bt.LeafTable, got {type(leaves).__name__}")
    try:
        host = [np.asarray(a) for a in (kind, param, leaf, arity)]
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        host = None
    if host is not None and host[0].ndim == 1:
        count = check_structure(*host, leaves)
        if node_names is None:
            node_names = _default_names(host[0][:count], host[2][:count], leaves)
        elif len(node_names) != count or len(set(node_names)) != count:
            raise ValueError(f"assemble: need {count} unique node names, got {node_names!r}")
        arrays = structure_arrays(*host, xp=np)
        return Program(arrays, leaves, int(host[0].shape[0]), list(node_names))
    arrays = structure_arrays(kind, param, leaf, arity, xp=jnp)
    return Program(arrays, leaves, int(jnp.shape(kind)[-1]), ())


def _default_names(kind: np.ndarray, leaf: np.ndarray, leaves: LeafTable) -> list[str]:
    seen: dict[str, int] = {}
    names = []
    for k, j in zip(kind, leaf, strict=True):
        base = (
            leaves.leaves[int(j)].name if Kind(int(k)) in LEAF_KINDS else KIND_NAMES[Kind(int(k))]
        )
        seen[base] = seen.get(base, 0) + 1
        names.append(base if seen[base] == 1 else f"{base} ({seen[base]})")
    return names


def encoding(program: Program) -> dict[str, Any]:
    """The pre-order encoding {kind, param, leaf, arity} of a program (inverse of `assemble`);
    arrays [..., N] like the program's (arity counts each node's children)."""
    xp = np if _is_concrete(program.parent) else jnp
    parent = xp.asarray(program.parent)
    size = parent.shape[-1]
    hits = parent[..., None, :] == xp.arange(size)[:, None]  # [..., node, child]
    arity = xp.sum(hits, axis=-1).astype(xp.int32)
    return dict(
        kind=xp.asarray(program.kind),
        param=xp.asarray(program.param),
        leaf=xp.asarray(program.leaf),
        arity=arity,
    )


def _is_concrete(x: Any) -> bool:
    try:
        np.asarray(x)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return False
    return True


def complexity(tree: n.Node | Program) -> dict[str, int]:
    """The paper's proposed complexity metrics of a tree or an unstacked program:
    {"nodes": node count, "depth": nodes on the longest root-to-leaf path (a lone leaf: 1)}."""
    if isinstance(tree, Program):
        kind, parent = np.asarray(tree.kind), np.asarray(tree.parent)
        if kind.ndim != 1:
            raise ValueError("complexity: this program is stacked; use bt.index(program, i)")
        count = int((kind != Kind.NOP).sum())
        depth = np.zeros(count, np.int32)
        for i in range(count):
            depth[i] = 1 if parent[i] < 0 else depth[parent[i]] + 1
        return {"nodes": count, "depth": int(depth.max())}
    if not isinstance(tree, n.Node):
        raise TypeError(f"complexity: expected a bt node or Program, got {type(tree).__name__}")
    flat = _flatten(tree)
    depth = [0] * len(flat)
    for i, (_, _, p) in enumerate(flat):
        depth[i] = 1 if p < 0 else depth[p] + 1
    return {"nodes": len(flat), "depth": max(depth)}


def ends_its_tick(program: Program, leaf: str, returns: SequenceType[n.Status]) -> bool:
    """True when, in every tick in which leaf `leaf` (a leaf-table name) is ticked and returns one
    of `returns`, no node is ticked after it (its effects can be deferred to the tick's end).

    Concrete, unstacked programs only (False otherwise). Walking up from each node of the leaf,
    the statuses reaching each ancestor: a Sequence goes on to its next child on SUCCESS, a
    Selector on FAILURE, so either is allowed where the child is its last or cannot return that
    status; any other ancestor (a Parallel ticks its other children, a decorator may turn the
    status or tick again) is not allowed.
    """
    if (
        not _is_concrete(program.kind)
        or np.ndim(program.kind) != 1
        or leaf not in program.leaves.index
    ):
        return False
    kind, parent, end = (np.asarray(a) for a in (program.kind, program.parent, program.end))
    target = program.leaves.index[leaf]
    goes_on = {Kind.SEQUENCE: n.Status.SUCCESS, Kind.SELECTOR: n.Status.FAILURE}
    for i in np.flatnonzero((np.asarray(program.leaf) == target) & (kind == Kind.ACTION)):
        child, p = int(i), int(parent[i])
        while p >= 0:
            if Kind(kind[p]) not in goes_on:
                return False
            if goes_on[Kind(kind[p])] in returns and end[child] != end[p]:
                return False
            child, p = p, int(parent[p])
    return True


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
