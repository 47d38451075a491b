"""Conformance with py_trees 2.6.0: tree specs built both as ebt-jax trees and as py_trees trees.

A spec is a nested tuple: ("cond", k) | ("act", k) | ("seq", memory, [kids]) |
("sel", memory, [kids]) | ("par", policy, [kids]) with policy in {"all", "all_sync", "one"} |
("dec", kind, param, kid). Leaves are driven by a script on the blackboard: condition k reads
`cond[k, t]` (tick t), action k reads `act[k, calls[k]]` (its own call count) and appends k to
a running hash `trail`, so order and number of leaf ticks are checked too.

:func:`random_spec` draws trees with every node kind; :func:`run_py_trees` ticks the py_trees
twin and :func:`run_ebt` the compiled program, each returning per-tick statuses, leaf call
counts and the trail. The tests (``tests/bt``) and the fuzzer (``experiments/fuzz.py``) share
this module. Not imported by ``ebt_jax.bt`` itself (py_trees is needed only here).
"""

from __future__ import annotations

import contextlib

import jax.numpy as jnp
import numpy as np
import py_trees
from jax import lax

from ebt_jax import bt

S = bt.Status
PT = py_trees.common.Status
TO_PT = {S.INVALID: PT.INVALID, S.RUNNING: PT.RUNNING, S.SUCCESS: PT.SUCCESS, S.FAILURE: PT.FAILURE}
FROM_PT = {v: int(k) for k, v in TO_PT.items()}
TRAIL_MOD = 1_000_003

DECORATORS = (
    "inverter",
    "success_is_running",
    "success_is_failure",
    "failure_is_success",
    "failure_is_running",
    "running_is_failure",
    "running_is_success",
    "pass_through",
    "repeat",
    "retry",
    "repeat_until_n",
    "timeout",
    "oneshot",
)


def make_leaf_table(num_conditions: int, num_actions: int) -> bt.LeafTable:
    """Leaves C0.. and A0.. reading the scripted blackboard."""
    leaves = []
    for k in range(num_conditions):
        leaves.append(bt.Condition(f"C{k}", lambda b, k=k: b["cond"][k, b["t"]] == int(S.SUCCESS)))

    def action(b, k):
        status = b["act"][k, b["calls"][k]]
        out = dict(b)
        out["calls"] = b["calls"].at[k].add(1)
        out["trail"] = (b["trail"] * 7 + k + 1) % TRAIL_MOD
        return status, out

    for k in range(num_actions):
        leaves.append(bt.Action(f"A{k}", lambda b, k=k: action(b, k)))
    return bt.LeafTable(leaves)


def make_blackboard(cond: np.ndarray, act: np.ndarray) -> dict:
    """cond int8 [Lc, T] statuses per tick, act int8 [La, T] statuses per call."""
    return {
        "t": jnp.int32(0),
        "cond": jnp.asarray(cond, jnp.int8),
        "act": jnp.asarray(act, jnp.int8),
        "calls": jnp.zeros(act.shape[0], jnp.int32),
        "trail": jnp.int32(0),
    }


def to_ebt(spec, table: bt.LeafTable, counter=None) -> bt.Node:
    """The ebt-jax tree of a spec; a leaf used again is a new node of the same table entry."""
    counter = counter if counter is not None else [0, set()]
    counter[0] += 1
    name = f"n{counter[0]}"
    tag = spec[0]
    if tag in ("cond", "act"):
        entry = table.leaves[table.index[f"{'C' if tag == 'cond' else 'A'}{spec[1]}"]]
        if entry.name not in counter[1]:
            counter[1].add(entry.name)
            return entry
        return type(entry)(f"{entry.name}_{name}", entry.fn)
    if tag in ("seq", "sel"):
        kids = [to_ebt(k, table, counter) for k in spec[2]]
        cls = bt.Sequence if tag == "seq" else bt.Fallback
        return cls(f"{tag}_{name}", kids, memory=spec[1])
    if tag == "par":
        policy = {
            "all": bt.SuccessOnAll(synchronise=False),
            "all_sync": bt.SuccessOnAll(synchronise=True),
            "one": bt.SuccessOnOne(),
        }[spec[1]]
        return bt.Parallel(f"par_{name}", [to_ebt(k, table, counter) for k in spec[2]], policy)
    _, kind, param, kid = spec
    child = to_ebt(kid, table, counter)
    nm = f"{kind}_{name}"
    return {
        "inverter": lambda: bt.Inverter(nm, child),
        "success_is_running": lambda: bt.SuccessIsRunning(nm, child),
        "success_is_failure": lambda: bt.SuccessIsFailure(nm, child),
        "failure_is_success": lambda: bt.FailureIsSuccess(nm, child),
        "failure_is_running": lambda: bt.FailureIsRunning(nm, child),
        "running_is_failure": lambda: bt.RunningIsFailure(nm, child),
        "running_is_success": lambda: bt.RunningIsSuccess(nm, child),
        "pass_through": lambda: bt.PassThrough(nm, child),
        "repeat": lambda: bt.Repeat(nm, child, param),
        "retry": lambda: bt.Retry(nm, child, param),
        "repeat_until_n": lambda: bt.RepeatUntilNSuccesses(nm, child, param),
        "timeout": lambda: bt.Timeout(nm, child, param),
        "oneshot": lambda: bt.OneShot(
            nm,
            child,
            bt.OneShotPolicy.ON_COMPLETION
            if param == 1
            else bt.OneShotPolicy.ON_SUCCESSFUL_COMPLETION,
        ),
    }[kind]()


