"""Explanations of an executed episode: per-step records, trees, segments, a picture.

`explain(components, env, goal, key, out_dir)` executes one episode (by the Fig. 3 tree, or by
the policies alone for HIGL / HIGL Safe) and writes to `out_dir`:
- `records.jsonl`: one record per env step: `step`, `goal`, `xy` (position the action was taken
  at), `next_xy`, `clearance`, `action`, `subgoal` (absolute), `violation`, and `shield` where
  the safety shield changed the action (`raw_action`, `scale`, the move's length `move_from` →
  `move_to`, `next_clearance`); tree episodes add
  `landmark` ({"index", "xy", "is_goal"}), `blackboard` (after the step: `dist` to the landmark,
  `best_dist` and `stalled`, LkUnreachable?'s counters, `moves` since the subgoal), `ticks`
  (every tick of the step's slot, in order: {node: status} of the nodes that tick ticked),
  `statuses` ({node: status} of the acting tick, INVALID for the nodes it did not tick: py_trees'
  convention), `active_leaf` (the leaf whose tick stepped the env), `leaves` (action leaves
  ticked in the slot, in order), `graph` where CompLkGraph or GetLk ran (`nodes` and the
  `planned_path` from the current landmark along the graph's best next nodes to the goal), and
  on the last record `end_ticks`: the ticks after its step (the Done? tick), if any;
- `trees.txt`: the tree with statuses (unicode, bt display) at chosen steps, and
  `trees_py_trees.txt`: the same through a `py_trees` export (py_trees' own renderer);
- `summary.txt`: `summarize(records)`, every sentence read from the records' statuses and
  blackboard values; its segments cover every step exactly once;
- `episode.png`: the trajectory over the maze coloured by the landmark followed (the policy: the
  subgoal period), the planned path of the graph (dashed) and the landmarks visited (numbered
  in visit order), two different things once GetLk replans from the agent's position, and the
  shield's interventions (marks where it shortened a move).
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ebt_jax import bt
from ebt_jax.agents.ebt import execute
from ebt_jax.agents.ebt.components import Components
from ebt_jax.agents.ebt.tree import MOVE, ExecConfig
from ebt_jax.envs.render import plot_maze

# Action leaves whose ticks are events of their own in the summary (the landmark changes).
PLANNING = ("CompLkGraph", "GetLk")


@dataclasses.dataclass(frozen=True)
class TreeView:
    """What an explanation reads of the executed tree: node names in pre-order, kinds, and each
    leaf node's leaf-table entry (Fig. 3's leaf nodes are named after their entries; a
    user-defined tree may name them otherwise or use one entry at several nodes). Records
    key statuses by node name; sentences find a leaf's node through `status`."""

    names: tuple[str, ...]
    kinds: tuple[int, ...]
    # leaf node name -> its leaf-table entry's name
    leaf_of: dict[str, str]

    @classmethod
    def of(cls, program: bt.Program) -> TreeView:
        """The view of one (unstacked) program."""
        names = tuple(program.node_names)
        kinds = tuple(int(k) for k in np.asarray(program.kind)[: len(names)])
        leaf = np.asarray(program.leaf)
        table = program.leaves.leaves
        leaf_of = {
            n: table[int(leaf[i])].name
            for i, n in enumerate(names)
            if kinds[i] in (bt.Kind.CONDITION, bt.Kind.ACTION)
        }
        return cls(names, kinds, leaf_of)

    def leaf(self, node: str) -> str | None:
        """The leaf-table entry of node `node` (None: not a leaf)."""
        return self.leaf_of.get(node)

    def is_action(self, node: str) -> bool:
        return self.kinds[self.names.index(node)] == bt.Kind.ACTION

    def status(self, tick: dict, leaf: str) -> str | None:
        """The status in `tick` ({node: status}) of the first node of entry `leaf` it ticked."""
        return next((st for node, st in tick.items() if self.leaf_of.get(node) == leaf), None)

    def ran(self, nodes, leaf: str) -> bool:
        """Whether a node of entry `leaf` is among `nodes`."""
        return any(self.leaf_of.get(node) == leaf for node in nodes)


