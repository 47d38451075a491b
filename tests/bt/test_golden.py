"""Golden per-tick tables in the py_trees test style (composites, decorators, halting).

Each leaf follows a per-tick script ("S", "F", "R"); each table gives every node's status after
every tick ("S", "F", "R", "-" = INVALID). Every table is checked three ways: ebt-jax's
specialised path, its traced path, and py_trees 2.6.0 ticking the same tree.
"""

import jax
import jax.numpy as jnp
import numpy as np
import py_trees

from ebt_jax import bt

CODE = {"-": 0, "R": 1, "S": 2, "F": 3}
LETTER = {v: k for k, v in CODE.items()}
PT = py_trees.common.Status
TO_PT = {1: PT.RUNNING, 2: PT.SUCCESS, 3: PT.FAILURE}


def cond(name, script):
    codes = jnp.asarray([CODE[c] for c in script], jnp.int8)
    fn = lambda b: codes[b["t"]] == CODE["S"]  # noqa: E731
    fn.script = script
    return bt.Condition(name, fn)


def act(name, script):
    codes = jnp.asarray([CODE[c] for c in script], jnp.int8)
    fn = lambda b: (codes[b["t"]], b)  # noqa: E731
    fn.script = script
    return bt.Action(name, fn)


def _scripts(tree):
    out = {}
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, bt.Condition | bt.Action):
            out[node.name] = node
        stack.extend(node.children)
    return out


def ebt_table(tree, ticks, specialised):
    program = bt.compile(tree, example_blackboard={"t": jnp.int32(0)})
    if specialised:
        step = jax.jit(lambda s, b: bt.tick(program, s, b))
    else:
        traced = jax.jit(bt.tick)
        step = lambda s, b: traced(program, s, b)  # noqa: E731
    state, rows = bt.init(program), []
    for t in range(ticks):
        _, state, _, trace = step(state, {"t": jnp.int32(t)})
        rows.append(np.asarray(trace.status))
    rows = np.array(rows)
    return {
        name: "".join(LETTER[int(v)] for v in rows[:, i])
        for i, name in enumerate(program.node_names)
    }


class _Scripted(py_trees.behaviour.Behaviour):
    def __init__(self, name, codes, clock):
        super().__init__(name)
        self.codes, self.clock = codes, clock

    def update(self):
        return TO_PT[int(self.codes[int(self.clock.now)])]


class _Clock:
    now = 0.0

    def monotonic(self):
        return self.now


def py_trees_table(tree, ticks, monkeypatch):
    program = bt.compile(tree)
    clock = _Clock()
    monkeypatch.setattr(py_trees.decorators, "time", clock)
    scripts = _scripts(tree)

    def leaf(name, is_condition):
        return _Scripted(name, [CODE[c] for c in scripts[name].fn.script], clock)

    root = bt.to_py_trees(program, leaves=leaf)
    nodes = []

    def pre(n):
        nodes.append(n)
        for c in n.children:
            pre(c)

    pre(root)
    rows = {n.name: "" for n in nodes}
    for t in range(ticks):
        clock.now = float(t)
        root.tick_once()
        for n in nodes:
            rows[n.name] += LETTER[
                {PT.INVALID: 0, PT.RUNNING: 1, PT.SUCCESS: 2, PT.FAILURE: 3}[n.status]
            ]
    return rows


def check(tree, expected, monkeypatch):
    expected = {k: v.replace(" ", "") for k, v in expected.items()}
    ticks = len(next(iter(expected.values())))
    ref = py_trees_table(tree, ticks, monkeypatch)
    assert ref == expected, f"golden table disagrees with py_trees itself:\n{ref}"
    assert ebt_table(tree, ticks, specialised=True) == expected
    assert ebt_table(tree, ticks, specialised=False) == expected


# ------------------------------------------------------------------------------------------
# Sequences


def test_sequence_with_memory_resumes_at_running_child(monkeypatch):
    tree = bt.Sequence("seq", [act("a", "SFFF"), act("b", "RRSS")], memory=True)
    check(
        tree,
        {
            "seq": "RRSF",
            "a": "SSSF",  # a is not re-ticked while b runs; ticked afresh after SUCCESS
            "b": "RRS-",  # ...and the fresh entry halts b's stale SUCCESS
        },
        monkeypatch,
    )


def test_sequence_without_memory_retick_first_and_halts_running(monkeypatch):
    tree = bt.Sequence("seq", [act("a", "SFSS"), act("b", "RRRS")], memory=False)
    check(
        tree,
        {
            "seq": "RFRS",
            "a": "SFSS",
            "b": "R-RS",  # a failed: the running b is halted
        },
        monkeypatch,
    )


def test_sequence_keeps_terminal_statuses_like_py_trees(monkeypatch):
    tree = bt.Sequence("seq", [cond("c", "SSF"), act("a", "FSS")], memory=False)
    check(tree, {"seq": "FSF", "c": "SSF", "a": "FS-"}, monkeypatch)


# ------------------------------------------------------------------------------------------
# Selectors (Fallback)


def test_selector_without_memory_halts_dangling_running_child(monkeypatch):
    tree = bt.Fallback("sel", [cond("hi", "FFSF"), act("lo", "RRRR")], memory=False)
    check(
        tree,
        {
            "sel": "RRSR",
            "hi": "FFSF",
            "lo": "RR-R",  # the higher-priority child took over: the running one is halted
        },
        monkeypatch,
    )


