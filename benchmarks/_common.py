"""Shared benchmark helpers: device name, versions, timing, docs/design.md#benchmarks result files and tables.

Result file format (read by outside tooling, keep the keys):
`{"device": str, "versions": {...}, "rows": [{"name", "batch", "value", "unit"}, ...],
"ratios": {name: value}}`, written to benchmarks/results/<name>.json.
"""

from __future__ import annotations

import importlib.metadata
import json
import platform
import statistics
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import jax

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def device_name() -> str:
    """The accelerator's name (e.g. "NVIDIA H100 80GB HBM3"), or "cpu" on CPU."""
    dev = jax.devices()[0]
    if dev.platform == "cpu":
        return "cpu"
    return str(getattr(dev, "device_kind", dev.platform))


def versions(extra: Iterable[str] = ()) -> dict[str, str]:
    """Versions of python, jax, jaxlib, numpy, flax (and any `extra` distributions)."""
    out = {"python": platform.python_version()}
    for dist in ("jax", "jaxlib", "numpy", "flax", *extra):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def time_fn(fn: Callable[..., Any], *args: Any, repeats: int = 5, warmup: int = 1) -> float:
    """Median wall-clock seconds of `fn(*args)` (outputs blocked on), after `warmup` calls."""
    if repeats < 1:
        raise ValueError(f"time_fn: repeats must be >= 1, got {repeats}")
    for _ in range(warmup):
        jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def chunk_config(
    preset_name: str, agent: str, seeds: int, envs: int, backend: str | None, chunk_steps: int
):
    """The ``TrainConfig`` whose steady chunks the training benchmarks time: ``preset_name`` for
    ``agent`` with ``seeds`` vmapped seeds of ``envs`` envs each on ``backend`` (None: the
    preset's), ``chunk_steps`` env steps per seed per chunk, a budget of 100 chunks."""
    import dataclasses

    from ebt_jax.train import preset

    cfg = preset(preset_name, agent, num_seeds=seeds, num_envs=envs)
    env = dataclasses.replace(cfg.env, backend=backend or cfg.env.backend)
    return dataclasses.replace(
        cfg, env=env, eval_every_steps=chunk_steps, total_steps=chunk_steps * 100
    )


class JointChunk:
    """The joint program of several runs (``ebt_jax.train.joint``, as ``ebt-jax sweep
    --one-program`` compiles it) behind a ``Trainer``'s members the benchmarks use: ``cfg`` (the
    first run's), ``runs``, ``init_state()`` and ``_run_chunk(state, chunk)`` (with ``lower``)."""

    def __init__(self, cfgs):
        import tempfile

        from ebt_jax.train import HostConfig
        from ebt_jax.train.joint import JointTrainer

        # nothing is fitted: the host options only satisfy the per-run trainers
        host = HostConfig(out_dir=tempfile.mkdtemp(prefix="bench_joint_"), checkpoint=False)
        self.joint = JointTrainer([(c, host) for c in cfgs], log=lambda s: None)
        self.cfg, self.runs = cfgs[0], len(cfgs)
        self._run_chunk = _BoundChunk(self.joint._run_chunk, self.joint.values)

    def init_state(self):
        return self.joint._joint_state([t.init_state() for t in self.joint.trainers])


class _BoundChunk:
    """A jitted ``run_chunk(values, state, chunk)`` with its run values bound (still lowerable)."""

    def __init__(self, fn, values):
        self.fn, self.values = fn, values

    def __call__(self, state, chunk):
        return self.fn(self.values, state, chunk)

    def lower(self, state, chunk):
        return _Bound(self.fn.lower(self.values, state, chunk), self.values)


class _Bound:
    """A lowered or compiled stage of a :class:`_BoundChunk`: ``compile()`` and calls keep the
    values bound; ``as_text()`` and the rest are the stage's own."""

    def __init__(self, stage, values):
        self.stage, self.values = stage, values

    def compile(self):
        return _Bound(self.stage.compile(), self.values)

    def __call__(self, state, chunk):
        return self.stage(self.values, state, chunk)

    def __getattr__(self, name):
        return getattr(self.stage, name)