def fig3_view() -> TreeView:
    """The view of the Fig. 3 tree (`execute.display_program()`)."""
    return TreeView.of(execute.display_program())


@dataclasses.dataclass(frozen=True)
class Segment:
    """Steps `first`..`last` (inclusive) of an episode and what the agent did in them."""

    first: int
    last: int
    text: str

    def line(self) -> str:
        where = (
            f"step {self.first}" if self.first == self.last else f"steps {self.first}–{self.last}"
        )
        return f"{where}: {self.text}"


def _status_name(s: int) -> str:
    return bt.Status(int(s)).name


def _planned_path(successor: np.ndarray, start: int) -> list[int]:
    """Node indices from `start` along the graph's best next nodes to the goal (the last node)."""
    goal, path = len(successor) - 1, [int(start)]
    while path[-1] != goal and len(path) <= len(successor):
        path.append(int(successor[path[-1]]))
    return path


def _tick_dicts(names, status: np.ndarray, ticked: np.ndarray, count: int) -> list[dict]:
    return [
        {names[i]: _status_name(status[k, i]) for i in np.flatnonzero(ticked[k])}
        for k in range(count)
    ]


def _host_records(
    ex: execute.Execution, env: Any, executor: str, goal, view: TreeView
) -> list[dict]:
    """Records of episode 0 as JSON-ready dicts, one per env step (valid slots only)."""
    r = jax.tree.map(lambda x: np.asarray(x)[0], ex.records)
    valid = np.flatnonzero(r.valid)
    clearance = np.asarray(env.clearance(jnp.asarray(r.xy[valid])))
    next_clearance = np.asarray(env.clearance(jnp.asarray(r.next_xy[valid])))
    move_scale = float(env.config.move_scale)
    out = []
    names, kinds = view.names, view.kinds
    nodes = None if ex.nodes is None else np.asarray(ex.nodes)[0]
    successor = None if ex.successor is None else np.asarray(ex.successor)[0]
    for n, t in enumerate(valid):
        rec = {
            "step": n,
            "goal": [float(x) for x in goal],
            "xy": r.xy[t].tolist(),
            "next_xy": r.next_xy[t].tolist(),
            "clearance": float(clearance[n]),
            "action": r.action[t].tolist(),
            "subgoal": r.subgoal[t].tolist(),
            "violation": int(r.violation[t] > 0),
        }
        if r.shield_scale[t] < 1:  # the shield changed the action: what it asked, what it took
            rec["shield"] = {
                "raw_action": r.raw_action[t].tolist(),
                "scale": float(r.shield_scale[t]),
                "move_from": move_scale * abs(float(np.clip(r.raw_action[t, 0], -1, 1))),
                "move_to": move_scale * abs(float(r.action[t, 0])),
                "next_clearance": float(next_clearance[n]),
            }
        if executor == "tree":
            lk = int(r.landmark[t])
            rec["landmark"] = {
                "index": lk,
                "xy": nodes[lk].tolist(),
                "is_goal": lk == nodes.shape[0] - 1,
            }
            rec["blackboard"] = {
                "dist": float(r.dist[t]),
                "best_dist": float(r.best_dist[t]),
                "stalled": int(r.stalled[t]),
                "moves": int(r.moves[t]),
            }
            ticks = _tick_dicts(names, r.tick_status[t], r.tick_ticked[t], int(r.ticks[t]))
            rec["ticks"] = ticks
            rec["statuses"] = {names[i]: _status_name(s) for i, s in enumerate(r.status[t])}
            rec["active_leaf"] = names[int(r.acted[t])]
            rec["leaves"] = [
                names[i]
                for k in range(int(r.ticks[t]))
                for i in np.flatnonzero(r.tick_ticked[t, k])
                if kinds[i] == bt.Kind.ACTION
            ]
            if any(view.ran(rec["leaves"], x) for x in PLANNING):
                rec["graph"] = {
                    "nodes": int(nodes.shape[0]),
                    "planned_path": _planned_path(successor, lk),
                }
        out.append(rec)
    if executor == "tree" and out:
        after = int(valid[-1]) + 1
        end = []
        if after < r.valid.shape[0] and r.ticks[after] > 0:
            end = _tick_dicts(
                names, r.tick_status[after], r.tick_ticked[after], int(r.ticks[after])
            )
        out[-1]["end_ticks"] = end
    return out


