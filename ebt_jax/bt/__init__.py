"""Behavior-tree interpreter: py_trees semantics as a pure, jit/vmap/scan-able JAX tick.

Write a tree with the node classes, `compile` it to arrays, `init` its state, `tick` it:

    program = bt.compile(tree, example_blackboard=bb)
    state = bt.init(program)
    status, state, bb, trace = bt.tick(program, state, bb)

Imports nothing else of ebt_jax.
"""

from ebt_jax.bt.compiler import Kind, LeafTable, Program, compile, index, stack, validate_leaves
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
from ebt_jax.bt.runtime import Trace, TreeState, init, tick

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
    "TreeState",
    "compile",
    "index",
    "init",
    "stack",
    "tick",
    "ascii_tree",
    "dot_tree",
    "to_btcpp_xml",
    "to_py_trees",
    "unicode_tree",
    "validate_leaves",
]
