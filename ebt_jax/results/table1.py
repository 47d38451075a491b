"""Table I of the paper from raw per-episode records: statistics, t-tests, Markdown / CSV / JSON.

Pure numpy + scipy (no JAX): every number of the table is a function of the records written beside
it (``<name>_records.npz``), so it can be recomputed by anyone.

**Record format** (one per agent), a dict of equal-length 1-D arrays, one entry per episode::

    {"violations": float [n],   # safety violations of the episode (steps with clearance < eps)
     "steps":      float [n],   # env steps until the goal was reached (or the episode length)
     "success":    bool  [n],   # the goal was reached
     "goal":       int   [n],   # index into the table's goal list
     "seed":       int   [n]}   # training seed (index in the run's sweep) that produced it

Statistics: mean, median and std (numpy, ``ddof=0``) of violations over all episodes, and of
timesteps over the *successful* episodes only (the success rate is reported beside them); per agent
over all goals and per goal. Undefined values (no successful episode; a t-test on two constant
samples) are ``None`` in JSON, empty in CSV and ``n/a`` in Markdown.

t-tests (``scipy.stats.ttest_ind``) for every pair of agents, on violations and on timesteps:
``student`` (two-sample, equal variances, the paper's "two-sample t-test") and ``welch``
(``equal_var=False``). The docs/design.md#results key ``p_values`` holds the **Welch** p-values on violations.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import os
from collections.abc import Mapping, Sequence

import numpy as np
from scipy import stats as sps

RECORD_FIELDS = ("violations", "steps", "success", "goal", "seed")


def check_records(name: str, rec: Mapping[str, np.ndarray], num_goals: int) -> dict:
    """Validate one agent's records (see module docstring) and return them as numpy arrays."""
    missing = [f for f in RECORD_FIELDS if f not in rec]
    if missing:
        raise ValueError(f"records of {name!r} lack fields {missing} (need {RECORD_FIELDS})")
    out = {f: np.asarray(rec[f]) for f in RECORD_FIELDS}
    n = {f: out[f].shape for f in RECORD_FIELDS}
    if any(len(s) != 1 for s in n.values()) or len({s[0] for s in n.values()}) != 1:
        raise ValueError(f"records of {name!r} must be 1-D arrays of one length, got shapes {n}")
    if out["violations"].size == 0:
        raise ValueError(f"records of {name!r} are empty")
    g = out["goal"]
    if g.min() < 0 or g.max() >= num_goals:
        raise ValueError(f"records of {name!r} have goal indices outside [0, {num_goals})")
    out["violations"] = out["violations"].astype(np.float64)
    out["steps"] = out["steps"].astype(np.float64)
    out["success"] = out["success"].astype(bool)
    out["goal"] = g.astype(np.int64)
    out["seed"] = out["seed"].astype(np.int64)
    return out


def records_from_report(
    report: Mapping[str, np.ndarray], seeds: Sequence[int] | None = None
) -> dict:
    """Flatten an evaluation report ``{"success"|"violations"|"steps": [G, S, E]}`` into records.

    ``seeds``: the training seed of each of the S columns (default ``0..S-1``).
    """
    v = np.asarray(report["violations"])
    if v.ndim != 3:
        raise ValueError(f"report arrays must be [goals, seeds, episodes], got shape {v.shape}")
    G, S, E = v.shape
    seeds = np.arange(S) if seeds is None else np.asarray(seeds)
    if seeds.shape != (S,):
        raise ValueError(f"{len(seeds)} seed labels for {S} seeds in the report")
    goal = np.broadcast_to(np.arange(G)[:, None, None], (G, S, E))
    seed = np.broadcast_to(seeds[None, :, None], (G, S, E))
    return {
        "violations": v.reshape(-1).astype(np.float64),
        "steps": np.asarray(report["steps"]).reshape(-1).astype(np.float64),
        "success": (np.asarray(report["success"]).reshape(-1) > 0),
        "goal": goal.reshape(-1).astype(np.int64),
        "seed": seed.reshape(-1).astype(np.int64),
    }