class RefRepeatUntilNSuccesses(py_trees.decorators.Decorator):
    """Reference RepN for py_trees (which has none): SUCCESS after n child successes."""

    def __init__(self, name, child, n):
        super().__init__(name=name, child=child)
        self.n = n
        self.successes = 0

    def initialise(self):
        self.successes = 0

    def update(self):
        if self.decorated.status == PT.SUCCESS:
            self.successes += 1
            return PT.SUCCESS if self.successes >= self.n else PT.RUNNING
        return PT.RUNNING


class Clock:
    """Stands in for the `time` module of py_trees.decorators: one tick = one second."""

    def __init__(self):
        self.now = 0.0

    def monotonic(self):
        return self.now


class Script:
    """Host-side twin of the scripted blackboard for the py_trees leaves."""

    def __init__(self, cond: np.ndarray, act: np.ndarray):
        self.cond, self.act = np.asarray(cond), np.asarray(act)
        self.t = 0
        self.calls = np.zeros(self.act.shape[0], np.int64)
        self.trail = 0


class RefCondition(py_trees.behaviour.Behaviour):
    def __init__(self, name, k, script):
        super().__init__(name)
        self.k, self.script = k, script

    def update(self):
        return TO_PT[S(int(self.script.cond[self.k, self.script.t]))]


class RefAction(py_trees.behaviour.Behaviour):
    def __init__(self, name, k, script):
        super().__init__(name)
        self.k, self.script = k, script

    def update(self):
        sc = self.script
        status = int(sc.act[self.k, sc.calls[self.k]])
        sc.calls[self.k] += 1
        sc.trail = (sc.trail * 7 + self.k + 1) % TRAIL_MOD
        return TO_PT[S(status)] if status in (1, 2, 3) else PT.FAILURE


def to_py_trees(spec, script: Script, counter=None) -> py_trees.behaviour.Behaviour:
    counter = counter if counter is not None else [0]
    counter[0] += 1
    name = f"n{counter[0]}"
    tag = spec[0]
    if tag == "cond":
        return RefCondition(f"C{spec[1]}", spec[1], script)
    if tag == "act":
        return RefAction(f"A{spec[1]}", spec[1], script)
    if tag in ("seq", "sel"):
        kids = [to_py_trees(k, script, counter) for k in spec[2]]
        cls = py_trees.composites.Sequence if tag == "seq" else py_trees.composites.Selector
        return cls(f"{tag}_{name}", memory=spec[1], children=kids)
    if tag == "par":
        pol = py_trees.common.ParallelPolicy
        policy = {
            "all": lambda: pol.SuccessOnAll(synchronise=False),
            "all_sync": lambda: pol.SuccessOnAll(synchronise=True),
            "one": lambda: pol.SuccessOnOne(),
        }[spec[1]]()
        kids = [to_py_trees(k, script, counter) for k in spec[2]]
        return py_trees.composites.Parallel(f"par_{name}", policy=policy, children=kids)
    _, kind, param, kid = spec
    child = to_py_trees(kid, script, counter)
    nm = f"{kind}_{name}"
    d = py_trees.decorators
    return {
        "inverter": lambda: d.Inverter(nm, child),
        "success_is_running": lambda: d.SuccessIsRunning(nm, child),
        "success_is_failure": lambda: d.SuccessIsFailure(nm, child),
        "failure_is_success": lambda: d.FailureIsSuccess(nm, child),
        "failure_is_running": lambda: d.FailureIsRunning(nm, child),
        "running_is_failure": lambda: d.RunningIsFailure(nm, child),
        "running_is_success": lambda: d.RunningIsSuccess(nm, child),
        "pass_through": lambda: d.PassThrough(nm, child),
        "repeat": lambda: d.Repeat(nm, child, num_success=param),
        "retry": lambda: d.Retry(nm, child, num_failures=param),
        "repeat_until_n": lambda: RefRepeatUntilNSuccesses(nm, child, param),
        "timeout": lambda: d.Timeout(nm, child, duration=float(param)),
        "oneshot": lambda: d.OneShot(
            nm,
            child,
            py_trees.common.OneShotPolicy.ON_COMPLETION
            if param == 1
            else py_trees.common.OneShotPolicy.ON_SUCCESSFUL_COMPLETION,
        ),
    }[kind]()


