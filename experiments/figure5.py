"""Figure 5: training curves (eval success on goal (0, 8) and violations) vs env steps, mean ± std over seeds.

Trains each agent with the ``paper`` preset (HIGL's budget: 500k env steps per seed, evaluation every
5000 steps), all seeds of an agent in one compiled program, then writes
``experiments/results/figure5.json`` (SPEC §H format, merged with agents already in the file) and
``experiments/results/figure5.png``.

    python experiments/figure5.py paper-higl --agents higl higl_safe --num-seeds 4   # GPU: the paper's run
    python experiments/figure5.py quick-higl --agents higl --num-seeds 2             # CPU: minutes
    python experiments/figure5.py --from-run runs/paper_cpu --name figure5_paper_cpu  # a finished
        # or interrupted `ebt-jax train` run directory -> curves (no training)
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time

import jax
import numpy as np
import tyro

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from ebt_jax import plots  # noqa: E402
from ebt_jax.train import HostConfig, Trainer, preset, read_history, with_agent  # noqa: E402
from ebt_jax.train.config import PresetConfig  # noqa: E402


@dataclasses.dataclass(frozen=True)
class Figure5:
    """Train each agent with one run config (all seeds of an agent in one program), or read
    finished run directories, and draw Fig. 5."""

    # the run of every agent: a preset, then any TrainConfig override (--num-seeds, --env.backend)
    config: PresetConfig = preset("paper", "higl", num_seeds=4)
    # agents trained with that config (the agent-specific fields follow each agent)
    agents: tuple[str, ...] = ("higl",)
    # where figure5.json / .png go
    out: str = os.path.join(ROOT, "experiments", "results")
    # run directories go under here (one per agent)
    runs: str = os.path.join(ROOT, "runs")
    # continue interrupted runs from their checkpoints
    resume: bool = False
    # per agent: stop at the last chunk boundary within this budget (partial curve, complete: false)
    time_budget_s: float | None = None
    # read the curves of existing run directories (config.json + metrics JSONL) instead of training
    from_run: tuple[str, ...] = ()
    # basename of the JSON and PNG written
    name: str = "figure5"
    # with --from-run: the device the run used
    device: str | None = None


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
    args = tyro.cli(
        Figure5,
        args=argv,
        description=__doc__,
        config=(tyro.conf.CascadeSubcommandArgs,),
    )
    os.makedirs(args.out, exist_ok=True)
    json_path = os.path.join(args.out, f"{args.name}.json")
    result = {"agents": {}}
    if os.path.exists(json_path):
        with open(json_path) as f:
            result = json.load(f)
    curves = {}
    for run_dir in args.from_run:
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
        cfg = with_agent(args.config, agent)
        preset_name = f"{cfg.env.backend}_{cfg.total_steps}"
        host = HostConfig(out_dir=os.path.join(args.runs, f"figure5_{preset_name}_{agent}"))
        print(f"== {agent}: {cfg.num_seeds} seeds x {cfg.total_steps} steps, backend {cfg.env.backend}, "
              f"device {jax.devices()[0].device_kind}", flush=True)  # fmt: skip
        t0 = time.perf_counter()
        trainer = Trainer(cfg, host, log=lambda s: print(s, flush=True))
        _, history = trainer.fit(resume=args.resume, time_budget_s=args.time_budget_s)
        wall = time.perf_counter() - t0
        c = plots.curve_arrays(history)
        curves[agent] = c
        result["agents"][agent] = _entry(
            c,
            seeds=cfg.num_seeds,
            eval_episodes=cfg.eval_episodes,
            preset=preset_name,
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