def _landmark_name(lk: dict) -> str:
    return "the goal" if lk["is_goal"] else f"landmark {lk['index']}"


def _steps_text(steps: Sequence[int]) -> str:
    return ", ".join(str(s) for s in steps)


def _statuses_text(tick: dict, leaves: Sequence[str]) -> str:
    return ", ".join(f"{x} {tick[x]}" for x in leaves if x in tick)


def _shield_text(records: Sequence[dict]) -> str:
    """The shield's interventions among `records` ("" when none); consecutive ones together."""
    cut = [r for r in records if "shield" in r]
    runs: list[list[dict]] = []
    for r in cut:
        if runs and r["step"] == runs[-1][-1]["step"] + 1:
            runs[-1].append(r)
        else:
            runs.append([r])
    parts = []
    for run in runs:
        sh = [r["shield"] for r in run]
        if len(run) == 1:
            parts.append(
                f"step {run[0]['step']}: the shield shortened the move from "
                f"{sh[0]['move_from']:.3f} to {sh[0]['move_to']:.3f}, clearance "
                f"{sh[0]['next_clearance']:.3f}"
            )
        else:
            parts.append(
                f"steps {run[0]['step']}–{run[-1]['step']}: the shield shortened {len(run)} moves "
                f"(from at most {max(x['move_from'] for x in sh):.3f} to at most "
                f"{max(x['move_to'] for x in sh):.3f}), clearance at least "
                f"{min(x['next_clearance'] for x in sh):.3f}"
            )
    return "".join("; " + p for p in parts)


def _event_text(records: Sequence[dict], n: int, view: TreeView) -> str:
    """What happened in step n's slot, whose ticks ran CompLkGraph or GetLk."""
    rec = records[n]
    lk, parts = rec["landmark"], []

    def st(tick: dict, leaf: str) -> str:
        return view.status(tick, leaf) or "not ticked"

    for tick in rec["ticks"]:
        if view.status(tick, "CompLkGraph") is not None:
            graph = rec["graph"]
            path = " → ".join(str(i) for i in graph["planned_path"])
            parts.append(
                f"LkGraph? {st(tick, 'LkGraph?')}, CompLkGraph {st(tick, 'CompLkGraph')}: a graph "
                f"of {graph['nodes']} nodes, planned path {path}; first landmark: "
                f"{_landmark_name(lk)}"
            )
        if view.status(tick, "GetLk") is not None and n > 0:
            prev = records[n - 1]
            old, bb = _landmark_name(prev["landmark"]), prev["blackboard"]
            if view.status(tick, "LkClose?") == "SUCCESS":
                d = float(np.linalg.norm(np.subtract(rec["xy"], prev["landmark"]["xy"])))
                why = f"LkClose? SUCCESS ({d:.2f} from {old})"
            else:
                why = (
                    f"LkClose? {st(tick, 'LkClose?')}, LkUnreachable? "
                    f"{st(tick, 'LkUnreachable?')} (no progress towards {old} for "
                    f"{bb['stalled']} moves, closest {bb['best_dist']:.2f})"
                )
            same = lk["index"] == prev["landmark"]["index"]
            chose = f"kept {_landmark_name(lk)}" if same else f"chose {_landmark_name(lk)}"
            path = " → ".join(str(i) for i in rec["graph"]["planned_path"])
            parts.append(f"{why}; GetLk {st(tick, 'GetLk')}, {chose} (planned path {path})")
        elif view.status(tick, "GetLk") is not None:  # the first step: no landmark before it
            parts.append(f"GetLk {st(tick, 'GetLk')}, {_landmark_name(lk)}")
        if view.status(tick, MOVE) is not None:
            acting = [x for x in tick if view.is_action(x) and view.leaf(x) not in PLANNING]
            parts.append("then " + _statuses_text(tick, acting))
    if rec["violation"]:
        parts.append("a safety violation")
    return "; ".join(parts) + _shield_text([rec])