@contextlib.contextmanager
def tick_clock():
    """py_trees' decorators read a :class:`Clock` for the duration (Timeout: one tick = 1 s)."""
    original = py_trees.decorators.time
    try:
        yield lambda clock: setattr(py_trees.decorators, "time", clock)
    finally:
        py_trees.decorators.time = original


def run_ebt(program: bt.Program, cond, act, ticks: int, join: str = "auto", packed: bool = False):
    """Tick ``program`` ``ticks`` times on the scripted blackboard (a ``lax.scan``; jit/vmap-able
    over programs of one leaf table): statuses [T, max_nodes], calls [T, La], trail [T];
    ``join``: how a concrete program's per-node vectors are rebuilt (``bt.tick``'s); ``packed``:
    the state is carried as a ``bt.PackedTreeState``."""
    bb = make_blackboard(cond, act)
    state0 = bt.pack_state(bt.init(program)) if packed else bt.init(program)

    def body(carry, t):
        state, b = carry
        b = dict(b, t=t)
        _, state, b, trace = bt.tick(program, state, b, join=join)
        return (state, b), (trace.status, b["calls"], b["trail"])

    _, out = lax.scan(body, (state0, bb), jnp.arange(ticks))
    return out


def preorder(node):
    yield node
    for child in node.children:
        yield from preorder(child)


def run_py_trees(spec, cond, act, ticks: int, monkeypatch_clock) -> dict:
    """Tick the py_trees twin; returns status [T, n], calls [T, La], trail [T]."""
    script = Script(cond, act)
    clock = Clock()
    monkeypatch_clock(clock)
    root = to_py_trees(spec, script)
    nodes = list(preorder(root))
    status, calls, trail = [], [], []
    for t in range(ticks):
        script.t = t
        clock.now = float(t)
        root.tick_once()
        status.append([FROM_PT[n.status] for n in nodes])
        calls.append(script.calls.copy())
        trail.append(script.trail)
    return {"status": np.array(status), "calls": np.array(calls), "trail": np.array(trail)}


def random_spec(
    rng: np.random.Generator,
    num_conditions: int,
    num_actions: int,
    max_nodes: int,
    max_depth: int = 5,
    min_depth: int = 1,
    reuse: bool = False,
):
    """A random tree spec of depth <= max_depth and <= max_nodes nodes, every kind possible;
    ``min_depth``: no leaf above this depth while the budget allows (2: the root is never a
    lone leaf); ``reuse``: leaves are drawn with replacement (a leaf may occur several times)."""
    pool = [("cond", k) for k in range(num_conditions)] + [("act", k) for k in range(num_actions)]
    if reuse:
        leaves = [pool[i] for i in rng.integers(len(pool), size=max_nodes)]
    else:
        leaves = [pool[i] for i in rng.permutation(len(pool))]
    budget = [max_nodes]

    def leaf():
        budget[0] -= 1
        return leaves.pop()

    def node(depth):
        # Reserve one node per needed leaf: a composite needs >= 1 child.
        if (
            depth >= max_depth
            or budget[0] <= 2
            or len(leaves) <= 1
            or (depth >= min_depth and rng.random() < 0.3)
        ):
            return leaf()
        budget[0] -= 1
        r = rng.random()
        if r < 0.35:
            return (
                "dec",
                DECORATORS[rng.integers(len(DECORATORS))],
                int(rng.integers(1, 4)),
                node(depth + 1),
            )
        tag = ("seq", "sel", "par")[rng.integers(3)]
        kids = []
        for _ in range(int(rng.integers(1, 5))):
            if budget[0] <= 1 or len(leaves) == 0:
                break
            kids.append(node(depth + 1))
        if not kids:
            kids.append(leaf())
        if tag == "par":
            return ("par", ("all", "all_sync", "one")[rng.integers(3)], kids)
        return (tag, bool(rng.integers(2)), kids)

    spec = node(1)
    return spec


def random_script(rng: np.random.Generator, num_conditions: int, num_actions: int, ticks: int):
    cond = rng.choice([2, 3], size=(num_conditions, ticks)).astype(np.int8)
    act = rng.choice([1, 2, 3], size=(num_actions, ticks), p=[0.4, 0.35, 0.25]).astype(np.int8)
    return cond, act


def _children(spec) -> list:
    """The child specs of a spec node (none for a leaf, one for a decorator)."""
    if spec[0] in ("cond", "act"):
        return []
    return [spec[3]] if spec[0] == "dec" else list(spec[2])


def count_nodes(spec) -> int:
    return 1 + sum(count_nodes(k) for k in _children(spec))


def depth(spec) -> int:
    kids = _children(spec)
    return 1 + max(depth(k) for k in kids) if kids else 1
