"""Batched evaluation of trained agents on the paper's goals (docs/design.md#evaluation), with Table I statistics."""

from __future__ import annotations

import json
import os

import jax
import jax.numpy as jnp
import numpy as np

from ebt_jax import bt
from ebt_jax.agents import ebt
from ebt_jax.agents.registry import check_agent
from ebt_jax.envs.render import plot_maze
from ebt_jax.runs import device_kind, load_run, run_config
from ebt_jax.train import make_env

# Fig. 4 of the paper: the five execution goals; goal 2, (0, 8), is the training evaluation goal.
PAPER_GOALS = ((-1.0, 7.0), (0.0, 8.0), (3.0, 6.5), (9.5, 9.5), (8.0, 4.0))


def evaluate_trainer(
    trainer, state, goals=PAPER_GOALS, episodes: int = 20, seed: int = 1234
) -> dict:
    """Evaluate every seed of ``state`` on each goal: ``episodes`` deterministic episodes per goal and seed.

    Returns ``{"goals": [G, 2], "success"|"violations"|"steps": [G, S, E] numpy}``. A goal inside a wall
    or outside the maze raises ``ValueError`` before anything is compiled.
    """
    goals = np.asarray(goals, np.float32)
    trainer.env.check_goals(goals)

    def one(agent, key, goal):
        episodes_, _ = trainer.evaluate(agent, key, goal=goal, num_episodes=episodes)
        return episodes_

    per_goal = jax.vmap(one, in_axes=(None, None, 0))  # goals
    per_seed = jax.jit(jax.vmap(per_goal, in_axes=(0, 0, None)))  # seeds
    S = jax.tree.leaves(state.agent)[0].shape[0]
    keys = jax.random.split(jax.random.PRNGKey(seed), S)
    stats = jax.device_get(per_seed(state.agent, keys, jnp.asarray(goals)))  # [S, G, E]
    out = {n: np.swapaxes(np.asarray(v), 0, 1) for n, v in stats.items()}  # [G, S, E]
    out["goals"] = goals
    return out


def evaluate_run_dir(
    run_dir: str,
    goals=None,
    episodes: int = 20,
    seed: int = 1234,
    executor: str | None = None,
    out: str | None = None,
    tree: str | None = None,
) -> dict:
    """Evaluate the newest checkpoint of a run directory (which may have been moved) on ``goals``
    (default: the paper's five), executed by ``executor``: ``"policy"`` (HIGL's evaluation) or
    ``"tree"`` (the Fig. 3 EBT, higl_safe / ebt runs); None: the agent's own (policy for higl
    and higl_safe, tree for ebt). Writes ``eval.json`` and ``trajectory.png`` (policy) or
    ``eval_tree.json`` and ``eval_tree/`` (tree: one explained episode to the first goal,
    ``episode.png`` among its files) into the run directory; ``out``: the JSON goes there
    instead (e.g. ``experiments/results/ebt_execution.json``). ``tree``: a BehaviorTree.CPP XML
    file of a user-defined tree over the Fig. 3 leaves (``ebt.execute.read_tree``), executed
    instead of Fig. 3 (tree executor): ``eval_tree_<stem>.json`` and ``eval_tree_<stem>/``.

    Returns ``{"text": report table, "json": path, "png": path, "result": the JSON content,
    "read": which checkpoint was read (one line)}``.
    Raises ``FileNotFoundError`` (not a run directory, no checkpoint) or ``ValueError`` (a goal
    in a wall, an executor the run cannot take, bad arguments) before anything is compiled.
    """
    cfg = run_config(run_dir)  # RUN_DIR@best: the best evaluation's checkpoint
    if episodes < 1:
        raise ValueError("episodes must be >= 1")
    if goals is None:
        goals = PAPER_GOALS
    elif not isinstance(goals[0], tuple | list):
        if len(goals) % 2:
            raise ValueError(f"goals are x y pairs, got {len(goals)} numbers")
        goals = tuple(zip(goals[::2], goals[1::2], strict=True))
    if executor is None:
        executor = "tree" if tree is not None else check_agent(cfg.agent.name).executor
    if executor not in ("policy", "tree"):
        raise ValueError(f"unknown executor {executor!r}; choose policy or tree")
    if tree is not None and executor != "tree":
        raise ValueError(f"--tree is executed by the tree executor, not {executor!r}")
    if executor == "tree":
        ebt.check_tree_agent(cfg.agent.name)
    program = None if tree is None else ebt.read_tree(tree)
    make_env(cfg).check_goals(np.asarray(goals, np.float32))  # a goal in a wall fails here
    run = load_run(run_dir)
    trainer, state, which, run_dir = run.trainer, run.state, run.checkpoint, run.run_dir
    chunk = run.steps // cfg.eval_every_steps
    if executor == "tree":
        report = ebt.evaluate_tree(
            trainer, state, goals, episodes=episodes, seed=seed, program=program
        )
    else:
        report = evaluate_trainer(trainer, state, goals, episodes=episodes, seed=seed)
    by = executor if tree is None else f"tree of {tree}"
    head = (f"{run_dir}: {cfg.agent.name} executed by the {by}, {cfg.num_seeds} seeds, "
            f"{which} checkpoint after chunk {chunk} ({chunk * cfg.eval_every_steps} env steps per seed)")  # fmt: skip
    result = {
        "run_dir": run_dir,
        "agent": cfg.agent.name,
        "executor": executor,
        "checkpoint": which,
        "env_steps_per_seed": chunk * cfg.eval_every_steps,
        "seeds": cfg.num_seeds,
        "backend": cfg.env.backend,
        "walls": cfg.env.walls,
        "device": device_kind(),
        "episodes": episodes,
        "goals": np.asarray(report["goals"]).tolist(),
        "per_goal": [
            summarize({n: report[n][g : g + 1] for n in ("success", "violations", "steps")})
            for g in range(len(goals))
        ],
        "all": summarize(report),
    }
    if executor == "tree":
        result["stalls"] = int(np.sum(report["stalls"]))
        shown = ebt.execute.fig3_structure() if program is None else program
        result["tree"] = {"file": tree, **bt.complexity(shown)}
    label = executor if tree is None else f"tree_{ebt.tree_stem(tree)}"
    name = "eval.json" if executor == "policy" else f"eval_{label}.json"
    path = os.path.join(run_dir, name) if out is None else out
    if os.path.dirname(path):
        os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        json.dump(result, f, indent=1)
    if executor == "tree":
        shown = ebt.explain_trained(
            trainer, state, goals[0], os.path.join(run_dir, f"eval_{label}"), executor="tree",
            program=program,
        )  # fmt: skip
        png = shown["paths"]["episode.png"]
    else:
        png = plot_eval_trajectory(
            trainer, state, os.path.join(run_dir, "trajectory.png"), goal=tuple(goals[0])
        )
    text = head + "\n" + format_report(report)
    return {"text": text, "json": path, "png": png, "result": result, "read": run.read}


