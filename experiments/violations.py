"""Where a trained agent's deterministic evaluation violates safety, and with which subgoal in force.

    python experiments/violations.py RUN_DIR [RUN_DIR ...] [--episodes 20] [--name violations]

For every seed of every run, ``--episodes`` deterministic evaluation episodes towards the
evaluation goal (HIGL's evaluation: the subgoal policy every k steps, no landmarks, no noise) are
recorded step by step, and each step that is a safety violation is attributed:

- *which wall face* the centre is pressed against (the nearest face of the nearest wall cell:
  the outer ring's ``bottom/top/left/right`` or the inner wall's);
- *the subgoal in force*: whether the absolute subgoal (achieved goal + relative subgoal) lies
  inside a wall, behind the face the agent is pressed against (the straight segment to it
  crosses a wall), or in free space in reach;
- *where the subgoal points*: the cosine between the direction to it and the face's inward
  normal, and its distance;
- *motion*: the share of violation steps on which the centre moved less than 0.01.

A physics-only probe (:func:`contact_probe`) pushes the point into the inner wall's bottom face
in the first run's env and reads the velocity the contact builds. Writes
``experiments/results/<name>.json`` (per run and seed: success, violations per episode, the
shares above; the probe) and ``<name>.png`` (the violation steps over the maze, coloured by the kind of
subgoal in force). The numbers are read from the episodes; nothing is assumed.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys

import numpy as np
import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ebt_jax.validation import fail  # noqa: E402


@dataclasses.dataclass(frozen=True)
class Args:
    """Attribute the safety violations of runs' deterministic evaluations."""

    # run directories written by `ebt-jax train` (RUN_DIR@best: the best evaluation's checkpoint)
    runs: tyro.conf.Positional[tuple[str, ...]]
    # deterministic episodes per seed
    episodes: int = 20
    # evaluation key (start jitter)
    seed: int = 1234
    # basename of the JSON and PNG written to out_dir
    name: str = "violations"
    out_dir: str = "experiments/results"
    # a line saying how the runs were made (kept in the JSON)
    note: str = ""


SUBGOAL_KINDS = ("in_wall", "behind_wall", "free_in_reach")
# what each seed's record says of its violation steps, besides the subgoal kinds
SHARES = (
    "subgoal_towards_face_cos_mean",
    "subgoal_distance_mean",
    "face_share",
    "steps_moved_less_than_0.01",
)


def _segment_crosses_wall(maze, a: np.ndarray, b: np.ndarray, n: int = 64) -> np.ndarray:
    """[N] whether the straight segments a→b ([N, 2] each) pass through a wall cell."""
    import jax.numpy as jnp

    s = np.linspace(0.0, 1.0, n)[None, :, None]
    pts = a[:, None] + s * (b - a)[:, None]
    inside = np.asarray(maze.in_wall(jnp.asarray(pts.reshape(-1, 2)))).reshape(len(a), n)
    return inside.any(1)


def _nearest_face(maze, xy: np.ndarray) -> tuple[list[str], np.ndarray]:
    """The nearest wall face to each centre ([N, 2]), named by its wall (``outer``/``inner``)
    and the side of that wall it is on, and its inward normal ([N, 2], free space → wall)."""
    centers = np.asarray(maze.wall_centers)
    half = maze.scale / 2.0
    lo, hi = centers - half, centers + half  # [W, 2]
    d = xy[:, None] - np.clip(xy[:, None], lo[None], hi[None])  # [N, W, 2] wall point → centre
    dist = np.linalg.norm(d, axis=-1)
    w = dist.argmin(1)
    dv = d[np.arange(len(xy)), w]
    normal = -dv / np.maximum(np.linalg.norm(dv, axis=-1, keepdims=True), 1e-9)
    (x0, y0), (x1, y1) = maze.bounds
    names = []
    for c, n in zip(centers[w], normal, strict=True):
        outer = c[0] - half < x0 or c[0] + half > x1 or c[1] - half < y0 or c[1] + half > y1
        o = -n  # from the wall to the centre: the side of the wall the face is on
        side = (
            ("left" if o[0] < 0 else "right")
            if abs(o[0]) > abs(o[1])
            else ("bottom" if o[1] < 0 else "top")
        )
        names.append(f"{'outer' if outer else 'inner'}_{side}")
    return names, normal


