"""Figure 5: training curves (eval success on goal (0, 8) and violations) vs env steps, mean ± std over seeds.

Trains each agent with the ``paper`` preset (HIGL's budget: 500k env steps per seed, evaluation every
5000 steps), all seeds of an agent in one compiled program, then writes
``experiments/results/figure5.json`` (SPEC §H format, merged with agents already in the file) and
``experiments/results/figure5.png``.

    python experiments/figure5.py --agents higl --seeds 4            # GPU: the paper's run
    python experiments/figure5.py --agents higl --preset quick       # CPU: minutes, reduced scale
    python experiments/figure5.py --from-run runs/paper_cpu --name figure5_paper_cpu  # a finished
        # or interrupted `ebt-jax train` run directory -> curves (no training)
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from ebt_jax import plots  # noqa: E402
from ebt_jax.train import Trainer, preset, read_history  # noqa: E402


def _entry(c: dict, **info) -> dict:
    """One agent's SPEC §H entry: curves (mean and std over seeds) plus how they were made."""
    return {
        "steps": c["steps"].tolist(),
        "success_mean": c["success"].mean(1).tolist(),
        "success_std": c["success"].std(1).tolist(),
        "violations_mean": c["violations"].mean(1).tolist(),
        "violations_std": c["violations"].std(1).tolist(),
        **info,
    }


def main(argv=None) -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--agents", nargs="+", default=["higl"], choices=["higl", "higl_safe", "ebt"])
    p.add_argument("--preset", default="paper", choices=["paper", "quick", "tiny"])
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument(
        "--total-steps", type=int, default=None, help="override the preset's env steps per seed"
    )
    p.add_argument("--num-envs", type=int, default=None, help="override parallel envs per seed")
    p.add_argument("--backend", default=None, choices=["mjx", "kinematic"])
    p.add_argument("--out", default=os.path.join(ROOT, "experiments", "results"))
    p.add_argument("--runs", default=os.path.join(ROOT, "runs"))
    p.add_argument(
        "--resume", action="store_true", help="continue interrupted runs from their checkpoints"
    )
    p.add_argument(
        "--time-budget-s",
        type=float,
        default=None,
        help="per agent: stop at the last chunk boundary within this wall-clock budget and write "
        "the partial curve (marked complete: false); --resume continues it",
    )
    p.add_argument(
        "--from-run",
        nargs="+",
        default=None,
        metavar="DIR",
        help="read the curves of existing run directories (config.json + metrics JSONL) instead "
        "of training",
    )
    p.add_argument("--name", default="figure5", help="basename of the JSON and PNG written")
    p.add_argument("--device", default=None, help="with --from-run: the device the run used")
    args = p.parse_args(argv)

    os.makedirs(args.out, exist_ok=True)
    json_path = os.path.join(args.out, f"{args.name}.json")
    result = {"agents": {}}
    if os.path.exists(json_path):
        with open(json_path) as f:
            result = json.load(f)
    curves = {}
    for run_dir in args.from_run or []:
        with open(os.path.join(run_dir, "config.json")) as f:
            rc = json.load(f)
        history = read_history(run_dir, rc["num_seeds"])
        if not history:
            raise SystemExit(f"{run_dir}: no metrics JSONL for all {rc['num_seeds']} seeds")
        agent = rc["agent"]["name"]
        c = plots.curve_arrays(history)
        curves[agent] = c
        result["agents"][agent] = _entry(
            c,
            seeds=rc["num_seeds"],
            eval_episodes=rc["eval_episodes"],
            preset=os.path.basename(os.path.normpath(run_dir)),
            backend=rc["env"]["backend"],
            device=args.device or "unknown",
            wall_clock_s=float(history[-1]["wall_s"][0]) if "wall_s" in history[-1] else None,
            complete=int(c["steps"][-1]) == rc["total_steps"],
        )
    for agent in [] if args.from_run else args.agents:
        over = dict(
            num_seeds=args.seeds, out_dir=os.path.join(args.runs, f"figure5_{args.preset}_{agent}")
        )
        if args.total_steps is not None:
            over["total_steps"] = args.total_steps
        if args.num_envs is not None:
            over["num_envs"] = args.num_envs
        cfg = preset(args.preset, agent, **over)
        if args.backend is not None:
            import dataclasses

            cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, backend=args.backend))
        print(f"== {agent}: {cfg.num_seeds} seeds x {cfg.total_steps} steps, backend {cfg.env.backend}, "
              f"device {jax.devices()[0].device_kind}", flush=True)  # fmt: skip
        t0 = time.perf_counter()
        trainer = Trainer(cfg, log=lambda s: print(s, flush=True))
        _, history = trainer.fit(resume=args.resume, time_budget_s=args.time_budget_s)
        wall = time.perf_counter() - t0
        c = plots.curve_arrays(history)
        curves[agent] = c
        result["agents"][agent] = _entry(
            c,
            seeds=cfg.num_seeds,
            eval_episodes=cfg.eval_episodes,
            preset=args.preset,
            backend=cfg.env.backend,
            device=jax.devices()[0].device_kind,
            wall_clock_s=wall,
            complete=int(c["steps"][-1]) == cfg.total_steps,
        )
        best = float(np.max(c["success"].mean(1)))
        print(f"== {agent}: wall-clock {wall:.1f}s (compile included), best mean eval success {best:.2f}, "
              f"final {c['success'].mean(1)[-1]:.2f}", flush=True)  # fmt: skip
    with open(json_path, "w") as f:
        json.dump(result, f, indent=1)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    all_curves = {
        n: {
            "steps": np.asarray(v["steps"]),
            "success": np.stack([np.asarray(v["success_mean"])] * 1, 1),
            "violations": np.stack([np.asarray(v["violations_mean"])] * 1, 1),
        }
        for n, v in result["agents"].items()
    }
    all_curves.update(curves)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    plots.plot_curves(a1, a2, all_curves)
    fig.suptitle("Fig. 5: evaluation over training (mean ± std over seeds)")
    fig.tight_layout()
    png = os.path.join(args.out, f"{args.name}.png")
    fig.savefig(png, dpi=120)
    print(f"wrote {json_path} and {png}")


if __name__ == "__main__":
    main()
