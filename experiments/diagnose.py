"""Why a trained HIGL-family agent does not reach a goal: its planner and value landscape.

    python experiments/diagnose.py RUN_DIR [--goal 0 8] [--backend kinematic] [--out DIR]

From the newest checkpoint of RUN_DIR (seed 0) it writes ``DIR/diagnosis.json`` and
``DIR/trajectory.png``:

- the training landmarks (coverage FPS + novelty store) the manager's planner sees;
- the landmark the planner picks towards the goal from the start and from points along the
  corridors (the manager's landmark loss pulls its subgoals towards that landmark);
- the controller's pair values V(start → p) for points along the corridors and one inside the
  inner wall (the planner's edge weights, cut below ``clip_v``);
- the subgoal the manager proposes at the start, and the five-goal evaluation (policy);
- the evaluation trajectory to the goal over the maze.

Nothing is trained; ``--backend`` executes on another physics backend (e.g. the kinematic twin,
which compiles in seconds) with the same learned state.
"""

from __future__ import annotations

import dataclasses
import json
import os
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
import tyro

from ebt_jax import evaluate
from ebt_jax.agents.higl import acting
from ebt_jax.results import experiments as ex

# points along the U-maze corridors from the start to (0, 8), and one inside the inner wall
PROBES = ((2.0, 0.0), (4.0, 0.0), (8.0, 0.0), (8.0, 4.0), (8.0, 8.0), (4.0, 8.0), (0.0, 8.0))
IN_WALL = (0.0, 2.5)


def diagnose(run_dir: str, goal=(0.0, 8.0), backend: str | None = None, out: str | None = None):
    run = ex.on_backend(ex.load_run(run_dir), backend)
    agent, env = run.trainer.agent, run.trainer.env
    state = jax.tree.map(lambda x: x[0], run.state.agent)
    g = jnp.asarray([goal], jnp.float32)
    start = env.reset(jax.random.PRNGKey(0), goal=g[0]).obs[None]
    lm_obs, lm_xy = acting.training_landmarks(agent, state, jax.random.PRNGKey(1))

    def at(p):
        return start.at[0, :2].set(jnp.asarray(p, jnp.float32))

    picks = {
        str(tuple(float(v) for v in np.asarray(start[0, :2]))): acting.plan(
            agent, state, lm_obs, lm_xy, start, g
        )[0]
    }
    for p in PROBES[1:-1]:
        picks[str(p)] = acting.plan(agent, state, lm_obs, lm_xy, at(p), g)[0]
    dst = jnp.asarray(PROBES + (IN_WALL,), jnp.float32)
    n = dst.shape[0]
    values = acting.pair_value(
        agent, state, jnp.repeat(start, n, 0), jnp.repeat(start[:, :2], n, 0), dst
    )
    report = evaluate.evaluate_trainer(run.trainer, run.state, episodes=10)
    out = out or os.path.join(run_dir, "diagnosis")
    os.makedirs(out, exist_ok=True)
    png = evaluate.plot_eval_trajectory(
        run.trainer, run.state, os.path.join(out, "trajectory.png"), goal=tuple(goal)
    )
    result = {
        "run_dir": run_dir,
        "agent": run.trainer.cfg.agent.name,
        "steps": run.steps,
        "executed_on": run.trainer.cfg.env.backend,
        "trained_on": run.trained_backend or run.trainer.cfg.env.backend,
        "goal": list(goal),
        "landmarks_xy": np.asarray(lm_xy).round(3).tolist(),
        "landmark_clearance": agent.config.landmark_clearance,
        "planner_pick_from": {k: np.asarray(v).round(3).tolist() for k, v in picks.items()},
        "clip_v": agent.config.clip_v,
        "pair_value_from_start": {
            str(tuple(map(float, p))): float(v)
            for p, v in zip(np.asarray(dst), values, strict=True)
        },
        "in_wall_probe": list(IN_WALL),
        "subgoal_at_start": np.asarray(acting.subgoal(agent, state, start, g)[0]).round(3).tolist(),
        "evaluation_text": evaluate.format_report(report),
    }
    path = os.path.join(out, "diagnosis.json")
    with open(path, "w") as f:
        json.dump(result, f, indent=1)
    return result, path, png


@dataclasses.dataclass(frozen=True)
class DiagnoseConfig:
    """What a trained run's planner, controller values and manager do on the way to a goal."""

    # the trained run directory
    run_dir: tyro.conf.Positional[str]
    # x y of the goal diagnosed
    goal: tuple[float, float] = (0.0, 8.0)
    # execute on this physics backend instead of the one the run trained on
    backend: Literal["mjx", "kinematic"] | None = None
    # where the JSON and PNG go (None: RUN_DIR/diagnosis)
    out: str | None = None


def main(argv: list[str] | None = None) -> None:
    a = tyro.cli(DiagnoseConfig, args=argv, description=__doc__)
    result, path, png = diagnose(a.run_dir, tuple(a.goal), a.backend, a.out)
    print(f"{result['agent']} after {result['steps']} steps, executed on {result['executed_on']}")
    print("planner's landmark towards", result["goal"], "from:")
    for k, v in result["planner_pick_from"].items():
        print(f"  {k} -> {v}")
    print("controller value V(start -> p):")
    for k, v in result["pair_value_from_start"].items():
        print(f"  {k}: {v:.1f}")
    print("manager's subgoal at the start:", result["subgoal_at_start"])
    print(result["evaluation_text"])
    print(f"wrote {path} and {png}")


if __name__ == "__main__":
    main()
