"""Tree description: statuses, leaves, composites and decorators (py_trees vocabulary).

These are plain, immutable Python objects: a tree is written with them, then `bt.compile`
validates it and turns it into arrays. Nothing here touches JAX.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Callable
from collections.abc import Sequence as SequenceType
from typing import Any


class Status(enum.IntEnum):
    """Node status, stored as int8 in states and traces (py_trees' four statuses)."""

    INVALID = 0  # not ticked yet, or halted (py_trees' stop(INVALID))
    RUNNING = 1
    SUCCESS = 2
    FAILURE = 3


class OneShotPolicy(enum.IntEnum):
    """When a OneShot latches its child's result (py_trees.common.OneShotPolicy)."""

    ON_COMPLETION = 1  # latch SUCCESS or FAILURE
    ON_SUCCESSFUL_COMPLETION = 2  # latch SUCCESS only; failures are rerun


@dataclasses.dataclass(frozen=True)
class SuccessOnAll:
    """Parallel policy: SUCCESS when every child succeeded (py_trees ParallelPolicy.SuccessOnAll)."""

    synchronise: bool = True  # skip children that already succeeded while the parallel runs


@dataclasses.dataclass(frozen=True)
class SuccessOnOne:
    """Parallel policy: SUCCESS when one child succeeded and none failed (py_trees SuccessOnOne)."""


class Node:
    """Base of every tree node; `name` must be unique within a tree."""

    name: str

    @property
    def children(self) -> tuple[Node, ...]:
        return ()


@dataclasses.dataclass(frozen=True, eq=False)
class Condition(Node):
    """Leaf: `fn(blackboard) -> bool[]`; SUCCESS when true, FAILURE otherwise; never writes."""

    name: str
    fn: Callable[[Any], Any]


@dataclasses.dataclass(frozen=True, eq=False)
class Action(Node):
    """Leaf: `fn(blackboard) -> (status int[], blackboard)`; RUNNING/SUCCESS/FAILURE.

    A returned INVALID (or any other value) is read as FAILURE: a traced value cannot raise.
    """

    name: str
    fn: Callable[[Any], tuple[Any, Any]]


@dataclasses.dataclass(frozen=True, eq=False)
class _Composite(Node):
    name: str
    children_: tuple[Any, ...]

    @property
    def children(self) -> tuple[Node, ...]:
        return tuple(self.children_)


class Sequence(_Composite):
    """Ticks children in order until one does not succeed (py_trees composites.Sequence).

    memory=True resumes at the child that was RUNNING; memory=False (reactive, the default)
    restarts from the first child every tick and halts the children after the one that stopped it.
    """

    def __init__(self, name: str, children: SequenceType[Node], memory: bool = False):
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "children_", tuple(children) if children is not None else ())
        object.__setattr__(self, "memory", bool(memory))


class Fallback(_Composite):
    """Ticks children in order until one succeeds or runs (py_trees composites.Selector).

    memory=True resumes at the child that was RUNNING; memory=False (reactive, the default)
    restarts from the first child every tick and halts a previously running later child.
    """

    def __init__(self, name: str, children: SequenceType[Node], memory: bool = False):
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "children_", tuple(children) if children is not None else ())
        object.__setattr__(self, "memory", bool(memory))


Selector = Fallback


class Parallel(_Composite):
    """Ticks every child each tick (py_trees composites.Parallel); FAILURE if any child failed."""

    def __init__(
        self,
        name: str,
        children: SequenceType[Node],
        policy: SuccessOnAll | SuccessOnOne | type | None = None,
    ):
        policy = SuccessOnAll() if policy is None else policy
        if policy in (SuccessOnAll, SuccessOnOne):  # the class itself: its defaults
            policy = policy()
        if not isinstance(policy, SuccessOnAll | SuccessOnOne):
            raise TypeError(
                f"Parallel {name!r}: policy must be bt.SuccessOnAll(...) or bt.SuccessOnOne(), "
                f"got {policy!r}"
            )
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "children_", tuple(children) if children is not None else ())
        object.__setattr__(self, "policy", policy)