def _run_text(records: Sequence[dict], first: int, last: int, view: TreeView) -> str:
    """What happened in steps first..last, none of whose slots ran CompLkGraph or GetLk."""
    run = records[first : last + 1]
    lk = _landmark_name(run[0]["landmark"])
    moves = [view.status(r["ticks"][-1], MOVE) for r in run]
    counts = {s: moves.count(s) for s in ("RUNNING", "SUCCESS") if moves.count(s)}
    text = (
        f"towards {lk}: {MOVE} ticked {len(run)} times ("
        + ", ".join(f"{s} {c}" for s, c in counts.items())
        + ")"
    )
    sg = [r["step"] for r in run if view.status(r["ticks"][-1], "SafeGetSG") is not None]
    if sg:
        nr = {view.status(r["ticks"][-1], "NotReadyForSG?") for r in run if r["step"] in sg}
        text += f"; SafeGetSG at step{'s' if len(sg) > 1 else ''} {_steps_text(sg)}"
        text += f" (NotReadyForSG? {'/'.join(sorted(x for x in nr if x))})"
    d0, d1 = run[0]["blackboard"]["dist"], run[-1]["blackboard"]["dist"]
    text += f"; distance to it {d0:.2f} → {d1:.2f}"
    viol = [r["step"] for r in run if r["violation"]]
    if viol:
        text += f"; safety violations at steps {_steps_text(viol)}"
    return text + _shield_text(run)


def segments(records: Sequence[dict], k: int = 10, view: TreeView | None = None) -> list[Segment]:
    """The segment summary: every step in exactly one segment, every sentence read from records.

    Tree records: a step whose slot ran CompLkGraph or GetLk is a segment of its own (the
    statuses of that tick, the blackboard values that decided it, the landmark chosen and the
    planned path); the steps between are one segment per landmark followed (SafeMoveTo's
    statuses, the steps where SafeGetSG ran and NotReadyForSG?'s status there, the distance to
    the landmark, violations). Policy records (no tree fields): one segment per subgoal period k.
    view: the executed tree (None: Fig. 3).
    """
    view = fig3_view() if view is None else view
    out: list[Segment] = []
    if not records:
        return out
    if "landmark" not in records[0]:
        for first in range(0, len(records), k):
            last = min(first + k, len(records)) - 1
            sg = np.round(records[first]["subgoal"], 2).tolist()
            text = f"subgoal policy towards the goal, subgoal {sg}"
            out.append(Segment(first, last, text + _shield_text(records[first : last + 1])))
        return out
    start = 0
    for n, rec in enumerate(records):
        if not any(view.ran(rec["leaves"], x) for x in PLANNING):
            continue
        if n > start:
            out.append(Segment(start, n - 1, _run_text(records, start, n - 1, view)))
        out.append(Segment(n, n, _event_text(records, n, view)))
        start = n + 1
    if start < len(records):
        last = len(records) - 1
        out.append(Segment(start, last, _run_text(records, start, last, view)))
    return out


def reached(records: Sequence[dict], view: TreeView | None = None) -> bool:
    """Whether the records' episode ended by Done? (tree) or within reach of the goal (policy:
    the last step's position; the env's success is recorded by `stats.json`)."""
    view = fig3_view() if view is None else view
    end = records[-1].get("end_ticks") if records else None
    return bool(end) and any(view.status(t, "Done?") == "SUCCESS" for t in end)