def chunk_trainer(
    preset_name: str,
    agents: Iterable[str],
    seeds: int,
    envs: int,
    backend: str | None,
    chunk_steps: int,
):
    """The program whose steady chunks the training benchmarks time (:func:`chunk_config` per
    agent): one agent's ``Trainer``, or several agents' runs as one program (:class:`JointChunk`).
    Either has ``cfg``, ``init_state()`` and ``_run_chunk``; ``runs`` counts the runs."""
    from ebt_jax.train import Trainer

    cfgs = [chunk_config(preset_name, a, seeds, envs, backend, chunk_steps) for a in agents]
    if not cfgs:
        raise ValueError("chunk_trainer: no agent given")
    if len(cfgs) > 1:
        return JointChunk(cfgs)
    trainer = Trainer(cfgs[0], log=lambda s: None)
    trainer.runs = 1
    return trainer


def time_steady_chunk(trainer, repeats: int = 1) -> tuple[float, float]:
    """(seconds of one steady-state training chunk, seconds of the first call incl. compile).

    The chunks lie just past ``planner_start_step`` (every manager update plans) and do not cross
    an adjacency retraining boundary; ``trainer`` is an ``ebt_jax.train.Trainer``. With
    ``repeats`` > 1 the next ``repeats`` chunks are timed one after another and the fastest
    counts (a shared or throttled CPU only ever slows a chunk down).
    """
    cfg = trainer.cfg
    chunk = cfg.agent.planner_start_step // cfg.eval_every_steps + 1
    first_step = (chunk + 1) * cfg.eval_every_steps
    last_step = (chunk + 1 + repeats) * cfg.eval_every_steps
    every = cfg.agent.adj_every_steps
    if repeats < 1 or first_step // every != (last_step - 1) // every:
        raise ValueError(
            f"{repeats} timed chunks from env step {first_step} would cross an adjacency "
            f"retraining (every {every} steps): use fewer"
        )
    t0 = time.perf_counter()
    state, _ = trainer._run_chunk(trainer.init_state(), jax.numpy.int32(chunk))
    jax.block_until_ready(state)
    first = time.perf_counter() - t0
    times = []
    for i in range(1, repeats + 1):
        t0 = time.perf_counter()
        state, _ = trainer._run_chunk(state, jax.numpy.int32(chunk + i))
        jax.block_until_ready(state)
        times.append(time.perf_counter() - t0)
    return min(times), first


def row(name: str, batch: int, value: float, unit: str) -> dict[str, Any]:
    """One result row."""
    return {"name": name, "batch": int(batch), "value": float(value), "unit": unit}


def print_table(
    rows: Iterable[Mapping[str, Any]], ratios: Mapping[str, float] | None = None
) -> str:
    """Print rows (and ratios) as an aligned table; returns the text."""
    rows = list(rows)
    header = ("name", "batch", "value", "unit")
    cells = [header] + [
        (str(r["name"]), str(r["batch"]), f"{r['value']:.6g}", str(r["unit"])) for r in rows
    ]
    widths = [max(len(c[k]) for c in cells) for k in range(4)]
    lines = ["  ".join(c[k].ljust(widths[k]) for k in range(4)).rstrip() for c in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    for name, value in (ratios or {}).items():
        lines.append(f"ratio {name} = {value:.4g}")
    text = "\n".join(lines)
    print(text)
    return text


def write_results(
    name: str,
    rows: Iterable[Mapping[str, Any]],
    ratios: Mapping[str, float] | None = None,
    *,
    extra_versions: Iterable[str] = (),
    results_dir: str | Path | None = None,
    print_it: bool = True,
    extra: Mapping[str, Any] | None = None,
    device: str | None = None,
    versions_of_run: Mapping[str, str] | None = None,
) -> Path:
    """Write benchmarks/results/<name>.json in the docs/design.md#benchmarks format (and print
    the table); ``extra``: further top-level keys (a benchmark's detailed report); ``device``,
    ``versions_of_run``: those of the measurement, when the rows are computed from earlier
    results (default: this machine's)."""
    rows = [row(r["name"], r["batch"], r["value"], r["unit"]) for r in rows]
    ratios = {k: float(v) for k, v in (ratios or {}).items()}
    out_dir = Path(results_dir) if results_dir is not None else RESULTS_DIR
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name}.json"
    payload = {
        "device": device if device is not None else device_name(),
        "versions": dict(versions_of_run)
        if versions_of_run is not None
        else versions(extra_versions),
        "rows": rows,
        "ratios": ratios,
        **dict(extra or {}),
    }
    path.write_text(json.dumps(payload, indent=2) + "\n")
    if print_it:
        print_table(rows, ratios)
        print(f"wrote {path}")
    return path