class Decorator(_Composite):
    """One child whose result is transformed; subclasses set `update` semantics by kind."""

    def __init__(self, name: str, child: Node | SequenceType[Node]):
        children = (child,) if isinstance(child, Node) else tuple(child)
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "children_", children)

    @property
    def child(self) -> Node:
        return self.children_[0]


class Inverter(Decorator):
    """SUCCESS <-> FAILURE, RUNNING passes through (py_trees decorators.Inverter)."""


class SuccessIsRunning(Decorator):
    """Child SUCCESS -> RUNNING (py_trees decorators.SuccessIsRunning)."""


class SuccessIsFailure(Decorator):
    """Child SUCCESS -> FAILURE (py_trees decorators.SuccessIsFailure)."""


class FailureIsSuccess(Decorator):
    """Child FAILURE -> SUCCESS (py_trees decorators.FailureIsSuccess)."""


class FailureIsRunning(Decorator):
    """Child FAILURE -> RUNNING (py_trees decorators.FailureIsRunning)."""


class RunningIsFailure(Decorator):
    """Child RUNNING -> FAILURE, halting the child (py_trees decorators.RunningIsFailure)."""


class RunningIsSuccess(Decorator):
    """Child RUNNING -> SUCCESS, halting the child (py_trees decorators.RunningIsSuccess)."""


class PassThrough(Decorator):
    """Child status unchanged (py_trees decorators.PassThrough)."""


class _Counted(Decorator):
    def __init__(self, name: str, child: Node | SequenceType[Node], n: int):
        super().__init__(name, child)
        object.__setattr__(self, "n", n)


class Repeat(_Counted):
    """SUCCESS after n child successes, RUNNING in between, FAILURE on a child failure.

    py_trees decorators.Repeat(num_success=n): one child completion per tick (no inner loop).
    """


class Retry(_Counted):
    """FAILURE after n child failures, RUNNING in between, SUCCESS on a child success.

    py_trees decorators.Retry(num_failures=n): one child completion per tick (no inner loop).
    """


class RepeatUntilNSuccesses(_Counted):
    """The paper's RepN: SUCCESS only once the child has succeeded n times, RUNNING until then.

    Unlike Repeat, a child FAILURE does not abort: it is retried on the next tick (count kept).
    Not in py_trees; the count restarts whenever the decorator is entered while not RUNNING.
    """


class Timeout(Decorator):
    """FAILURE (halting the child) if the child is still RUNNING more than `ticks` ticks later.

    py_trees decorators.Timeout measures wall-clock seconds from initialise; here the clock is the
    tick count: entered (not RUNNING) on tick t0, it times out on the first tick t > t0 + ticks
    on which the child is RUNNING — py_trees' rule with one tick per second.
    """

    def __init__(self, name: str, child: Node | SequenceType[Node], ticks: int):
        super().__init__(name, child)
        object.__setattr__(self, "n", ticks)

    @property
    def ticks(self) -> int:
        return self.n


class OneShot(Decorator):
    """Ticks the child until it completes once (per policy), then returns that status forever.

    py_trees decorators.OneShot: the latch survives halting; the child is no longer ticked.
    """

    def __init__(
        self,
        name: str,
        child: Node | SequenceType[Node],
        policy: OneShotPolicy = OneShotPolicy.ON_COMPLETION,
    ):
        super().__init__(name, child)
        try:
            policy = OneShotPolicy(policy)
        except ValueError:
            raise ValueError(
                f"OneShot {name!r}: policy must be a bt.OneShotPolicy "
                f"({', '.join(p.name for p in OneShotPolicy)}), got {policy!r}"
            ) from None
        object.__setattr__(self, "policy", policy)