def diagnose_run(source: str, episodes: int, seed: int) -> tuple[dict, dict, object]:
    import jax
    import jax.numpy as jnp

    from ebt_jax.runs import load_run

    run = load_run(source)
    trainer, env = run.trainer, run.trainer.env
    maze, goal = env.maze, jnp.asarray(env.config.eval_goal, jnp.float32)

    def evaluate(agent, key):
        return trainer.evaluate(agent, key, goal=goal, num_episodes=episodes)

    S = jax.tree.leaves(run.state.agent)[0].shape[0]
    keys = jax.random.split(jax.random.PRNGKey(seed), S)
    ep, traj = jax.device_get(jax.jit(jax.vmap(evaluate))(run.state.agent, keys))
    seeds, points = [], {k: [] for k in SUBGOAL_KINDS}
    for s in range(S):
        xy_next = np.asarray(traj["xy"][s, :, 1:])  # [E, T, 2] after each step
        xy_prev = np.asarray(traj["xy"][s, :, :-1])
        active = np.asarray(traj["active"][s]) > 0
        sg = np.asarray(traj["subgoal"][s])  # absolute subgoal in force at each step
        clear = np.asarray(maze.clearance(jnp.asarray(xy_next.reshape(-1, 2))))
        viol = active & (clear.reshape(xy_next.shape[:2]) < env.config.eps)
        xv, pv, gv = xy_next[viol], xy_prev[viol], sg[viol]
        record = {
            "seed": s,
            "success": float(np.mean(ep["success"][s])),
            "violations_per_episode": float(np.mean(ep["violations"][s])),
            "violation_steps": int(viol.sum()),
        }
        kinds = np.zeros(0, int)
        if len(xv):
            in_wall = np.asarray(maze.in_wall(jnp.asarray(gv)))
            behind = ~in_wall & _segment_crosses_wall(maze, xv, gv)
            kinds = np.where(in_wall, 0, np.where(behind, 1, 2))
            faces, normal = _nearest_face(maze, xv)
            to_subgoal = gv - xv
            distance = np.linalg.norm(to_subgoal, axis=-1)
            # where the subgoal points, against the face's inward normal
            cos = np.einsum("nd,nd->n", to_subgoal, normal) / np.maximum(distance, 1e-9)
            moved = np.linalg.norm(xv - pv, axis=-1)
            shares = {
                "subgoal_towards_face_cos_mean": float(np.mean(cos)),
                "subgoal_distance_mean": float(np.mean(distance)),
                "face_share": {
                    f: float(np.mean(np.asarray(faces) == f)) for f in sorted(set(faces))
                },
                "steps_moved_less_than_0.01": float(np.mean(moved < 0.01)),
            }
        else:
            shares = dict.fromkeys(SHARES)
            shares["face_share"] = {}
        record["subgoal_in_force"] = {
            k: float(np.sum(kinds == i) / max(len(xv), 1)) for i, k in enumerate(SUBGOAL_KINDS)
        }
        record.update(shares)
        seeds.append(record)
        for i, k in enumerate(SUBGOAL_KINDS):
            points[k].append(xv[kinds == i])
    summary = {"run": source, "read": run.read, "steps": run.steps, "seeds": seeds}
    return (
        summary,
        {k: np.concatenate(v) if v else np.zeros((0, 2)) for k, v in points.items()},
        maze,
    )


def draw(path: str, maze, points: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ebt_jax.envs.render import plot_maze

    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    plot_maze(ax, maze, show_agent=False)
    colours = {"in_wall": "tab:red", "behind_wall": "tab:orange", "free_in_reach": "tab:blue"}
    for k, pts in points.items():
        if len(pts):
            ax.scatter(
                pts[:, 0], pts[:, 1], s=4, alpha=0.3, color=colours[k], label=f"{k} ({len(pts)})"
            )
    ax.legend(
        loc="upper right", fontsize=7, title="subgoal in force at a violation", title_fontsize=7
    )
    ax.set_title("Violation steps of the deterministic evaluation", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def contact_probe(source: str, steps: int = 30) -> dict:
    """The pinned state, physics alone: from (x, 1.5) below the inner wall's bottom face, heading
    up, full forward command for ``steps`` steps in the run's env (its physics and wall model).
    Returns the final centre, its clearance and qvel: the velocity HIGL's observation carries
    (``env.obs_velocity="qvel"``) and a zero-velocity observation hides."""
    import jax
    import jax.numpy as jnp

    from ebt_jax.runs import run_config
    from ebt_jax.train.program import make_env

    env = make_env(run_config(source))
    state = env.reset_to(jnp.array([0.5, 1.5, np.pi / 2]), jnp.asarray(env.config.eval_goal))
    step = jax.jit(env.step)
    for _ in range(steps):
        state = step(state, jnp.array([1.0, 0.0]))
    ps = state.pipeline_state
    return {
        "start": [0.5, 1.5, float(np.pi / 2)],
        "action": [1.0, 0.0],
        "steps": steps,
        "qpos": np.asarray(ps.qpos).round(4).tolist(),
        "clearance": float(env.maze.clearance(ps.qpos[:2])),
        "qvel": np.asarray(ps.qvel).round(4).tolist(),
        "observed_velocity": np.asarray(state.obs[3:6]).round(4).tolist(),
    }


def main(argv=None) -> dict:
    args = tyro.cli(Args, args=argv)
    if not args.runs:
        fail("runs: give at least one run directory")
    records, allpts, maze = [], {k: [] for k in SUBGOAL_KINDS}, None
    for r in args.runs:
        rec, pts, maze = diagnose_run(r, args.episodes, args.seed)
        records.append(rec)
        for k in SUBGOAL_KINDS:
            allpts[k].append(pts[k])
        for s in rec["seeds"]:
            print(f"{r} seed {s['seed']}: success {s['success']:.2f}, violations/ep {s['violations_per_episode']:.1f}, "
                  f"subgoal in force {s['subgoal_in_force']}, faces {s['face_share']}")  # fmt: skip
    pts = {k: np.concatenate(v) for k, v in allpts.items()}
    os.makedirs(args.out_dir, exist_ok=True)
    out = {
        "note": args.note,
        "episodes_per_seed": args.episodes,
        "eval_seed": args.seed,
        "contact_probe": contact_probe(args.runs[0]),
        "runs": records,
    }
    path = os.path.join(args.out_dir, f"{args.name}.json")
    with open(path, "w") as f:
        json.dump(out, f, indent=1)
    draw(os.path.join(args.out_dir, f"{args.name}.png"), maze, pts)
    print(f"wrote {path} and {args.name}.png")
    return out


if __name__ == "__main__":
    main()