def summarize(report: dict) -> dict:
    """Table I statistics over all goals, seeds and episodes (timesteps over successful episodes)."""
    viol = report["violations"].reshape(-1)
    succ = report["success"].reshape(-1) > 0
    steps = report["steps"].reshape(-1)[succ]

    def stats(x):
        if x.size == 0:
            return {"mean": float("nan"), "median": float("nan"), "std": float("nan")}
        return {"mean": float(np.mean(x)), "median": float(np.median(x)), "std": float(np.std(x))}

    return {
        "violations": stats(viol),
        "timesteps": stats(steps),
        "success_rate": float(np.mean(succ)),
    }


def format_report(report: dict) -> str:
    """A plain-text table: per goal success rate, violations and steps to goal."""
    lines = [
        f"{'goal':>14} {'success':>8} {'viol mean':>10} {'viol med':>9} {'steps mean':>11} {'steps med':>10}"
    ]
    for g, goal in enumerate(report["goals"]):
        sub = {n: report[n][g : g + 1] for n in ("success", "violations", "steps")}
        sub["goals"] = report["goals"][g : g + 1]
        s = summarize(sub)
        lines.append(
            f"{str(tuple(np.round(goal, 2).tolist())):>14} {s['success_rate']:8.2f} {s['violations']['mean']:10.2f} "
            f"{s['violations']['median']:9.1f} {s['timesteps']['mean']:11.1f} {s['timesteps']['median']:10.1f}"
        )
    s = summarize(report)
    lines.append(
        f"{'all':>14} {s['success_rate']:8.2f} {s['violations']['mean']:10.2f} {s['violations']['median']:9.1f} "
        f"{s['timesteps']['mean']:11.1f} {s['timesteps']['median']:10.1f}"
    )
    return "\n".join(lines)


def plot_eval_trajectory(
    trainer, state, path: str, goal=(0.0, 8.0), seed_index: int = 0, key: int = 0
) -> str:
    """PNG of one deterministic evaluation episode of seed ``seed_index``: path, subgoals, start, goal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trainer.env.check_goals(np.asarray([goal], np.float32))
    agent = jax.tree.map(lambda x: x[seed_index], state.agent)
    stats, traj = jax.jit(
        lambda ag, kk: trainer.evaluate(ag, kk, goal=jnp.asarray(goal, jnp.float32), num_episodes=1)
    )(agent, jax.random.PRNGKey(key))
    stats, traj = jax.device_get((stats, traj))
    n = int(traj["active"][0].sum())
    xy = traj["xy"][0][: n + 1]
    fig, ax = plt.subplots(figsize=(5, 5))
    plot_maze(
        ax,
        trainer.env.maze,
        trajectory=xy,
        start=xy[0],
        goal=np.asarray(goal),
        # an agent with subgoals records them per step; one is proposed every k steps
        subgoals=traj["subgoal"][0][: n : trainer.cfg.agent.k] if "subgoal" in traj else None,
    )
    reached = bool(stats["success"][0] > 0)
    verdict = f"reached in {n} steps" if reached else f"not reached in {n} steps"
    ax.set_title(f"{trainer.cfg.agent.name}: goal {tuple(goal)} {verdict}")
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path
