"""Figures: training curves (Fig. 5 style, mean ± std over seeds)."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def curve_arrays(history: list[dict]) -> dict[str, np.ndarray]:
    """Per-chunk history (values are per-seed lists) -> steps [C], success/violations [C, S]
    (evaluation), and train_violations [C, S] (per training episode) when recorded."""
    steps = np.asarray([h["steps"] for h in history])
    succ = np.asarray([np.atleast_1d(h["eval/success"]) for h in history], dtype=float)
    viol = np.asarray([np.atleast_1d(h["eval/violations"]) for h in history], dtype=float)
    out = {"steps": steps, "success": succ, "violations": viol}
    if history and all("train/violations" in h for h in history):
        out["train_violations"] = np.asarray(
            [np.atleast_1d(h["train/violations"]) for h in history], dtype=float
        )
    return out


def plot_curves(ax_succ, ax_viol, curves: dict[str, dict[str, np.ndarray]]) -> None:
    """Draw one line (mean) and band (± std) per agent on success and violation axes."""
    for name, c in curves.items():
        for ax, key in ((ax_succ, "success"), (ax_viol, "violations")):
            mean, std = c[key].mean(1), c[key].std(1)
            (line,) = ax.plot(c["steps"], mean, label=name)
            ax.fill_between(c["steps"], mean - std, mean + std, color=line.get_color(), alpha=0.2)
    style_curve_axes(ax_succ, ax_viol)


def style_curve_axes(ax_succ, ax_viol) -> None:
    """Labels, limits, step ticks, grid and legends of the two Fig. 5 panels (one definition)."""
    from matplotlib.ticker import FuncFormatter

    ax_succ.set_ylabel("eval success rate (goal (0, 8))")
    ax_succ.set_ylim(-0.05, 1.05)
    ax_viol.set_ylabel("safety violations / eval episode")
    for ax in (ax_succ, ax_viol):
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1000:g}k"))
        ax.set_xlabel("environment steps per seed")
        ax.grid(alpha=0.3)
        ax.legend()


def training_curves(history: list[dict], path: str, title: str = "") -> str:
    """Write a two-panel PNG of eval success and violations vs steps; returns the path."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    plot_curves(a1, a2, {title or "agent": curve_arrays(history)})
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
