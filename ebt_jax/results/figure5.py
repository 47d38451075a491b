"""Fig. 5 of the paper: eval success and violations vs training steps, mean ± std over seeds.

Numpy, and matplotlib to draw. The JSON entry of an agent (docs/design.md#results keys ``steps``,
``success_mean``, ``success_std``, ``violations_mean``, ``violations_std``) holds the *raw*
statistics over seeds (std with ``ddof=0``) of the per-seed curves, which are stored beside them
(``success_seeds`` / ``violations_seeds``, ``[C][S]``) so every number can be recomputed.

Smoothing, as the paper's "equal smoothing to all of the curves": only the picture is smoothed,
every drawn curve (each agent's mean and its std band, both panels) by the same trailing moving
average over ``window`` evaluation points (:func:`smooth`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

# The per-seed curves of a training history: one definition, shared with `ebt-jax train`'s plot.
from ebt_jax.plots import curve_arrays, style_curve_axes

__all__ = ["SMOOTHING_WINDOW", "curve_arrays", "draw", "entry", "plot", "smooth"]

# Default smoothing window (evaluation points) for every curve of the figure.
SMOOTHING_WINDOW = 5


def entry(curves: Mapping[str, np.ndarray], **info) -> dict:
    """One agent's JSON entry: docs/design.md#results keys, per-seed curves and ``info`` (labels)."""
    return {
        "steps": np.asarray(curves["steps"]).tolist(),
        "success_mean": curves["success"].mean(1).tolist(),
        "success_std": curves["success"].std(1).tolist(),
        "violations_mean": curves["violations"].mean(1).tolist(),
        "violations_std": curves["violations"].std(1).tolist(),
        "success_seeds": curves["success"].tolist(),
        "violations_seeds": curves["violations"].tolist(),
        **_train_violations(curves),
        **info,
    }


def _train_violations(curves: Mapping[str, np.ndarray]) -> dict:
    """Mean and std over seeds of the violations per training episode, per chunk (when the
    history recorded them): the exploration's safety, beside the evaluation's."""
    if "train_violations" not in curves:
        return {}
    v = curves["train_violations"]
    return {"train_violations_mean": v.mean(1).tolist(), "train_violations_std": v.std(1).tolist()}


def smooth(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average ``y[i] = mean(x[max(0, i - window + 1) : i + 1])`` of a ``[C]`` curve."""
    if window < 1:
        raise ValueError(f"smoothing window must be >= 1, got {window}")
    x = np.asarray(x, np.float64)
    c = np.concatenate([[0.0], np.cumsum(x)])
    i = np.arange(1, x.size + 1)
    lo = np.maximum(0, i - window)
    return (c[i] - c[lo]) / (i - lo)


def plot(
    result: Mapping,
    path: str,
    window: int = SMOOTHING_WINDOW,
    max_violations: float | None = None,
    labels: Mapping[str, str] | None = None,
) -> str:
    """Write :func:`draw`'s figure as a PNG; returns the path."""
    fig = draw(result, window, max_violations, labels)
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def draw(
    result: Mapping,
    window: int = SMOOTHING_WINDOW,
    max_violations: float | None = None,
    labels: Mapping[str, str] | None = None,
):
    """Two-panel matplotlib figure from a figure5 JSON dict: success and violations, smoothed mean ± std.

    ``max_violations``: where to draw the dashed red line on the violations panel, the most
    violations an evaluation episode can have (its length: 500 in the paper). Default: the
    ``episode_length`` recorded in the entries (those that record it must agree). ``labels``:
    the legend's name of each agent (default: the agent's key).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    agents = result["agents"]
    if max_violations is None:
        lengths = {v["episode_length"] for v in agents.values() if "episode_length" in v}
        if len(lengths) != 1:
            raise ValueError(
                f"entries record episode lengths {sorted(lengths)}: pass max_violations"
            )
        max_violations = float(lengths.pop())
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    for name, e in agents.items():
        steps = np.asarray(e["steps"])
        for ax, key in ((a1, "success"), (a2, "violations")):
            mean = smooth(np.asarray(e[f"{key}_mean"]), window)
            std = smooth(np.asarray(e[f"{key}_std"]), window)
            (line,) = ax.plot(steps, mean, label=(labels or {}).get(name, name))
            ax.fill_between(steps, mean - std, mean + std, color=line.get_color(), alpha=0.2)
    a2.axhline(
        max_violations, color="red", linestyle="--", label=f"max per episode ({max_violations:g})"
    )
    style_curve_axes(a1, a2)
    fig.suptitle(
        f"Fig. 5: evaluation over training (mean ± std over seeds, moving average of {window} "
        "evaluations on every curve)"
    )
    fig.tight_layout()
    return fig
