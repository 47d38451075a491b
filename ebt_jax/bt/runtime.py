"""One tick of a compiled tree as a pure function (py_trees 2.x semantics, node for node).

The tick walks the program's fixed schedule of (node, enter/close) steps: every node is entered
once in pre-order (inactive nodes as masked no-ops) and every non-leaf is closed once its subtree
is done, innermost first. py_trees ticks nodes in pre-order and each at most once per tick, so
this fixed walk visits every tick that can happen, in order; a leaf's fn is evaluated exactly
once per tick and sees the blackboard writes of the leaves ticked before it. Halting (py_trees'
`stop(INVALID)` down a subtree) is an interval mask over pre-order ranges `[i, end[i])`.

Two specialisations of the same step logic:
- the program is concrete (closed over, e.g. `jax.jit(lambda s, b: bt.tick(program, s, b))`):
  the schedule is unrolled in Python, every node index is static, control flow is plain selects
  (the fast path; structure is baked into the compiled code);
- the program is traced (a jit argument, or vmapped over a stacked population): a
  `lax.fori_loop` over the schedule, node kinds and leaf choice selected from the arrays
  (one compilation serves every structure of the same leaf table and `max_nodes`).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax import lax

from ebt_jax.bt import compiler as c
from ebt_jax.bt.compiler import Kind, Program
from ebt_jax.bt.nodes import Condition, OneShotPolicy, Status

_INV, _RUN, _SUC, _FAIL = (int(s) for s in Status)
_COUNTED = (Kind.REPEAT, Kind.RETRY, Kind.REPEAT_UNTIL_N, Kind.TIMEOUT)


@struct.dataclass
class TreeState:
    """Persistent tree state, arrays of shape [max_nodes] (pre-order).

    status: int8 last status of every node (py_trees keeps terminal statuses); cursor: index
    of a composite's current child (int8 up to 127 nodes, else int16: small state is cheap to
    carry) (py_trees' current_child); count: int32 decorator
    counter (Repeat/RepeatUntilNSuccesses successes, Retry failures, Timeout ticks since entry,
    OneShot latched status, 0 = not yet).
    """

    status: jax.Array
    cursor: jax.Array
    count: jax.Array


@struct.dataclass
class Trace:
    """What one tick did: status int8 [max_nodes] after the tick (pre-order, aligned with
    `program.node_names`, padding INVALID), ticked bool [max_nodes] (nodes ticked this tick),
    acted int32 [] (pre-order index of the last Action ticked this tick, -1 if none).
    Stacks along a leading time axis under `lax.scan`."""

    status: jax.Array
    ticked: jax.Array
    acted: jax.Array


def init(program: Program, example_blackboard: Any = None) -> TreeState:
    """Fresh tree state (all INVALID), shape [..., max_nodes] like `program.kind`; `pack_state`
    makes it a `PackedTreeState` (the cheaper carry through a scan of vmapped ticks).

    With `example_blackboard`, first checks every leaf fn's output shapes and dtypes
    (`bt.validate_leaves`), so that errors name the leaf before any tick is traced.
    """
    if example_blackboard is not None:
        c.validate_leaves(program.leaves, example_blackboard)
    shape = np.shape(program.kind)
    return TreeState(
        status=jnp.zeros(shape, jnp.int8),
        cursor=jnp.zeros(shape, cursor_dtype(shape[-1])),
        count=jnp.zeros(shape, jnp.int32),
    )


@struct.dataclass
class PackedTreeState:
    """A `TreeState` with each node's status and cursor in one entry of uint32 words.

    words: tuple of uint32 arrays [...] (one per word; entry i = status | cursor << 2, in bits
    [bits * (i % per), ...) of word i // per, `bits` = 2 + the cursor's bits, `per` = 32 //
    bits); count: int32 [..., max_nodes] as in `TreeState`. `tick` and `tick_batch` take and
    return it in place of a `TreeState` (same statuses and traces). Carried through a scan of
    `jax.vmap(bt.tick)`, its words are what the tick's control logic computes: the per-node
    vectors are never unpacked into memory between ticks (on accelerators that unpack is a
    kernel per vector, benchmarks/README.md, "Where the tick's time goes"). `pack_state` /
    `unpack_state` convert.
    """

    words: tuple[jax.Array, ...]
    count: jax.Array


def _cursor_bits(max_nodes: int) -> int:
    """Bits that hold every cursor value of a tree of `max_nodes` nodes."""
    return max(1, int(max_nodes).bit_length())


def _entry_layout(max_nodes: int) -> tuple[int, int, int]:
    """(bits per entry, entries per word, words) of a PackedTreeState of `max_nodes` nodes."""
    bits = 2 + _cursor_bits(max_nodes)
    if bits > 32:
        raise ValueError(f"a packed tree state holds up to 2**30 - 1 nodes, got {max_nodes}")
    per = 32 // bits
    return bits, per, -(-int(max_nodes) // per)


def _shared_entry(status: Any, cursor: Any) -> jax.Array:
    """A node's entry in shared packed words: its status (2 bits) with its cursor above it."""
    return jnp.asarray(status).astype(jnp.uint32) | (
        jnp.asarray(cursor).astype(jnp.uint32) << jnp.uint32(2)
    )


def _entry_parts(entry: jax.Array, cursor_dt: Any) -> tuple[jax.Array, jax.Array]:
    """(status int8, cursor) of shared entries (`_shared_entry`'s inverse)."""
    return (entry & jnp.uint32(3)).astype(jnp.int8), (entry >> jnp.uint32(2)).astype(cursor_dt)


def pack_state(state: TreeState) -> PackedTreeState:
    """`state` (arrays [..., max_nodes]) as a PackedTreeState (words [...])."""
    n = int(state.status.shape[-1])
    bits = _entry_layout(n)[0]
    entries = _shared_entry(state.status, state.cursor)
    items = [entries[..., i] for i in range(n)]
    return PackedTreeState(words=tuple(_pack_words(items, bits)), count=state.count)


def _check_packed(state: PackedTreeState) -> tuple[int, int]:
    """(max_nodes, bits per entry) of a packed state; ValueError if its words do not match."""
    n = int(state.count.shape[-1])
    bits, _, num_words = _entry_layout(n)
    if not isinstance(state.words, tuple) or len(state.words) != num_words:
        got = len(state.words) if isinstance(state.words, tuple) else type(state.words).__name__
        raise ValueError(
            f"a packed state of {n} nodes has a tuple of {num_words} words, got {got}; "
            "use bt.pack_state"
        )
    for w in state.words:
        if jnp.dtype(w.dtype) != jnp.uint32 or jnp.shape(w) != state.count.shape[:-1]:
            raise ValueError(
                f"a packed state's words are uint32 of shape {state.count.shape[:-1]}, got "
                f"{jnp.dtype(w.dtype)} {jnp.shape(w)}; use bt.pack_state"
            )
    return n, bits


def unpack_state(state: PackedTreeState) -> TreeState:
    """The TreeState of a PackedTreeState (its count's last axis gives max_nodes)."""
    n, bits = _check_packed(state)
    status, cursor = _entry_parts(_unpack_words(list(state.words), n, bits), cursor_dtype(n))
    return TreeState(status=status, cursor=cursor, count=state.count)


def _split_packed(state: PackedTreeState) -> tuple[list[Any], list[Any]]:
    """A packed state's per-node status (int8) and cursor entries, each from its word."""
    n, bits = _check_packed(state)
    per = 32 // bits
    emask = jnp.uint32((1 << bits) - 1)
    status, cursor = [], []
    for i in range(n):
        e = (jnp.asarray(state.words[i // per]) >> jnp.uint32(bits * (i % per))) & emask
        s, c = _entry_parts(e, cursor_dtype(n))
        status.append(s)
        cursor.append(c)
    return status, cursor


def _root_status(state: TreeState | PackedTreeState) -> jax.Array:
    """The root's status, int8 [...] (entry 0 of word 0 in a packed state)."""
    if isinstance(state, PackedTreeState):
        return (jnp.asarray(state.words[0]) & jnp.uint32(3)).astype(jnp.int8)
    return state.status[..., 0]


def cursor_dtype(max_nodes: int) -> Any:
    """Smallest signed integer dtype holding node indices < max_nodes."""
    if max_nodes <= 127:
        return jnp.int8
    if max_nodes <= 32767:
        return jnp.int16
    return jnp.int32


# How the specialised path rebuilds per-node vectors (`tick(..., join=)`): "stack" (one fused
# row per node), "pack" (rows packed into uint32 words: fewer, larger fusions) or "pack_split"
# (as "pack", the words behind an optimisation barrier: each word is computed once in its own
# kernel and unpacked in another, not recomputed for every entry it unpacks to; XLA removes the
# barrier before fusing on CPU, where it is "pack"), "pack_shared" (as "pack_split", with each
# node's status and cursor packed into one entry of the same words: one unpack kernel for both
# vectors, not one each); "auto": pack_shared on accelerators, stack on CPU, each the fastest
# measured there (benchmarks/README.md, "Tick join mode").
JOIN_MODES = ("auto", "stack", "pack", "pack_split", "pack_shared")


def resolve_join(join: str) -> str:
    """``join`` with "auto" resolved for the default backend; ValueError for an unknown mode."""
    if join not in JOIN_MODES:
        raise ValueError(f"join must be one of {JOIN_MODES}, got {join!r}")
    if join != "auto":
        return join
    return "stack" if jax.default_backend() == "cpu" else "pack_shared"


# ---------------------------------------------------------------------------------------------
# Boolean helpers that fold Python bools (static path) and trace arrays (dynamic path).


def _is_static(x: Any) -> bool:
    return isinstance(x, bool | np.bool_)


def _and(*xs: Any) -> Any:
    out: Any = True
    for x in xs:
        if _is_static(x):
            if not x:
                return False
            continue
        out = x if out is True else jnp.logical_and(out, x)
    return out


def _or(a: Any, b: Any) -> Any:
    if _is_static(a):
        return True if a else b
    if _is_static(b):
        return True if b else a
    return jnp.logical_or(a, b)


def _not(x: Any) -> Any:
    return (not x) if _is_static(x) else jnp.logical_not(x)


def _where(cond: Any, a: Any, b: Any) -> Any:
    if _is_static(cond):
        return a if cond else b
    return jnp.where(cond, a, b)


def _eq(a: Any, b: Any) -> Any:
    out = a == b
    return bool(out) if isinstance(out, bool | np.bool_) else out


# ---------------------------------------------------------------------------------------------
# Vector stores: Python lists of scalars with static indices, or arrays with traced indices.


class _Static:
    """Concrete program: node indices are ints, vectors are lists of per-node scalars."""

    def __init__(self, program: Program, join: str = "auto"):
        # how join() rebuilds vectors (JOIN_MODES, resolved)
        self.join_mode = resolve_join(join)
        self.kind = [int(x) for x in np.asarray(program.kind)]
        self.parent = [int(x) for x in np.asarray(program.parent)]
        self.parent_kind = [int(x) for x in np.asarray(program.parent_kind)]
        self.end = [int(x) for x in np.asarray(program.end)]
        self.param = [int(x) for x in np.asarray(program.param)]
        self.leaf = [int(x) for x in np.asarray(program.leaf)]
        self.size = len(self.kind)
        self.kids = [[] for _ in range(self.size)]
        for i, p in enumerate(self.parent):
            if p >= 0 and self.kind[i] != Kind.NOP:
                self.kids[p].append(i)

    @staticmethod
    def split(x: jax.Array) -> list[jax.Array]:
        return [x[i] for i in range(x.shape[0])]

    def join(
        self, xs: list[Any], dtype: Any, base: jax.Array, base_items: list[Any], bits: int = 0
    ) -> jax.Array:
        """Rebuild an array; entries never written are taken from `base` untouched."""
        if not self._written(xs, base_items):
            return base.astype(dtype)
        return self._stack(xs, dtype, bits)

    @staticmethod
    def _written(xs: list[Any], base_items: list[Any]) -> bool:
        """Whether the walk wrote any entry of the vector `xs` (split from `base_items`)."""
        return any(v is not b for v, b in zip(xs, base_items, strict=True))

    def _stack(self, xs: list[Any], dtype: Any, bits: int = 0) -> jax.Array:
        """The array of per-node scalars `xs` (through packed words in the pack join modes)."""
        if bits and self.join_mode in ("pack", "pack_split", "pack_shared"):
            return _pack_unpack(xs, bits, dtype, split=self.join_mode != "pack")
        return jnp.stack([jnp.asarray(x, dtype) for x in xs])

    def join_status_cursor(
        self, status: tuple, cursor: tuple, cursor_bits: int
    ) -> tuple[jax.Array, jax.Array]:
        """`join` of the status (int8, 2 bits) and cursor vectors, each given as (entries, base,
        base entries, dtype). In the pack_shared mode, when both changed: entry i of the shared
        words is status i | cursor i << 2, unpacked once and split (separate joins where that
        entry would not fit in a 32-bit word)."""
        (s_xs, s_base, s_items, s_dtype), (c_xs, c_base, c_items, c_dtype) = status, cursor
        both_written = self._written(s_xs, s_items) and self._written(c_xs, c_items)
        if self.join_mode != "pack_shared" or not both_written or 2 + cursor_bits > 32:
            return (
                self.join(s_xs, s_dtype, s_base, s_items, bits=2),
                self.join(c_xs, c_dtype, c_base, c_items, bits=cursor_bits),
            )
        xs = [_shared_entry(sv, cv) for sv, cv in zip(s_xs, c_xs, strict=True)]
        both = _pack_unpack(xs, 2 + cursor_bits, jnp.uint32, split=True)
        status, cursor = _entry_parts(both, c_dtype)
        return status.astype(s_dtype), cursor

    @staticmethod
    def get(vec: list, i: int) -> Any:
        return vec[i]

    @staticmethod
    def put(vec: list, i: int, value: Any, mask: Any) -> list:
        if mask is False or value is vec[i]:
            return vec
        out = list(vec)
        out[i] = _where(mask, value, vec[i])
        return out

    @staticmethod
    def halt(status: list, lo: Any, hi: Any, mask: Any, within: tuple[int, int]) -> list:
        if mask is False:
            return status
        out = list(status)
        for q in range(*within):
            m = _and(mask, q >= lo, q < hi)
            if m is not False:
                out[q] = _where(m, jnp.int8(_INV), status[q])
        return out

    @staticmethod
    def flags(size: int) -> list:
        return [False] * size


class _StaticBatch(_Static):
    """Concrete program ticked for B trees in lockstep (tick_batch): entries are [B] arrays."""

    def __init__(self, program: Program, batch: int):
        super().__init__(program)
        self.batch = batch

    @staticmethod
    def split(x: jax.Array) -> list[jax.Array]:
        return [x[:, i] for i in range(x.shape[1])]

    def _stack(self, xs: list[Any], dtype: Any, bits: int = 0) -> jax.Array:
        """``[B, len(xs)]``: per-node entries, scalars broadcast over the batch (never packed)."""
        rows = [jnp.broadcast_to(jnp.asarray(x, dtype), (self.batch,)) for x in xs]
        return jnp.stack(rows, axis=1)


def _pack_unpack(xs: list[Any], bits: int, dtype: Any, split: bool = False) -> jax.Array:
    """Stack scalars of `bits` bits each through packed uint32 words.

    XLA fuses each output row of a stack separately and recomputes the shared control logic in
    every row; packing makes one fused computation per 32-bit word instead. `split`: the words
    pass an optimisation barrier, so that no fusion unpacking a word also computes it.
    """
    return _unpack_words(_pack_words(xs, bits, split), len(xs), bits).astype(dtype)


def _pack_words(xs: list[Any], bits: int, split: bool = False) -> list[jax.Array]:
    """Entries `xs` (each below 2**bits, any equal shapes) packed into uint32 words, `32 //
    bits` entries a word; `split`: the words pass an optimisation barrier."""
    if not 1 <= bits <= 32:
        raise ValueError(f"packed entries take 1 to 32 bits, got {bits}")
    per = 32 // bits
    words = []
    for w in range(0, len(xs), per):
        word = jnp.uint32(0)
        for k, v in enumerate(xs[w : w + per]):
            word = word | (jnp.asarray(v).astype(jnp.uint32) << jnp.uint32(bits * k))
        words.append(word)
    if split:
        words = list(lax.optimization_barrier(tuple(words)))
    return words


def _unpack_words(words: list[Any], n: int, bits: int) -> jax.Array:
    """The `n` entries of `bits` bits packed in `words` (each [...]): uint32 [..., n].

    Elementwise over the entries (a select of each entry's word by a constant mask): a
    concatenate of per-word pieces, or a stack of the words, is a kernel of its own that costs
    more than the tick's control logic (benchmarks/README.md, "Where the tick's time goes").
    """
    if not 1 <= bits <= 32:
        raise ValueError(f"packed entries take 1 to 32 bits, got {bits}")
    per = 32 // bits
    words = [jnp.asarray(w, jnp.uint32)[..., None] for w in words]
    shape = jnp.broadcast_shapes(*(w.shape for w in words))[:-1] + (n,)
    mask = jnp.uint32((1 << bits) - 1)
    # entry i is bits [bits * (i % per), ...) of word i // per: each entry selects its word by a
    # constant mask (elementwise, no concatenate or stack of the words), then one shift and mask
    word_of = np.arange(n) // per
    chosen = jnp.broadcast_to(words[-1], shape)
    for w in range(len(words) - 2, -1, -1):
        chosen = jnp.where(word_of == w, words[w], chosen)
    shifts = jnp.asarray((np.arange(n) % per) * bits, jnp.uint32)
    return (chosen >> shifts) & mask


class _Traced:
    """Traced program: node indices are traced scalars, vectors are [max_nodes] arrays."""

    def __init__(self, program: Program):
        self.kind = program.kind
        self.parent = program.parent
        self.parent_kind = program.parent_kind
        self.end = program.end
        self.param = program.param
        self.leaf = program.leaf
        self.size = program.kind.shape[-1]
        self.idx = jnp.arange(self.size, dtype=jnp.int32)

    @staticmethod
    def split(x: jax.Array) -> jax.Array:
        return x

    @staticmethod
    def flags(size: int) -> jax.Array:
        return jnp.zeros(size, bool)

    @staticmethod
    def join(
        x: jax.Array, dtype: Any, base: Any = None, base_items: Any = None, bits: int = 0
    ) -> jax.Array:
        return x.astype(dtype)

    def join_status_cursor(
        self, status: tuple, cursor: tuple, cursor_bits: int
    ) -> tuple[jax.Array, jax.Array]:
        return status[0].astype(status[3]), cursor[0].astype(cursor[3])

    def get(self, vec: jax.Array, i: Any) -> Any:
        # a reduction over a one-hot row, not a gather (as `put`); indices outside the vector
        # read 0 / False
        hit = self.idx == i
        if vec.dtype == jnp.bool_:
            return jnp.any(hit & vec)
        return jnp.sum(jnp.where(hit, vec, 0), dtype=vec.dtype)

    def put(self, vec: jax.Array, i: Any, value: Any, mask: Any) -> jax.Array:
        # a select against a one-hot row, not a scatter: under vmap (one index per member) it
        # stays one elementwise fusion, where a batched scatter is many times slower on CPU
        if mask is False:
            return vec
        hit = _and(mask, self.idx == i)
        return jnp.where(hit, jnp.asarray(value).astype(vec.dtype), vec)

    def halt(self, status: jax.Array, lo: Any, hi: Any, mask: Any, within: Any = None) -> jax.Array:
        if mask is False:
            return status
        m = _and(mask, self.idx >= lo, self.idx < hi)
        return jnp.where(m, jnp.int8(_INV), status)


@struct.dataclass
class _Ctx:
    status: Any
    cursor: Any
    count: Any
    active: Any
    resolved: Any
    blackboard: Any
    acted: Any


class _Ticker:
    """The step logic, written once for both stores (see module docstring)."""

    def __init__(
        self,
        program: Program,
        store: _Static | _Traced,
        batch: int | None = None,
        root=True,
        compact: tuple[int, ...] = (),
    ):
        self.leaves = program.leaves.leaves
        self.m = store
        # tick_batch: number of trees ticked in lockstep, and which of them are ticked at all.
        self.batch = batch
        self.root_mask = root
        # tick_batch: gathered sub-batch sizes (ascending, each < batch): an action ticked by
        # `count` trees runs on the smallest size >= count, or on the whole batch
        self.compact = compact

    # -- control flow -------------------------------------------------------------------------

    def entry_active(self, x: _Ctx, i: Any) -> Any:
        """Whether node i is ticked, decided when the walk reaches it (parent already entered)."""
        m = self.m
        p = m.get(m.parent, i)
        pk = m.get(m.parent_kind, i)
        if isinstance(p, int) and p < 0:
            return self.root_mask
        ps = jnp.maximum(p, 0) if not isinstance(p, int) else p
        base = _and(m.get(x.active, ps), _not(m.get(x.resolved, ps)))
        pparam = m.get(m.param, ps)
        conds = {
            # Only a memory Sequence resumes past its first child (a memoryless one keeps no cursor).
            Kind.SEQUENCE: lambda: _or(_not(_eq(pparam, 1)), i >= m.get(x.cursor, ps)),
            Kind.SELECTOR: lambda: _or(_not(_eq(pparam, 1)), i >= m.get(x.cursor, ps)),
            Kind.PARALLEL: lambda: _not(
                _and(_eq(pparam, c.PAR_SUCCESS_ON_ALL_SYNC), _eq(m.get(x.status, i), _SUC))
            ),
            Kind.ONESHOT: lambda: _eq(m.get(x.count, ps), 0),
        }
        if isinstance(pk, int):
            cond = conds[pk]() if pk in conds else True
            return _and(base, cond)
        cond = True
        for k, fn in conds.items():
            cond = jnp.where(pk == k, fn(), cond)
        return jnp.where(p < 0, self.root_mask, _and(base, cond))

    def halt(self, x: _Ctx, lo: Any, hi: Any, mask: Any, within: tuple[Any, Any]) -> _Ctx:
        return x.replace(status=self.m.halt(x.status, lo, hi, mask, within))

    def return_to_parent(self, x: _Ctx, i: Any, s: Any, mask: Any) -> _Ctx:
        """py_trees' composite reaction to child i returning status s (masked)."""
        m = self.m
        p = m.get(m.parent, i)
        pk = m.get(m.parent_kind, i)
        if isinstance(p, int) and p < 0:
            return x
        if not isinstance(p, int):
            mask = _and(mask, p >= 0)
        ps = jnp.maximum(p, 0) if not isinstance(p, int) else p
        is_seq = _eq(pk, Kind.SEQUENCE)
        is_sel = _eq(pk, Kind.SELECTOR)
        if is_seq is False and is_sel is False:
            return x
        end_i, end_p = m.get(m.end, i), m.get(m.end, ps)
        within = (end_i, end_p) if isinstance(p, int) else None
        memory = _eq(m.get(m.param, ps), 1)
        # Sequence: a child that did not succeed stops it; memoryless halts the later children.
        seq_stop = _and(mask, is_seq, _not(_eq(s, _SUC)))
        # Selector: a child that runs or succeeds stops it; later children are halted when the
        # chosen child differs from the previous current child.
        sel_stop = _and(mask, is_sel, _or(_eq(s, _RUN), _eq(s, _SUC)))
        stop = _or(seq_stop, sel_stop)
        if stop is False:
            return x
        prev = m.get(x.cursor, ps)
        halt_later = _or(_and(seq_stop, _not(memory)), _and(sel_stop, _not(_eq(prev, i))))
        x = self.halt(x, end_i, end_p, halt_later, within)
        # The cursor matters only while RUNNING: a memory Sequence resumes at a running child,
        # a Selector remembers its chosen child.
        set_cursor = _or(sel_stop, _and(seq_stop, memory, _eq(s, _RUN)))
        return x.replace(
            resolved=m.put(x.resolved, ps, True, stop),
            status=m.put(x.status, ps, jnp.asarray(s, jnp.int8), stop),
            cursor=m.put(x.cursor, ps, i, set_cursor),
        )

    def enter(self, x: _Ctx, i: Any, kind: Any, mask: Any) -> _Ctx:
        """Enter node i (a leaf is also evaluated and returns)."""
        x, ticked = self.enter_control(x, i, kind, mask)
        if ticked is False:
            return x
        m = self.m
        if self.batch is not None:
            s, bb = self.eval_leaf_batch(x.blackboard, m.get(m.leaf, i), ticked)
        else:
            is_leaf = _or(_eq(kind, Kind.CONDITION), _eq(kind, Kind.ACTION))
            s, bb = self.eval_leaf(x.blackboard, m.get(m.leaf, i), _and(is_leaf, mask))
            # Fields a leaf returns untouched need no select (and a Condition returns none).
            bb = jax.tree.map(
                lambda new, old: old if new is old else _where(ticked, new, old), bb, x.blackboard
            )
        return self.leaf_return(x.replace(blackboard=bb), i, kind, s, ticked)

    def enter_control(self, x: _Ctx, i: Any, kind: Any, mask: Any) -> tuple[_Ctx, Any]:
        """Enter node i up to its leaf evaluation: (context, whether leaf i is ticked)."""
        m = self.m
        act = _and(mask, self.entry_active(x, i))
        x = x.replace(
            active=m.put(x.active, i, act, mask), resolved=m.put(x.resolved, i, False, mask)
        )
        end_i = m.get(m.end, i)
        within = (i + 1, end_i) if isinstance(i, int) else None
        fresh = _and(act, _not(_eq(m.get(x.status, i), _RUN)))
        memory = _eq(m.get(m.param, i), 1)
        is_seq, is_sel = _eq(kind, Kind.SEQUENCE), _eq(kind, Kind.SELECTOR)
        is_par = _eq(kind, Kind.PARALLEL)
        # Sequence and Parallel halt their children when entered while not RUNNING.
        x = self.halt(x, i + 1, end_i, _and(fresh, _or(is_seq, is_par)), within)
        # A memory Sequence and a Selector keep their current child only while RUNNING.
        restart = _and(fresh, _or(_and(is_seq, memory), is_sel))
        x = x.replace(cursor=m.put(x.cursor, i, i + 1, _and(act, restart)))
        # A memory Selector halts the children before the one it resumes.
        x = self.halt(x, i + 1, m.get(x.cursor, i), _and(act, is_sel, memory), within)
        counted = False
        for k in _COUNTED:
            counted = _or(counted, _eq(kind, k))
        x = x.replace(count=m.put(x.count, i, 0, _and(fresh, counted)))
        is_leaf = _or(_eq(kind, Kind.CONDITION), _eq(kind, Kind.ACTION))
        return x, _and(act, is_leaf)

    def leaf_return(self, x: _Ctx, i: Any, kind: Any, s: Any, ticked: Any) -> _Ctx:
        """Leaf i, ticked (masked), returned status s: record it and return to the parent."""
        m = self.m
        x = x.replace(
            status=m.put(x.status, i, s, ticked),
            acted=_where(_and(ticked, _eq(kind, Kind.ACTION)), jnp.int32(i), x.acted),
        )
        return self.return_to_parent(x, i, s, ticked)

    def eval_leaf(self, bb: Any, leaf: Any, is_leaf: Any) -> tuple[Any, Any]:
        """(status int8, blackboard) of leaf-table entry `leaf`."""
        run = self.leaf_fn
        if isinstance(leaf, int):
            return run(leaf)(bb)
        branches = [lambda b: (jnp.int8(_FAIL), b)] + [run(j) for j in range(len(self.leaves))]
        index = jnp.where(is_leaf, leaf + 1, 0)
        return lax.switch(index, branches, bb)

    def leaf_fn(self, j: int):
        """Leaf-table entry j as `bb -> (status int8 [], bb)` (a Condition writes nothing)."""
        node = self.leaves[j]

        def fn(b):
            if isinstance(node, Condition):
                out = jnp.asarray(node.fn(b))
                return jnp.where(out, jnp.int8(_SUC), jnp.int8(_FAIL)), b
            st, nb = node.fn(b)
            st = jnp.asarray(st).astype(jnp.int8)
            ok = (st == _RUN) | (st == _SUC) | (st == _FAIL)
            return jnp.where(ok, st, jnp.int8(_FAIL)), nb

        return fn

    def eval_leaf_batch(self, bb: Any, leaf: int, ticked: Any) -> tuple[Any, Any]:
        """Leaf `leaf` over the whole batch, only when some element ticks it (tick_batch).

        `ticked` bool [B] (or a static bool). One `lax.cond` on `any(ticked)`: under plain vmap a
        cond becomes a select and runs its branch for every element, here the branch is skipped
        when no element ticks the leaf. Inside, the leaf is vmapped and its writes are selected
        per element; only the blackboard fields the leaf writes pass through the cond.
        Returns (status int8 [B], blackboard).
        """
        fn = self.leaf_fn(leaf)
        fail = jnp.full((self.batch,), _FAIL, jnp.int8)
        if ticked is False:
            return fail, bb
        flat_bb, treedef = jax.tree.flatten(bb)
        written: list[bool] = []

        def probe(b):
            s, nb = fn(b)
            written[:] = [
                n is not o for n, o in zip(jax.tree.leaves(nb), jax.tree.leaves(b), strict=True)
            ]
            return s, nb

        jax.eval_shape(jax.vmap(probe), bb)  # which fields the leaf writes (trace only)
        mask = jnp.broadcast_to(jnp.asarray(ticked), (self.batch,))

        def writes(b):  # the leaf's status and only the fields it writes
            s, nb = fn(b)
            return s, [n for n, w in zip(jax.tree.leaves(nb), written, strict=True) if w]

        old = (fail, [o for o, w in zip(jax.tree.leaves(bb), written, strict=True) if w])
        sizes = () if isinstance(self.leaves[leaf], Condition) else self.compact
        s, outs = map_masked(writes, True if ticked is True else mask, bb, old, sizes)
        it = iter(outs)
        flat = [next(it) if w else old for old, w in zip(flat_bb, written, strict=True)]
        return s, jax.tree.unflatten(treedef, flat)

    def close(self, x: _Ctx, i: Any, kind: Any, mask: Any) -> _Ctx:
        """Close non-leaf i: compute its status from its children, stop, return to the parent."""
        m = self.m
        a = _and(mask, m.get(x.active, i))
        if a is False:
            return x
        end_i = m.get(m.end, i)
        within = (i + 1, end_i) if isinstance(i, int) else None
        param = m.get(m.param, i)
        own = m.get(x.status, i)
        count = m.get(x.count, i)
        child = i + 1
        cs = m.get(x.status, child) if not (isinstance(i, int) and child >= m.size) else _INV
        cands: list[tuple[Any, Any]] = []  # (is this kind, status)
        new_count = count
        resolved = m.get(x.resolved, i)
        cands.append((_eq(kind, Kind.SEQUENCE), _where(resolved, own, jnp.int8(_SUC))))
        cands.append((_eq(kind, Kind.SELECTOR), _where(resolved, own, jnp.int8(_FAIL))))
        is_par = _eq(kind, Kind.PARALLEL)
        if is_par is not False:
            par_s = self.parallel_status(x, i, param)
            cands.append((is_par, par_s))
        for k, table in c.STATUS_MAPS.items():
            is_k = _eq(kind, k)
            if is_k is not False:
                cands.append((is_k, jnp.asarray(table, jnp.int8)[cs]))
        succ, fail, run = _eq(cs, _SUC), _eq(cs, _FAIL), _eq(cs, _RUN)
        is_rep = _eq(kind, Kind.REPEAT)
        if is_rep is not False:
            rep_s = _where(fail, _FAIL, _where(succ, _where(count + 1 >= param, _SUC, _RUN), _RUN))
            cands.append((is_rep, rep_s))
            new_count = _where(_and(is_rep, succ), count + 1, new_count)
        is_repn = _eq(kind, Kind.REPEAT_UNTIL_N)
        if is_repn is not False:
            repn_s = _where(_and(succ, count + 1 >= param), _SUC, _RUN)
            cands.append((is_repn, repn_s))
            new_count = _where(_and(is_repn, succ), count + 1, new_count)
        is_retry = _eq(kind, Kind.RETRY)
        if is_retry is not False:
            retry_s = _where(fail, _where(count + 1 < param, _RUN, _FAIL), cs)
            cands.append((is_retry, retry_s))
            new_count = _where(_and(is_retry, fail), count + 1, new_count)
        is_timeout = _eq(kind, Kind.TIMEOUT)
        if is_timeout is not False:
            timed_out = _and(run, count > param)
            cands.append((is_timeout, _where(timed_out, _FAIL, cs)))
            new_count = _where(is_timeout, count + 1, new_count)
        is_oneshot = _eq(kind, Kind.ONESHOT)
        if is_oneshot is not False:
            latched = _not(_eq(count, 0))
            wanted = _where(_eq(param, int(OneShotPolicy.ON_COMPLETION)), _or(succ, fail), succ)
            latch_now = _and(_not(latched), wanted)
            cands.append((is_oneshot, _where(latched, count, cs)))
            new_count = _where(_and(is_oneshot, latch_now), cs, new_count)
        s: Any = jnp.int8(_INV)
        for is_k, st in cands:
            s = _where(is_k, st, s)
        s = jnp.asarray(s).astype(jnp.int8)
        if new_count is not count:
            x = x.replace(count=m.put(x.count, i, new_count, a))
        # py_trees Decorator.stop: a decorator that finishes halts a still-RUNNING child.
        is_dec = _not(_or(_or(_eq(kind, Kind.SEQUENCE), _eq(kind, Kind.SELECTOR)), is_par))
        done = _and(a, _not(_eq(s, _RUN)))
        if is_dec is not False:
            x = self.halt(
                x, child, end_i, _and(done, is_dec, run), (child, end_i) if within else None
            )
        if is_par is not False:
            x = self.parallel_stop(x, i, _and(done, is_par))
        x = x.replace(status=m.put(x.status, i, s, a))
        return self.return_to_parent(x, i, s, a)

    def parallel_status(self, x: _Ctx, i: Any, param: Any) -> Any:
        m = self.m
        if isinstance(m, _Static):
            kids = [m.get(x.status, k) for k in m.kids[i]]
            # axis 0: the children (entries are scalars, or [B] under tick_batch)
            any_fail = jnp.any(jnp.stack([k == _FAIL for k in kids]), axis=0)
            all_succ = jnp.all(jnp.stack([k == _SUC for k in kids]), axis=0)
            any_succ = jnp.any(jnp.stack([k == _SUC for k in kids]), axis=0)
        else:
            is_kid = m.parent == i
            st = x.status
            any_fail = jnp.any(is_kid & (st == _FAIL))
            all_succ = jnp.all(~is_kid | (st == _SUC))
            any_succ = jnp.any(is_kid & (st == _SUC))
        ok = _where(_eq(param, c.PAR_SUCCESS_ON_ONE), any_succ, all_succ)
        return jnp.where(any_fail, jnp.int8(_FAIL), jnp.where(ok, jnp.int8(_SUC), jnp.int8(_RUN)))

    def parallel_stop(self, x: _Ctx, i: Any, mask: Any) -> _Ctx:
        """py_trees Parallel.stop: halt the subtrees of its RUNNING children."""
        m = self.m
        if isinstance(m, _Static):
            st = x.status
            for k in m.kids[i]:
                x = self.halt(x, k, m.end[k], _and(mask, st[k] == _RUN), (k, m.end[k]))
            return x
        is_kid = m.parent == i
        branch = lax.cummax(jnp.where(is_kid, m.idx, -1))  # the child of i above each node
        in_sub = (m.idx > i) & (m.idx < m.end[i])
        running = x.status[jnp.maximum(branch, 0)] == _RUN
        halt = mask & in_sub & running
        return x.replace(status=jnp.where(halt, jnp.int8(_INV), x.status))


def _walk_static(t: _Ticker, x: _Ctx, program: Program, size: int) -> _Ctx:
    """The (node, enter/return) steps of a concrete program, unrolled in Python: only the steps
    the structure has are traced (the fast, structure-specialised tick)."""
    branches = np.asarray(program.step_branch)
    step_nodes = np.asarray(program.step_node)
    for s in range(2 * size):
        branch = int(branches[s])
        if branch == 0:
            continue
        i = int(step_nodes[s])
        kind = branch % c.NUM_KINDS
        if branch < c.NUM_KINDS:
            x = t.enter(x, i, kind, True)
        else:
            x = t.close(x, i, kind, True)
    return x


def _concrete(program: Program) -> bool:
    """Whether the program's arrays are known at trace time (closed over, not a traced arg)."""
    try:
        np.asarray(program.kind)
        np.asarray(program.step_node)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return False
    return True


def tick(
    program: Program, state: TreeState | PackedTreeState, blackboard: Any, join: str = "auto"
) -> tuple[jax.Array, TreeState | PackedTreeState, Any, Trace]:
    """Tick the tree once: `(root_status int8[], state, blackboard, trace)`.

    Pure and jit/vmap/scan-able. Arrays of `state` are [max_nodes]; vmap over leading axes of
    any of (program, state, blackboard). `join` (JOIN_MODES): how a concrete program's tick
    rebuilds its per-node vectors; performance only, the results are the same. A
    `PackedTreeState` comes back packed: a concrete program's tick returns the words its
    control logic computes (behind an optimisation barrier), whatever `join`.
    """
    packed = isinstance(state, PackedTreeState)
    if not _concrete(program) and packed:
        root, new_state, bb, trace = tick(program, unpack_state(state), blackboard, join)
        return root, pack_state(new_state), bb, trace
    if _concrete(program):
        if np.ndim(program.kind) != 1:
            raise ValueError(
                "tick: this program is stacked (shape "
                f"{np.shape(program.kind)}); jax.vmap over its leading axis"
            )
        store: _Static | _Traced = _Static(program, join)
    else:
        store = _Traced(program)
    if state.count.shape != (store.size,) or (not packed and state.status.shape != (store.size,)):
        shape = state.count.shape if packed else state.status.shape
        raise ValueError(
            f"tick: the state's vectors have shape {shape}, expected ({store.size},) "
            f"for max_nodes={store.size}; use bt.init(program)"
        )
    t = _Ticker(program, store)
    x, status0, base = _begin(store, state, blackboard, acted=jnp.int32(-1))
    if isinstance(store, _Static):
        x = _walk_static(t, x, program, store.size)
    else:

        def body(s, x):
            branch = program.step_branch[s]
            i = program.step_node[s]
            kind = store.kind[i]
            x = t.enter(x, i, kind, (branch > 0) & (branch < c.NUM_KINDS))
            return t.close(x, i, kind, branch > c.NUM_KINDS)

        x = lax.fori_loop(0, 2 * store.size, body, x)
    new_state, ticked = _end(store, x, state, status0, base)
    status = unpack_state(new_state).status if packed else new_state.status
    trace = Trace(status=status, ticked=ticked, acted=x.acted)
    return _root_status(new_state), new_state, x.blackboard, trace


def _begin(
    store: _Static | _Traced,
    state: TreeState | PackedTreeState,
    blackboard: Any,
    acted: jax.Array,
) -> tuple[_Ctx, jax.Array | None, tuple]:
    """The walk's context at the start of a tick: ``state``'s vectors in ``store``'s form, and
    the int8 status (None for a packed state) and those vectors, from which :func:`_end` keeps
    what the walk left alone. A packed state (concrete programs only) is read entry by entry
    from its words."""
    if isinstance(state, PackedTreeState):
        status0 = None
        status_items, cursor_items = _split_packed(state)
    else:
        status0 = state.status.astype(jnp.int8)
        status_items, cursor_items = store.split(status0), store.split(state.cursor)
    base = (status_items, cursor_items, store.split(state.count))
    x = _Ctx(
        status=base[0],
        cursor=base[1],
        count=base[2],
        active=store.flags(store.size),
        resolved=store.flags(store.size),
        blackboard=blackboard,
        acted=acted,
    )
    return x, status0, base


def _end(
    store: _Static | _Traced,
    x: _Ctx,
    state: TreeState | PackedTreeState,
    status0: jax.Array | None,
    base: tuple,
) -> tuple[TreeState | PackedTreeState, jax.Array]:
    """The tree state after the walk ``x`` (packed as ``state`` is) and which nodes it ticked
    (bool, the count's shape); the bit widths let a concrete program's vectors be rebuilt
    through packed words."""
    no_flags = store.flags(store.size)
    ticked = store.join(x.active, bool, jnp.zeros(state.count.shape, bool), no_flags, bits=1)
    count = store.join(x.count, jnp.int32, state.count, base[2])
    cursor_bits = _cursor_bits(store.size)
    if isinstance(state, PackedTreeState):
        if not (store._written(x.status, base[0]) or store._written(x.cursor, base[1])):
            return PackedTreeState(words=state.words, count=count), ticked
        entries = [_shared_entry(sv, cv) for sv, cv in zip(x.status, x.cursor, strict=True)]
        words = _pack_words(entries, _entry_layout(store.size)[0], split=True)
        return PackedTreeState(words=tuple(words), count=count), ticked
    status, cursor = store.join_status_cursor(
        (x.status, status0, base[0], jnp.int8),
        (x.cursor, state.cursor, base[1], state.cursor.dtype),
        cursor_bits,
    )
    return TreeState(status=status, cursor=cursor, count=count), ticked


def map_masked(fn: Any, mask: Any, operand: Any, out: Any, compact: tuple[int, ...] = ()) -> Any:
    """`out` [B, ...] with `fn` (one element of `operand` [B, ...] -> one element of `out`)
    applied where `mask` bool [B] (or the static `True`: everywhere), computed only when some
    element needs it (the cost of a leaf only when ticked, docs/design.md#trees).

    Without `compact`, one `lax.cond` on `any(mask)` around `fn` vmapped over the whole batch,
    its results selected per element. `compact` (ascending sizes below B): the elements that
    need it gathered into the smallest size that holds them, `fn` vmapped over those and its
    results scattered back; more than every size: the whole batch as without it.
    """
    if mask is True:
        return jax.vmap(fn)(operand)
    batch = int(jnp.shape(mask)[0])

    def run(x):
        new = jax.vmap(fn)(x)

        def pick(n, o):
            return jnp.where(jnp.reshape(mask, mask.shape + (1,) * (jnp.ndim(n) - 1)), n, o)

        return jax.tree.map(pick, new, out)

    def skip(x):
        return out

    def run_gathered(size):
        def gathered(x):
            # the elements that need it (at most `size`) gathered, `fn` vmapped over them and
            # its results scattered back; unused slots index past the batch, dropped
            idx = jnp.nonzero(mask, size=size, fill_value=batch)[0]
            sub = jax.tree.map(lambda a: jnp.take(a, idx, axis=0, mode="clip"), x)
            new = jax.vmap(fn)(sub)
            return jax.tree.map(lambda n, o: o.at[idx].set(n, mode="drop"), new, out)

        return gathered

    if not compact:
        return lax.cond(jnp.any(mask), run, skip, operand)
    # branch 0: no element needs it; 1..len(compact): the smallest size that holds them;
    # len(compact) + 1: the whole batch
    count = jnp.sum(mask)
    branch = jnp.where(count == 0, 0, 1 + jnp.sum(count > jnp.asarray(compact)))
    branches = [skip] + [run_gathered(size) for size in compact] + [run]
    return lax.switch(branch, branches, operand)


def tick_batch(
    program: Program,
    state: TreeState | PackedTreeState,
    blackboard: Any,
    mask: Any = None,
    compact: int | tuple[int, ...] | None = None,
) -> tuple[jax.Array, TreeState | PackedTreeState, Any, Trace]:
    """Tick B trees in lockstep, computing a leaf only when some of them ticks it.

    Same results as `jax.vmap(lambda s, b: bt.tick(program, s, b))` (docs/design.md#trees: "a
    leaf costs only when ticked"): under plain vmap every leaf runs for every element on every
    tick, here each leaf is one `lax.cond` on "any element ticks it" around the leaf vmapped over
    the batch.
    `compact` (an int, or a tuple of ints: sub-batch sizes): an Action leaf that `count` copies
    tick runs on those copies alone, gathered into the smallest size >= `count` and scattered
    back, so that an expensive leaf few copies need (a policy when the episodes are out of step)
    costs about its share of the batch; more ticking copies than every size run the whole batch
    as without it (sizes >= B are never used). Conditions always run whole.
    `program`: concrete (closed over: code specialised to its structure), traced (one structure
    for the batch), or stacked [B, max_nodes] (one structure per element, concrete or traced:
    a mixed-shape population; see `_tick_mixed`); `state` arrays are [B, max_nodes]
    (`jax.vmap(lambda _: bt.init(program))(jnp.arange(B))`), every blackboard leaf has leading
    axis B. `mask` bool [B] (default all): elements left out are not ticked at all (state,
    blackboard unchanged, trace all INVALID-untouched / not ticked / acted -1). Returns
    `(root_status int8 [B], state, blackboard, trace)` with a leading B axis on every array.
    """
    if isinstance(state, PackedTreeState):  # ticked unpacked: its vectors are [B, N] arrays
        root, new_state, bb, trace = tick_batch(
            program, unpack_state(state), blackboard, mask=mask, compact=compact
        )
        return root, pack_state(new_state), bb, trace
    mixed = not _concrete(program) or np.ndim(program.kind) != 1
    if mixed and np.ndim(program.kind) not in (1, 2):
        raise ValueError(
            f"tick_batch: program arrays must be [N] or [B, N], got {np.shape(program.kind)}"
        )
    size = int(np.shape(program.kind)[-1])
    if state.status.ndim != 2 or state.status.shape[1] != size:
        raise ValueError(
            f"tick_batch: state.status has shape {state.status.shape}, expected (B, {size}); "
            "use jax.vmap(lambda _: bt.init(program))(jnp.arange(B))"
        )
    batch = int(state.status.shape[0])
    for path, leaf in jax.tree_util.tree_flatten_with_path(blackboard)[0]:
        if jnp.ndim(leaf) < 1 or jnp.shape(leaf)[0] != batch:
            raise ValueError(
                f"tick_batch: blackboard field {jax.tree_util.keystr(path)} has shape "
                f"{jnp.shape(leaf)}, expected a leading batch axis of {batch}"
            )
    if mask is None:
        root: Any = True
    else:
        root = jnp.asarray(mask, bool)
        if root.shape != (batch,):
            raise ValueError(f"tick_batch: mask must have shape ({batch},), got {root.shape}")
    sizes = _compact_sizes(compact, batch)
    if mixed:
        if np.ndim(program.kind) == 1:  # one traced structure for the whole batch
            program = jax.tree.map(lambda a: jnp.broadcast_to(a, (batch, *a.shape)), program)
        elif np.shape(program.kind)[0] != batch:
            raise ValueError(
                f"tick_batch: {np.shape(program.kind)[0]} stacked programs for a batch of {batch}"
            )
        return _tick_mixed(program, state, blackboard, root, sizes)
    store = _StaticBatch(program, batch)
    t = _Ticker(program, store, batch=batch, root=root, compact=sizes)
    x, status0, base = _begin(store, state, blackboard, acted=jnp.full((batch,), -1, jnp.int32))
    x = _walk_static(t, x, program, size)
    new_state, ticked = _end(store, x, state, status0, base)
    acted = jnp.broadcast_to(jnp.asarray(x.acted, jnp.int32), (batch,))
    trace = Trace(status=new_state.status, ticked=ticked, acted=acted)
    return new_state.status[:, 0], new_state, x.blackboard, trace


def _compact_sizes(compact: Any, batch: int) -> tuple[int, ...]:
    """tick_batch's `compact` as ascending distinct sizes below `batch` (() when off)."""
    if compact is None:
        return ()
    sizes = (compact,) if isinstance(compact, int) else tuple(compact)
    if not sizes or any(not isinstance(n, int) or isinstance(n, bool) or n < 1 for n in sizes):
        raise ValueError(
            f"tick_batch: compact must be a positive int, a tuple of them or None, got {compact!r}"
        )
    return tuple(sorted({n for n in sizes if n < batch}))


def _tick_mixed(
    program: Program, state: TreeState, blackboard: Any, root: Any, compact: tuple[int, ...]
) -> tuple[jax.Array, TreeState, Any, Trace]:
    """tick_batch for B different structures (program arrays [B, N], concrete or traced).

    The fixed-trip walk over schedule steps is shared (2N steps, the common node budget); the
    control flow of every step is vmapped over the members (each at its own node), while the
    leaves are evaluated batched between the control halves: leaf j once per step, under one
    `lax.cond` on "some member ticks leaf j now" (`eval_leaf_batch`), so a leaf costs only on
    the steps where some member ticks it, as for one structure.
    """
    batch, size = np.shape(program.kind)
    num_leaves = len(program.leaves)
    root_b = jnp.broadcast_to(jnp.asarray(root, bool), (batch,))
    leaf_ticker = _Ticker(program, _Traced(program), batch=batch, compact=compact)

    def member(p: Program, root_i: Any) -> _Ticker:
        return _Ticker(p, _Traced(p), root=root_i)

    def control(p, root_i, x, s):
        branch, i = p.step_branch[s], p.step_node[s]
        kind = p.kind[i]
        x, ticked = member(p, root_i).enter_control(
            x, i, kind, (branch > 0) & (branch < c.NUM_KINDS)
        )
        return x, jnp.asarray(ticked, bool), p.leaf[i]

    def finish(p, root_i, x, s, status, ticked):
        branch, i = p.step_branch[s], p.step_node[s]
        kind = p.kind[i]
        t = member(p, root_i)
        x = t.leaf_return(x, i, kind, status, ticked)
        return t.close(x, i, kind, branch > c.NUM_KINDS)

    no_bb = jax.tree.map(lambda _: None, blackboard)

    def body(s, x):
        bb = x.blackboard
        x = x.replace(blackboard=no_bb)
        x, ticked, leaf = jax.vmap(control, in_axes=(0, 0, 0, None))(program, root_b, x, s)
        status = jnp.full((batch,), _FAIL, jnp.int8)
        for j in range(num_leaves):
            mask = ticked & (leaf == j)
            s_j, bb = leaf_ticker.eval_leaf_batch(bb, j, mask)
            status = jnp.where(mask, s_j, status)
        x = jax.vmap(finish, in_axes=(0, 0, 0, None, 0, 0))(program, root_b, x, s, status, ticked)
        return x.replace(blackboard=bb)

    false = jnp.zeros((batch, size), bool)
    x = _Ctx(
        status=state.status.astype(jnp.int8),
        cursor=state.cursor,
        count=state.count,
        active=false,
        resolved=false,
        blackboard=blackboard,
        acted=jnp.full((batch,), -1, jnp.int32),
    )
    x = lax.fori_loop(0, 2 * size, body, x)
    new_state = TreeState(
        status=x.status.astype(jnp.int8),
        cursor=x.cursor.astype(state.cursor.dtype),
        count=x.count.astype(jnp.int32),
    )
    trace = Trace(status=new_state.status, ticked=x.active, acted=x.acted)
    return new_state.status[:, 0], new_state, x.blackboard, trace