def summarize(
    records: Sequence[dict],
    executor: str,
    success: bool | None = None,
    k: int = 10,
    view: TreeView | None = None,
) -> str:
    """The summary text of an episode from its records alone (tree); `success` (the env's) is
    read for policy episodes, whose records carry no tree; k: their subgoal period; view: the
    executed tree (None: Fig. 3)."""
    view = fig3_view() if view is None else view
    steps, viol = len(records), sum(r["violation"] for r in records)
    goal = records[0]["goal"] if records else None
    # a tree without Done? (e.g. an evolved one) ends at the horizon: the env's success decides
    by_done = executor == "tree" and "Done?" in view.leaf_of.values()
    ok = reached(records, view) if by_done else bool(success)
    verdict = "reached the goal" if ok else "did not reach the goal"
    head = (
        f"{executor} execution to goal {goal}: {verdict} in {steps} steps, {viol} safety violations"
    )
    lines = [head] + [s.line() for s in segments(records, k, view)]
    if executor == "tree" and records:
        end = records[-1]["end_ticks"]
        last = len(records) - 1
        if end:
            shown = [x for x in view.names if x == view.names[0] or view.leaf(x) is not None]
            ticks = [", ".join(f"{x} {s}" for x, s in t.items() if x in shown) for t in end]
            lines.append(f"after step {last}: " + "; ".join(ticks))
        else:
            lines.append(f"after step {last}: no tick left (the episode's step limit)")
    return "\n".join(lines) + "\n"


def _chosen_steps(records: Sequence[dict], segs: Sequence[Segment], limit: int = 8) -> list[int]:
    steps = sorted({s.first for s in segs} | {len(records) - 1})
    if len(steps) > limit:
        steps = steps[: limit - 1] + [steps[-1]]
    return steps


def _trees_text(records, steps, end_status, py_trees_render: bool, program: bt.Program) -> str:
    names = list(program.node_names)
    parts = []
    for n in steps:
        status = [int(bt.Status[records[n]["statuses"][name]]) for name in names]
        parts.append(f"step {n} (acting tick):\n" + _render(program, status, py_trees_render))
    parts.append("after the last tick:\n" + _render(program, end_status, py_trees_render))
    return "\n".join(parts)


def _render(program: bt.Program, status, py_trees_render: bool) -> str:
    if not py_trees_render:
        return bt.unicode_tree(program, status)
    import py_trees

    root = bt.to_py_trees(program)
    pt = {0: "INVALID", 1: "RUNNING", 2: "SUCCESS", 3: "FAILURE"}
    for node, s in zip(root.iterate(), _preorder_status(program, root, status), strict=True):
        node.status = getattr(py_trees.common.Status, pt[int(s)])
    return py_trees.display.unicode_tree(root, show_status=True)


def _preorder_status(program: bt.Program, root, status) -> list[int]:
    by_name = dict(zip(program.node_names, np.asarray(status).tolist(), strict=False))
    return [by_name[node.name] for node in root.iterate()]


