"""Explanations of an executed episode (docs/design.md#evaluation): per-step records, trees, segments, a picture.

`explain(components, env, goal, key, out_dir)` executes one episode (by the Fig. 3 tree, or by
the policies alone for HIGL / HIGL Safe) and writes to `out_dir`:
- `records.jsonl`: one record per env step: `step`, `xy` (position the action was taken at),
  `next_xy`, `clearance`, `action`, `subgoal` (absolute), `violation`; tree episodes add
  `landmark` ({"index", "xy", "is_goal"}), `active_leaf` (the leaf whose tick stepped the env),
  `leaves` (action leaves ticked for this step, in order), `ticks` and `statuses`
  ({node name: status} of the acting tick);
- `trees.txt`: the tree with statuses (unicode, bt display) at chosen steps, and
  `trees_py_trees.txt`: the same through a `py_trees` export (py_trees' own renderer);
- `summary.txt`: the segment summary, segments covering every step exactly once;
- `episode.png`: the trajectory over the maze (walls, landmarks, graph path, subgoals),
  coloured by the active subtask (the landmark followed; for the policy, the subgoal period).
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
from ebt_jax.agents.ebt.tree import ExecConfig
from ebt_jax.envs.render import plot_maze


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


def _host_records(ex: execute.Execution, env: Any, executor: str) -> list[dict]:
    """Records of episode 0 as JSON-ready dicts, one per env step (valid slots only)."""
    r = jax.tree.map(lambda x: np.asarray(x)[0], ex.records)
    valid = np.flatnonzero(r.valid)
    clearance = np.asarray(env.clearance(jnp.asarray(r.xy[valid])))
    out = []
    names = execute.node_names() if executor == "tree" else ()
    program = execute.display_program()
    kinds = np.asarray(program.kind)
    nodes = None if ex.nodes is None else np.asarray(ex.nodes)[0]
    for n, t in enumerate(valid):
        rec = {
            "step": n,
            "xy": r.xy[t].tolist(),
            "next_xy": r.next_xy[t].tolist(),
            "clearance": float(clearance[n]),
            "action": r.action[t].tolist(),
            "subgoal": r.subgoal[t].tolist(),
            "violation": int(r.violation[t] > 0),
        }
        if executor == "tree":
            lk = int(r.landmark[t])
            rec["landmark"] = {
                "index": lk,
                "xy": nodes[lk].tolist(),
                "is_goal": lk == nodes.shape[0] - 1,
            }
            rec["active_leaf"] = names[int(r.acted[t])]
            rec["leaves"] = [
                names[i] for i in np.flatnonzero(r.ticked[t]) if kinds[i] == bt.Kind.ACTION
            ]
            rec["ticks"] = int(r.ticks[t])
            rec["statuses"] = {names[i]: _status_name(s) for i, s in enumerate(r.status[t])}
        out.append(rec)
    return out


def _landmark_name(lk: dict) -> str:
    return "the goal" if lk["is_goal"] else f"landmark {lk['index']}"


def segments(records: Sequence[dict], num_nodes: int | None = None, k: int = 10) -> list[Segment]:
    """The segment summary: every step in exactly one segment.

    Tree records: a step in which CompLkGraph or GetLk ran is a segment of its own ("LkClose?
    succeeded, GetLk chose landmark 7"); the steps between are "following landmark i via
    SafeGetSG → SafeMoveTo". Policy records (no tree fields): one segment per subgoal period k.
    """
    out: list[Segment] = []
    if not records:
        return out
    if "landmark" not in records[0]:
        for first in range(0, len(records), k):
            last = min(first + k, len(records)) - 1
            sg = np.round(records[first]["subgoal"], 2).tolist()
            out.append(Segment(first, last, f"subgoal policy towards the goal, subgoal {sg}"))
        return out
    start = 0

    def close_run(end: int) -> None:
        if end >= start:
            lk = _landmark_name(records[start]["landmark"])
            viol = sum(r["violation"] for r in records[start : end + 1])
            text = f"following {lk} via SafeGetSG → SafeMoveTo"
            out.append(Segment(start, end, text + (f" ({viol} violations)" if viol else "")))

    for n, rec in enumerate(records):
        events = [x for x in rec["leaves"] if x in ("CompLkGraph", "GetLk")]
        if not events:
            continue
        close_run(n - 1)
        lk = _landmark_name(rec["landmark"])
        parts = []
        if "CompLkGraph" in events:
            size = f" ({num_nodes} nodes)" if num_nodes else ""
            parts.append(f"LkGraph? failed, CompLkGraph built the landmark graph{size}")
            parts.append(f"first landmark: {lk}")
        if "GetLk" in events:
            parts.append(f"LkClose? succeeded, GetLk chose {lk}")
        parts.append(" → ".join(x for x in rec["leaves"] if x not in ("CompLkGraph", "GetLk")))
        out.append(Segment(n, n, "; ".join(parts)))
        start = n + 1
    close_run(len(records) - 1)
    return out


def _chosen_steps(records: Sequence[dict], segs: Sequence[Segment], limit: int = 8) -> list[int]:
    steps = sorted({s.first for s in segs} | {len(records) - 1})
    if len(steps) > limit:
        steps = steps[: limit - 1] + [steps[-1]]
    return steps


def _trees_text(records, steps, end_status, py_trees_render: bool) -> str:
    program = execute.display_program()
    names = execute.node_names()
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


def _picture(path, env, records, ex, executor, goal, title, k) -> str:
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    xy = np.array([records[0]["xy"]] + [r["next_xy"] for r in records]) if records else None
    if executor == "tree":
        task = [r["landmark"]["index"] for r in records]
        subgoals = [r["subgoal"] for r in records if "SafeGetSG" in r["leaves"]]
        nodes = np.asarray(ex.nodes)[0]
        landmarks = nodes[:-1]
        order = [t for i, t in enumerate(task) if i == 0 or t != task[i - 1]]
        path_xy = np.array([records[0]["xy"]] + [nodes[t].tolist() for t in order])
    else:
        task = [n // k for n in range(len(records))]
        subgoals = [r["subgoal"] for n, r in enumerate(records) if n % k == 0]
        landmarks, path_xy = None, None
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
    if path_xy is not None and len(path_xy) > 1:
        ax.plot(path_xy[:, 0], path_xy[:, 1], "--", color="#9467bd", lw=1.0, label="graph path")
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
) -> str:
    """Execute one episode to `goal` (x, y) and write its explanation to `out_dir` (module doc).

    executor: "tree" (the Fig. 3 EBT) or "policy" (HIGL's evaluation: records without tree
    fields). A goal of the wrong shape, inside a wall or out of bounds raises ValueError before
    anything compiles. Returns the summary text (also in `out_dir/summary.txt`).
    """
    if executor not in execute.EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}; choose one of {execute.EXECUTORS}")
    g = np.asarray(goal, np.float32)
    if g.shape != (2,):
        raise ValueError(f"goal must be one (x, y) point, got shape {g.shape}")
    env.check_goals(g[None])
    os.makedirs(out_dir, exist_ok=True)
    ex = execute.run(executor, components, env, g, key, 1, config=config, record=True)
    records = _host_records(ex, env, executor)
    num_nodes = None if ex.nodes is None else int(np.asarray(ex.nodes).shape[1])
    segs = segments(records, num_nodes, components.k)
    stats = {n: float(np.asarray(v)[0]) for n, v in ex.stats.items()}
    verdict = "reached the goal" if stats["success"] > 0 else "did not reach the goal"
    head = (
        f"{executor} execution to goal {g.tolist()}: {verdict} in {int(stats['steps'])} steps, "
        f"{int(stats['violations'])} safety violations"
    )
    lines = [head] + [s.line() for s in segs]
    if executor == "tree" and stats["success"] > 0:
        lines.append(f"after step {len(records) - 1}: Done? succeeded, the episode ends")
    summary = "\n".join(lines) + "\n"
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
                f.write(_trees_text(records, steps, end_status, py))
    _picture(
        os.path.join(out_dir, "episode.png"),
        env,
        records,
        ex,
        executor,
        g,
        head.split(":")[0],
        components.k,
    )
    return summary