def test_selector_with_memory_resumes_and_halts_earlier_children(monkeypatch):
    tree = bt.Fallback("sel", [act("a", "FSSS"), act("b", "RRSR")], memory=True)
    check(
        tree,
        {
            "sel": "RRSS",
            "a": "F--S",  # resumed at b: a is halted, not re-ticked, until a fresh entry
            "b": "RRSS",  # b's SUCCESS stays when a wins on a fresh entry (no halting)
        },
        monkeypatch,
    )


def test_selector_fails_when_all_children_fail(monkeypatch):
    tree = bt.Selector("sel", [cond("a", "FS"), cond("b", "FF")])
    check(tree, {"sel": "FS", "a": "FS", "b": "FF"}, monkeypatch)


def test_reactive_fallback_halts_whole_running_subtree(monkeypatch):
    # Fig. 3's pattern: LkClose? preempts a running FollowLk subtree.
    tree = bt.Fallback(
        "Navigate",
        [
            bt.Sequence("SwitchLk", [cond("LkClose?", "FFSF"), act("GetLk", "SSSS")], memory=True),
            bt.Sequence(
                "FollowLk",
                [
                    bt.Fallback(
                        "EnsureSG", [cond("NotReadyForSG?", "FSSS"), act("SafeGetSG", "SSSS")]
                    ),
                    act("SafeMoveTo", "RRRR"),
                ],
                memory=True,
            ),
        ],
    )
    check(
        tree,
        {
            "Navigate": "RRSR",
            "SwitchLk": "FFSF",
            "LkClose?": "FFSF",
            "GetLk": "--S-",
            "FollowLk": "RR-R",
            "EnsureSG": "S S - S",
            "NotReadyForSG?": "F F - S",
            "SafeGetSG": "S S - -",
            "SafeMoveTo": "RR-R",
        },
        monkeypatch,
    )


# ------------------------------------------------------------------------------------------
# Parallels


def test_parallel_success_on_all_synchronised_skips_succeeded_children(monkeypatch):
    tree = bt.Parallel(
        "par", [act("a", "SFFF"), act("b", "RRSS")], bt.SuccessOnAll(synchronise=True)
    )
    # Tick 3: not RUNNING, so every child is halted and ticked afresh.
    check(tree, {"par": "RRSF", "a": "SSSF", "b": "RRSS"}, monkeypatch)


def test_parallel_success_on_all_unsynchronised_reticks_everyone(monkeypatch):
    tree = bt.Parallel(
        "par", [act("a", "SFSS"), act("b", "RRRS")], bt.SuccessOnAll(synchronise=False)
    )
    check(tree, {"par": "RFRS", "a": "SFSS", "b": "R-RS"}, monkeypatch)


def test_parallel_success_on_one_halts_running_children(monkeypatch):
    tree = bt.Parallel("par", [act("a", "RRR"), act("b", "RSR")], bt.SuccessOnOne())
    check(tree, {"par": "RSR", "a": "R-R", "b": "RSR"}, monkeypatch)


# ------------------------------------------------------------------------------------------
# Decorators


def test_inverter_and_status_maps(monkeypatch):
    tree = bt.Sequence(
        "seq",
        [
            bt.Inverter("inv", cond("c", "FFS")),
            bt.FailureIsSuccess("fis", act("a", "FSR")),
            bt.SuccessIsRunning("sir", act("b", "SRS")),
        ],
    )
    check(
        tree,
        {
            "seq": "RRF",
            "inv": "SSF",
            "c": "FFS",
            "fis": "SS-",
            "a": "FS-",
            "sir": "RR-",
            "b": "SR-",
        },
        monkeypatch,
    )


def test_repeat_counts_successes_once_per_tick(monkeypatch):
    tree = bt.Repeat("rep", act("a", "SRSSFS"), 2)
    check(tree, {"rep": "RRSRFR", "a": "SRSSFS"}, monkeypatch)


def test_retry_counts_failures_once_per_tick(monkeypatch):
    tree = bt.Retry("retry", act("a", "FFSFRF"), 2)
    check(tree, {"retry": "RFSRRF", "a": "FFSFRF"}, monkeypatch)


def test_repeat_until_n_successes_retries_failures(monkeypatch):
    tree = bt.RepeatUntilNSuccesses("RepN", act("a", "SFRSS"), 2)
    check(tree, {"RepN": "RRRSR", "a": "SFRSS"}, monkeypatch)


def test_oneshot_latches_and_survives_halting(monkeypatch):
    tree = bt.Fallback(
        "sel",
        [
            cond("gate", "FSFFF"),
            bt.OneShot("once", act("a", "RRSFF"), bt.OneShotPolicy.ON_COMPLETION),
        ],
    )
    # Tick 1 halts the running OneShot; tick 2 completes it; afterwards a is never ticked.
    check(tree, {"sel": "RSSSS", "gate": "FSFFF", "once": "R-SSS", "a": "R-SSS"}, monkeypatch)


def test_oneshot_on_successful_completion_reruns_failures(monkeypatch):
    tree = bt.OneShot("once", act("a", "FFSFF"), bt.OneShotPolicy.ON_SUCCESSFUL_COMPLETION)
    check(tree, {"once": "FFSSS", "a": "FFSSS"}, monkeypatch)


def test_timeout_in_ticks_halts_child(monkeypatch):
    # Timeout(ticks=2): entered on tick 0, cut off on the first RUNNING tick t > 0 + 2.
    tree = bt.Timeout("timeout", act("a", "RRRRRS"), 2)
    check(tree, {"timeout": "RRRFRS", "a": "RRR-RS"}, monkeypatch)
