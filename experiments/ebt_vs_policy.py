"""The execution tree against its own policy: success per goal, same agent, same episode starts.

For each agent (a run directory or ``shipped:<agent>``, a higl_safe / ebt checkpoint), every
seed is executed on each goal twice from the same start states (the same keys): by the Fig. 3
tree (``ebt_jax.agents.ebt.evaluate_tree``) and by the policy alone (HIGL's evaluation,
``ebt_jax.evaluate.evaluate_trainer``). The goals are the paper's five and a spread over the
whole maze: the points of a regular grid (``--spacing``) at least ``--margin`` from every wall and
farther than the success radius from the start (nearer ones are reached at step 0 by both).
A goal passes when tree success >= policy success - ``--tolerance``. Writes
``experiments/results/ebt_vs_policy.json`` and prints a Markdown table.

    python experiments/ebt_vs_policy.py                      # shipped higl_safe and ebt
    python experiments/ebt_vs_policy.py --agents RUN_DIR --episodes 100 --backend kinematic
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from typing import Literal

import numpy as np
import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ebt_jax.evaluate import PAPER_GOALS  # noqa: E402


@dataclasses.dataclass(frozen=True)
class Config:
    """Tree against policy on many goals."""

    # agents compared: run directories (RUN_DIR@best allowed) or shipped:<agent>
    agents: tuple[str, ...] = ("shipped:higl_safe", "shipped:ebt")
    # episodes per goal and seed (start jitter from the env's reset)
    episodes: int = 100
    # grid spacing of the spread goals (0: the paper's five goals only)
    spacing: float = 2.0
    # spread goals keep at least this distance from every wall
    margin: float = 0.75
    # a goal passes when tree success >= policy success - tolerance
    tolerance: float = 0.05
    # key of the episodes' start jitter (the same for both executors)
    seed: int = 1234
    # execute on this physics backend (None: each agent's own)
    backend: Literal["mjx", "kinematic"] | None = None
    # JSON written here
    out: str = "experiments/results/ebt_vs_policy.json"


def spread_goals(env, spacing: float, margin: float) -> np.ndarray:
    """Grid points [G, 2] over the maze's bounds, ``margin`` from every wall, beyond the success
    radius of the start."""
    if spacing <= 0:
        return np.zeros((0, 2), np.float32)
    (x0, y0), (x1, y1) = env.maze.bounds
    xs = np.arange(x0 + spacing / 2, x1, spacing)
    ys = np.arange(y0 + spacing / 2, y1, spacing)
    grid = np.stack(np.meshgrid(xs, ys, indexing="xy"), -1).reshape(-1, 2).astype(np.float32)
    clear = np.asarray(env.clearance(grid)) >= margin
    far = np.linalg.norm(grid - env.maze.start, axis=-1) > env.config.success_radius
    return grid[clear & far]


def compare(cfg: Config, log=print) -> dict:
    """Run the comparison (module doc); returns the JSON content."""
    from ebt_jax.agents import ebt
    from ebt_jax.evaluate import evaluate_trainer
    from ebt_jax.results.experiments import device_kind, load_source, run_config, run_labels

    if cfg.episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {cfg.episodes}")
    if not cfg.agents:
        raise ValueError("agents: give at least one run directory or shipped:<agent>")
    for source in cfg.agents:  # every agent checked before anything is compiled
        ebt.check_tree_agent(run_config(source).agent.name)
    out = {"device": device_kind(), "episodes_per_goal": cfg.episodes, "tolerance": cfg.tolerance}
    out["eval_seed"], out["agents"] = cfg.seed, []
    for source in cfg.agents:
        run = load_source(source, cfg.backend)
        env = run.trainer.env
        paper = np.asarray(PAPER_GOALS, np.float32)
        spread = spread_goals(env, cfg.spacing, cfg.margin)
        spread = spread[~(spread[:, None] == paper[None]).all(-1).any(-1)]  # not twice
        goals = np.concatenate([paper, spread])
        env.check_goals(goals)
        reports, walls = {}, {}
        for executor in ("tree", "policy"):
            t0 = time.perf_counter()
            if executor == "tree":
                reports[executor] = ebt.evaluate_tree(
                    run.trainer, run.state, goals, cfg.episodes, cfg.seed
                )
            else:
                reports[executor] = evaluate_trainer(
                    run.trainer, run.state, goals, cfg.episodes, cfg.seed
                )
            walls[executor] = time.perf_counter() - t0
            log(f"{source}: {executor} on {len(goals)} goals in {walls[executor]:.1f}s")
        rows = []
        for g, goal in enumerate(goals):
            row = {"goal": goal.tolist(), "paper_goal": g < len(PAPER_GOALS)}
            for executor, rep in reports.items():
                succ = rep["success"][g].reshape(-1) > 0
                steps = rep["steps"][g].reshape(-1)[succ]
                row[executor] = {
                    "success": float(np.mean(succ)),
                    "violations_mean": float(np.mean(rep["violations"][g])),
                    "timesteps_mean": float(np.mean(steps)) if steps.size else None,
                }
            row["stalls"] = int(np.sum(reports["tree"]["stalls"][g]))
            row["delta"] = row["tree"]["success"] - row["policy"]["success"]
            row["passes"] = row["delta"] >= -cfg.tolerance
            rows.append(row)
        out["agents"].append(
            {
                "source": source,
                **run_labels(run),
                "execution_wall_s": walls,
                "goals": rows,
                "all_pass": all(r["passes"] for r in rows),
                "worst_delta": min(r["delta"] for r in rows),
            }
        )
    if os.path.dirname(cfg.out):
        os.makedirs(os.path.dirname(cfg.out), exist_ok=True)
    with open(cfg.out, "w") as f:
        json.dump(out, f, indent=1)
    log(markdown(out))
    log(f"wrote {cfg.out}")
    return out


def markdown(result: dict) -> str:
    """The comparison as a Markdown table (one row per goal, tree | policy per agent)."""
    agents = result["agents"]
    head = "| goal | " + " | ".join(f"{a['source']} tree / policy" for a in agents) + " |"
    lines = [head, "| --- |" + " --- |" * len(agents)]
    for g, row in enumerate(agents[0]["goals"]):
        name = ("**({:g}, {:g})**" if row["paper_goal"] else "({:g}, {:g})").format(*row["goal"])
        cells = []
        for a in agents:
            r = a["goals"][g]
            mark = "" if r["passes"] else " ✗"
            cells.append(f"{r['tree']['success']:.2f} / {r['policy']['success']:.2f}{mark}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    compare(tyro.cli(Config, args=argv, description=__doc__))


if __name__ == "__main__":
    main()