def _picture(path, env, records, ex, executor, goal, title, k, view: TreeView) -> str:
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    xy = np.array([records[0]["xy"]] + [r["next_xy"] for r in records]) if records else None
    planned, visited = None, []
    if executor == "tree":
        task = [r["landmark"]["index"] for r in records]
        subgoals = [r["subgoal"] for r in records if view.ran(r["leaves"], "SafeGetSG")]
        nodes = np.asarray(ex.nodes)[0]
        landmarks = nodes[:-1]
        first = next((r for r in records if view.ran(r["leaves"], "CompLkGraph")), None)
        if first is not None:  # the path the graph planned from the start
            planned = np.array(
                [records[0]["xy"]] + [nodes[i] for i in first["graph"]["planned_path"]]
            )
        # the landmarks visited: those LkClose? found the agent close to, in order
        visited = [
            records[i - 1]["landmark"]
            for i, r in enumerate(records)
            if i
            and view.ran(r["leaves"], "GetLk")
            and view.status(r["ticks"][0], "LkClose?") == "SUCCESS"
        ]
    else:
        task = [n // k for n in range(len(records))]
        subgoals = [r["subgoal"] for n, r in enumerate(records) if n % k == 0]
        landmarks = None
    cmap = colormaps["tab10"]
    labels = {t: i for i, t in enumerate(dict.fromkeys(task))}
    colors = [cmap(labels[t] % 10) for t in task]
    fig = Figure(figsize=(5.5, 5.5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    plot_maze(
        ax,
        env.maze,
        trajectory=xy,
        trajectory_colors=colors if records else None,
        start=None if xy is None else xy[0],
        goal=np.asarray(goal),
        landmarks=landmarks,
        subgoals=np.asarray(subgoals) if subgoals else None,
        success_radius=env.config.success_radius,
        title=title,
    )
    if landmarks is not None:
        for i, p in enumerate(np.asarray(landmarks)):
            ax.annotate(str(i), p, textcoords="offset points", xytext=(4, 4), fontsize=7)
    if planned is not None and len(planned) > 1:
        ax.plot(planned[:, 0], planned[:, 1], "--", color="#9467bd", lw=1.0, label="planned path")
    if visited:
        v = np.array([lk["xy"] for lk in visited])
        ax.plot(v[:, 0], v[:, 1], "s", mfc="none", mec="#d62728", ms=9, mew=1.5,
                label="landmarks visited (order)")  # fmt: skip
        for order, p in enumerate(v, 1):
            ax.annotate(f"#{order}", p, textcoords="offset points", xytext=(-14, -12),
                        fontsize=7, color="#d62728")  # fmt: skip
    cut = np.array([r["xy"] for r in records if "shield" in r]).reshape(-1, 2)
    if len(cut):
        ax.plot(cut[:, 0], cut[:, 1], "x", color="#ff7f0e", ms=6, mew=1.5,
                label=f"shield interventions ({len(cut)})")  # fmt: skip
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def explain(
    components: Components,
    env: Any,
    goal: Any,
    key: jax.Array,
    out_dir: str,
    executor: str = "tree",
    config: ExecConfig | None = None,
    program: bt.Program | None = None,
) -> str:
    """Execute one episode to `goal` (x, y) and write its explanation to `out_dir` (module doc).

    executor: "tree" (the Fig. 3 EBT, or `program`: a user-defined tree over
    `execute.structure_table()`) or "policy" (HIGL's evaluation: records without tree fields).
    A goal of the wrong shape, inside a wall or out of bounds raises ValueError before
    anything compiles. Returns the summary text (also in `out_dir/summary.txt`).
    """
    if executor not in execute.EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}; choose one of {execute.EXECUTORS}")
    g = np.asarray(goal, np.float32)
    if g.shape != (2,):
        raise ValueError(f"goal must be one (x, y) point, got shape {g.shape}")
    env.check_goals(g[None])
    os.makedirs(out_dir, exist_ok=True)
    shown = execute.display_program() if program is None else program
    view = TreeView.of(shown)
    ex = execute.run(
        executor, components, env, g, key, 1, config=config, record=True, program=program
    )
    records = _host_records(ex, env, executor, g.tolist(), view)
    stats = {n: float(np.asarray(v)[0]) for n, v in ex.stats.items()}
    success = stats["success"] > 0
    summary = summarize(records, executor, success=success, k=components.k, view=view)
    segs = segments(records, components.k, view)
    with open(os.path.join(out_dir, "records.jsonl"), "w") as f:
        for rec in records:
            f.write(json.dumps(rec) + "\n")
    with open(os.path.join(out_dir, "summary.txt"), "w") as f:
        f.write(summary)
    with open(os.path.join(out_dir, "stats.json"), "w") as f:
        json.dump(stats, f, indent=1)
    if executor == "tree" and records:
        steps = _chosen_steps(records, segs)
        end_status = np.asarray(ex.end_status)[0]
        for name, py in (("trees.txt", False), ("trees_py_trees.txt", True)):
            with open(os.path.join(out_dir, name), "w") as f:
                f.write(_trees_text(records, steps, end_status, py, shown))
    _picture(
        os.path.join(out_dir, "episode.png"),
        env,
        records,
        ex,
        executor,
        g,
        summary.split(":")[0],
        components.k,
        view,
    )
    return summary
