"""Behavior-tree interpreter: py_trees semantics as a pure, jit/vmap/scan-able JAX tick.

Write a tree with the node classes, `compile` it to arrays, `init` its state, `tick` it:

    program = bt.compile(tree, example_blackboard=bb)
    state = bt.init(program)
    status, state, bb, trace = bt.tick(program, state, bb)

For B episodes in lockstep, `bt.tick_batch(program, states, bbs)` gives the results of
`jax.vmap(bt.tick)` but computes a leaf only on ticks where some element ticks it. A state
carried through many ticks can be packed (`bt.pack_state`: each node's status and cursor in a
few uint32 words, `bt.unpack_state` back): both ticks take and return it, with the same results.

Two specialisations of one tick: close over the program (`jax.jit(lambda s, b:
bt.tick(program, s, b))`) for code specialised to the structure (fast), or pass it as an
argument / vmap over `bt.stack([...])` so that one compilation serves every structure of the
same leaf table and `max_nodes`.

Structure is data: a tree over a leaf table and node budget N is four int32 arrays in pre-order
(kind, param, leaf, arity; `bt.encoding(program)`), and `bt.assemble(kind, param, leaf, arity,
leaves)` turns them into a program with pure array code, so a population of different shapes
([P, N] arrays, e.g. made by genetic operators on device) is one pytree. It ticks under
`jax.vmap(bt.tick)`, or under `bt.tick_batch` with the stacked program (one structure per batch
element), where each leaf is still computed only on steps where some member ticks it. A leaf
entry may be used by several nodes. `bt.complexity` gives a tree's nodes and depth.
`bt.read_btcpp_xml` / `bt.read_tree_file` read a tree over a leaf table back from the
BehaviorTree.CPP XML that `bt.to_btcpp_xml` writes.

Semantics are py_trees 2.6.0's, node for node, with these documented choices: Timeout counts
ticks (py_trees' wall-clock rule with one tick per second); RepeatUntilNSuccesses (the paper's
RepN, absent from py_trees) retries child failures; an Action status other than RUNNING,
SUCCESS or FAILURE is read as FAILURE.

Imports nothing else of ebt_jax.
"""

from ebt_jax.bt.compiler import (
    Kind,
    LeafTable,
    Program,
    assemble,
    check_structure,
    compile,
    complexity,
    encoding,
    ends_its_tick,
    index,
    stack,
    structure_arrays,
    validate_leaves,
)
from ebt_jax.bt.display import ascii_tree, dot_tree, to_btcpp_xml, to_py_trees, unicode_tree
from ebt_jax.bt.nodes import (
    Action,
    Condition,
    Decorator,
    FailureIsRunning,
    FailureIsSuccess,
    Fallback,
    Inverter,
    Node,
    OneShot,
    OneShotPolicy,
    Parallel,
    PassThrough,
    Repeat,
    RepeatUntilNSuccesses,
    Retry,
    RunningIsFailure,
    RunningIsSuccess,
    Selector,
    Sequence,
    Status,
    SuccessIsFailure,
    SuccessIsRunning,
    SuccessOnAll,
    SuccessOnOne,
    Timeout,
)
from ebt_jax.bt.read import TreeFileError, read_btcpp_xml, read_tree_file
from ebt_jax.bt.runtime import (
    PackedTreeState,
    Trace,
    TreeState,
    init,
    map_masked,
    pack_state,
    tick,
    tick_batch,
    unpack_state,
)

__all__ = [
    "Action",
    "Condition",
    "Decorator",
    "Fallback",
    "FailureIsRunning",
    "FailureIsSuccess",
    "Inverter",
    "Kind",
    "LeafTable",
    "Node",
    "OneShot",
    "OneShotPolicy",
    "PackedTreeState",
    "Parallel",
    "PassThrough",
    "Program",
    "Repeat",
    "RepeatUntilNSuccesses",
    "Retry",
    "RunningIsFailure",
    "RunningIsSuccess",
    "Selector",
    "Sequence",
    "Status",
    "SuccessIsFailure",
    "SuccessIsRunning",
    "SuccessOnAll",
    "SuccessOnOne",
    "Timeout",
    "Trace",
    "TreeFileError",
    "TreeState",
    "assemble",
    "check_structure",
    "compile",
    "complexity",
    "encoding",
    "index",
    "init",
    "pack_state",
    "read_btcpp_xml",
    "read_tree_file",
    "stack",
    "structure_arrays",
    "tick",
    "tick_batch",
    "unpack_state",
    "map_masked",
    "ends_its_tick",
    "ascii_tree",
    "dot_tree",
    "to_btcpp_xml",
    "to_py_trees",
    "unicode_tree",
    "validate_leaves",
]