def _num(x) -> float | None:
    x = float(x)
    return None if math.isnan(x) or math.isinf(x) else x


def describe(x: np.ndarray) -> dict:
    """``{"mean","median","std"}`` (``ddof=0``) of a 1-D sample; ``None`` values when it is empty."""
    if x.size == 0:
        return {"mean": None, "median": None, "std": None}
    return {"mean": _num(np.mean(x)), "median": _num(np.median(x)), "std": _num(np.std(x))}


def row(rec: Mapping[str, np.ndarray]) -> dict:
    """One Table I row: violations over all episodes, timesteps over successful ones, success rate."""
    succ = rec["success"]
    return {
        "violations": describe(rec["violations"]),
        "timesteps": describe(rec["steps"][succ]),
        # timesteps over every episode (a failed one counts its full length)
        "timesteps_all": describe(rec["steps"]),
        "success_rate": _num(np.mean(succ)),
        "episodes": int(succ.size),
        "successful_episodes": int(succ.sum()),
    }


def per_seed_means(rec: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per training seed (sorted ids): mean violations per episode, success rate, mean timesteps
    over successful episodes (NaN without any) and over all episodes: ``{name: [S]}``."""
    seeds = np.unique(rec["seed"])
    out: dict[str, list] = {"seed": [], "violations": [], "success": [], "timesteps": [],
                            "timesteps_all": []}  # fmt: skip
    for s in seeds:
        m = rec["seed"] == s
        succ = rec["success"][m]
        out["seed"].append(int(s))
        out["violations"].append(float(np.mean(rec["violations"][m])))
        out["success"].append(float(np.mean(succ)))
        steps = rec["steps"][m]
        out["timesteps"].append(float(np.mean(steps[succ])) if succ.any() else float("nan"))
        out["timesteps_all"].append(float(np.mean(steps)))
    return {k: np.asarray(v) for k, v in out.items()}


def bootstrap_ci(x: np.ndarray, resamples: int, seed: int = 0, level: float = 0.95) -> list:
    """Percentile bootstrap interval ``[lo, hi]`` of the mean of ``x`` (NaNs dropped; None for
    an empty sample)."""
    x = x[~np.isnan(x)]
    if x.size == 0:
        return [None, None]
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, x.size, (resamples, x.size))].mean(axis=1)
    a = (1 - level) / 2
    return [_num(np.quantile(means, a)), _num(np.quantile(means, 1 - a))]


def seed_level(
    records: Mapping[str, Mapping[str, np.ndarray]], resamples: int = 10_000, seed: int = 0
) -> dict:
    """Statistics over training runs: per agent the per-seed means (violations, success,
    timesteps over successful and over all episodes), their mean over seeds with a 95%
    bootstrap interval; Welch's t-test on the per-seed mean violations (and success) for every
    pair of agents. The unit is the training run, not the episode."""
    per = {n: per_seed_means(r) for n, r in records.items()}
    agents = {}
    for n, m in per.items():
        agents[n] = {"seeds": m["seed"].tolist()}
        for key in ("violations", "success", "timesteps", "timesteps_all"):
            x = m[key]
            agents[n][key] = {
                "per_seed": [_num(v) for v in x],
                "mean": _num(np.nanmean(x)) if np.isfinite(x).any() else None,
                "ci95": bootstrap_ci(x, resamples, seed),
            }
    welch = {}
    for a, b in itertools.combinations(per, 2):
        welch[f"{a}_vs_{b}"] = {
            key: ttests(per[a][key], per[b][key])["welch"] for key in ("violations", "success")
        }
    return {"unit": "training run (per-seed means)", "agents": agents, "welch": welch}


def ttests(a: np.ndarray, b: np.ndarray) -> dict:
    """p-values of ``scipy.stats.ttest_ind(a, b)``: ``{"student": equal var, "welch": unequal var}``."""
    if a.size < 2 or b.size < 2:
        return {"student": None, "welch": None}
    return {
        "student": _num(sps.ttest_ind(a, b, equal_var=True).pvalue),
        "welch": _num(sps.ttest_ind(a, b, equal_var=False).pvalue),
    }


def compute_table1(
    records: Mapping[str, Mapping[str, np.ndarray]],
    goals: Sequence[Sequence[float]],
    meta: Mapping | None = None,
    paper: Mapping | None = None,
    trees: Mapping[str, Mapping | None] | None = None,
) -> dict:
    """Table I as a JSON-ready dict (docs/design.md#results keys plus ``per_goal``, ``p_values_detail``, ``paper``).

    ``records``: per agent in table order, the record dict of the module docstring (pairs are
    named ``"<a>_vs_<b>"`` with ``a`` before ``b`` in that order). ``goals``: ``[G, 2]``.
    ``meta``: extra top-level keys (``device``, ``seeds``, ``episodes_per_goal``, ``preset``,
    ``steps``, ``backend``, ``walls``, ...), written as given. ``paper``: the paper's rows
    written beside (``{"episodes", "agents": {name: row}, "p_values"}``; None: none). ``trees``: per agent, the
    complexity ``{"nodes", "depth"}`` of the tree that executed it (None: no tree, the policy
    executor), written as the agent's ``tree`` key.
    """
    goals = np.asarray(goals, np.float64)
    if goals.ndim != 2 or goals.shape[1] != 2:
        raise ValueError(f"goals must be [G, 2], got shape {goals.shape}")
    if not records:
        raise ValueError("no agents' records to tabulate")
    recs = {n: check_records(n, records[n], len(goals)) for n in records}
    agents = {n: row(r) for n, r in recs.items()}
    for n, tree in (trees or {}).items():
        if n not in agents:
            raise ValueError(f"trees: {n!r} is not an agent of the table ({list(agents)})")
        agents[n]["tree"] = None if tree is None else {k: int(tree[k]) for k in ("nodes", "depth")}
    per_goal = {
        n: [
            {"goal": goals[g].tolist(), **row({f: r[f][r["goal"] == g] for f in RECORD_FIELDS})}
            for g in range(len(goals))
        ]
        for n, r in recs.items()
    }
    detail, p_values = {}, {}
    for a, b in itertools.combinations(recs, 2):
        ra, rb = recs[a], recs[b]
        key = f"{a}_vs_{b}"
        detail[key] = {
            "violations": ttests(ra["violations"], rb["violations"]),
            "timesteps": ttests(ra["steps"][ra["success"]], rb["steps"][rb["success"]]),
        }
        p_values[key] = detail[key]["violations"]["welch"]
    out = dict(meta or {})
    out.update(
        agents=agents,
        p_values=p_values,
        p_values_test="Welch's t-test (scipy.stats.ttest_ind, equal_var=False) on violations per "
        "episode (the unit is an episode; seed_level has the tests over training runs); "
        "p_values_detail has the two-sample (equal variance) test too, and both on "
        "timesteps to goal over successful episodes",
        p_values_detail=detail,
        per_goal=per_goal,
        goals=goals.tolist(),
        paper=dict(paper) if paper is not None else None,
    )
    if all(np.unique(r["seed"]).size >= 2 for r in recs.values()):
        out["seed_level"] = seed_level(recs)
    return out


# ---- writers ---------------------------------------------------------------------------------


def _fmt(x, digits: int = 2) -> str:
    return "n/a" if x is None else f"{x:.{digits}f}"


def _fmt_p(p) -> str:
    return "n/a" if p is None else f"{p:.3g}"


# Table I's statistics columns (after the agent and the row's source or goal)
_STAT_COLUMNS = ("violations mean", "median", "std", "timesteps mean", "median", "std", "success")


def _stat_cells(v: Mapping, t: Mapping, success: str) -> list[str]:
    """The :data:`_STAT_COLUMNS` cells of a row: violations ``v`` and timesteps ``t`` (mean,
    median, std), then ``success`` as written."""
    violations = [_fmt(v["mean"]), _fmt(v["median"], 1), _fmt(v["std"])]
    return violations + [_fmt(t[k], 1) for k in ("mean", "median", "std")] + [success]


# the p-values' tests: column name -> key of ttests()
_TESTS = {"two-sample": "student", "Welch": "welch"}


def _md_row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _md_head(columns: Sequence[str], title: str | None = None) -> list[str]:
    """A Markdown table's header and separator rows, under a ``## title`` section when given."""
    section = [] if title is None else [f"## {title}", ""]
    return [*section, _md_row(columns), "|" + "---|" * len(columns)]


def format_markdown(table: Mapping) -> str:
    """Table I in Markdown: ours beside the paper's rows, per goal, and the p-values."""
    lines = [
        f"# Table I: {sum(r['episodes'] for r in table['agents'].values())} episodes "
        f"({table.get('episodes_per_goal', '?')} per goal and seed, {table.get('seeds', '?')} seeds)",
        "",
        "Labels: "
        + ", ".join(
            f"{k} {table[k]}"
            for k in ("preset", "steps", "backend", "physics", "walls", "device")
            if table.get(k) is not None
        ),
        *[
            f"Row {name} read from {label['records_from']} ({label.get('device')}), not executed "
            "again."
            for name, label in table.get("runs", {}).items()
            if "records_from" in label
        ],
        *(
            [f"**Partial table**: rows {', '.join(table['pending'])} were not executed yet."]
            if table.get("pending")
            else []
        ),
        "",
        *_md_head(("agent", "source") + _STAT_COLUMNS),
    ]
    paper = (table.get("paper") or {}).get("agents", {})
    for name, r in table["agents"].items():
        cells = _stat_cells(r["violations"], r["timesteps"], _fmt(r["success_rate"], 3))
        lines.append(_md_row([name, "ours", *cells]))
        if name in paper:
            cells = _stat_cells(paper[name]["violations"], paper[name]["timesteps"], "n/a")
            lines.append(_md_row([name, "paper", *cells]))
    lines += [
        "",
        "Timesteps to goal are over successful episodes; std is numpy's (ddof=0).",
        "",
        *_md_head(
            ("pair", *(f"{k} {t}" for k in ("violations", "timesteps") for t in _TESTS)),
            "p-values per episode (scipy.stats.ttest_ind; the unit is an episode, as the paper's)",
        ),
    ]
    for pair, d in table["p_values_detail"].items():
        p_values = [d[key][test] for key in ("violations", "timesteps") for test in _TESTS.values()]
        lines.append(_md_row([pair, *map(_fmt_p, p_values)]))
    if table.get("paper"):
        lines += ["", f"Paper: {table['paper']['p_values']}."]
    lines += [""]
    if any("tree" in r for r in table["agents"].values()):
        lines += _md_head(("agent", "executed by", "nodes", "depth"), "Tree complexity")
        for name, r in table["agents"].items():
            t = r.get("tree")
            cells = (
                ["policy", "n/a", "n/a"]
                if t is None
                else ["tree", str(t["nodes"]), str(t["depth"])]
            )
            lines.append(_md_row([name, *cells]))
        lines += ["", "Depth counts the nodes on the longest root-to-leaf path.", ""]
    sl = table.get("seed_level")
    if sl:
        lines += _md_head(
            ("agent", "seeds", "violations per episode", "success", "timesteps (successful)"),
            "Over training runs (the unit is a seed; mean over seeds, 95% bootstrap interval)",
        )
        for name, r in sl["agents"].items():
            cells = []
            for key, d in (("violations", 2), ("success", 3), ("timesteps", 1)):
                lo, hi = r[key]["ci95"]
                cells.append(f"{_fmt(r[key]['mean'], d)} [{_fmt(lo, d)}, {_fmt(hi, d)}]")
            lines.append(_md_row([name, str(len(r["seeds"])), *cells]))
        lines += ["", "Welch's t-test on per-seed means (violations; success):", ""]
        for pair, w in sl["welch"].items():
            lines.append(f"- {pair}: {_fmt_p(w['violations'])}; {_fmt_p(w['success'])}")
        lines += [""]
    lines += ["## Per goal", "", *_md_head(("agent", "goal") + _STAT_COLUMNS)]
    for name, rows in table["per_goal"].items():
        for r in rows:
            goal = f"({r['goal'][0]:g}, {r['goal'][1]:g})"
            cells = _stat_cells(r["violations"], r["timesteps"], _fmt(r["success_rate"], 3))
            lines.append(_md_row([name, goal, *cells]))
    return "\n".join(lines) + "\n"


CSV_COLUMNS = (
    "agent", "goal_x", "goal_y", "episodes", "success_rate",
    "violations_mean", "violations_median", "violations_std",
    "timesteps_mean", "timesteps_median", "timesteps_std",
)  # fmt: skip


def format_csv(table: Mapping) -> str:
    """One CSV line per agent (goal columns empty: all goals) and per agent and goal; full precision."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)

    def line(name, goal, r):
        v, t = r["violations"], r["timesteps"]
        vals = [
            r["success_rate"],
            v["mean"],
            v["median"],
            v["std"],
            t["mean"],
            t["median"],
            t["std"],
        ]
        w.writerow([name, *goal, r["episodes"], *("" if x is None else repr(x) for x in vals)])

    for name, r in table["agents"].items():
        line(name, ("", ""), r)
        for g in table["per_goal"][name]:
            line(name, g["goal"], g)
    return buf.getvalue()


def save_records(path: str, records: Mapping[str, Mapping[str, np.ndarray]], goals) -> str:
    """Write the raw records as ``.npz``: keys ``goals`` ``[G, 2]`` and ``<agent>/<field>``."""
    arrays = {"goals": np.asarray(goals, np.float64)}
    for name, rec in records.items():
        for f in RECORD_FIELDS:
            arrays[f"{name}/{f}"] = np.asarray(rec[f])
    np.savez_compressed(path, **arrays)
    return path


def load_records(path: str) -> tuple[dict, np.ndarray]:
    """``(records per agent, goals [G, 2])`` from a file written by :func:`save_records`."""
    with np.load(path) as z:
        goals = z["goals"]
        records: dict[str, dict] = {}
        for key in z.files:
            if key == "goals":
                continue
            name, field = key.rsplit("/", 1)
            records.setdefault(name, {})[field] = z[key]
    return records, goals


def table_paths(out_dir: str, name: str) -> dict[str, str]:
    """The files :func:`write_table1` writes for table ``name``: ``{"json", "md", "csv",
    "records"}``."""
    return {
        "json": os.path.join(out_dir, f"{name}.json"),
        "md": os.path.join(out_dir, f"{name}.md"),
        "csv": os.path.join(out_dir, f"{name}.csv"),
        "records": os.path.join(out_dir, f"{name}_records.npz"),
    }


def write_table1(
    out_dir: str,
    records: Mapping[str, Mapping[str, np.ndarray]],
    goals,
    meta: Mapping | None = None,
    name: str = "table1",
    paper: Mapping | None = None,
    trees: Mapping[str, Mapping | None] | None = None,
) -> dict:
    """Compute Table I and write ``<name>.json``, ``.md``, ``.csv`` and ``<name>_records.npz``.

    ``trees``: see `compute_table1`. Returns ``{"table": dict, "paths": {"json", "md", "csv",
    "records"}}``.
    """
    table = compute_table1(records, goals, meta, paper, trees)
    os.makedirs(out_dir, exist_ok=True)
    paths = table_paths(out_dir, name)
    save_records(paths["records"], records, goals)
    table["records_file"] = os.path.basename(paths["records"])
    with open(paths["json"], "w") as f:
        json.dump(table, f, indent=1, allow_nan=False)
    with open(paths["md"], "w") as f:
        f.write(format_markdown(table))
    with open(paths["csv"], "w") as f:
        f.write(format_csv(table))
    return {"table": table, "paths": paths}
