"""Smoke test of benchmarks/learners.py at a tiny size: rows, ratios and the docs/design.md#benchmarks JSON."""

from __future__ import annotations

import json
import math

from benchmarks import learners


def test_learners_benchmark_writes_spec_json(tmp_path):
    argv = ["--updates", "2", "--seeds", "1", "2", "--repeats", "1", "--no-planner"]
    out = learners.main([*argv, "--results-dir", str(tmp_path)])
    data = json.loads((tmp_path / "learners.json").read_text())
    assert data["rows"] == out["rows"] and data["device"] and data["versions"]["jax"]
    names = {(r["name"], r["batch"]) for r in data["rows"]}
    for prefix in ("td3", "td3_paired"):
        for seeds in (1, 2):
            assert (f"{prefix}_updates_per_s", seeds) in names
            assert (f"{prefix}_us_per_update", seeds) in names
    assert all(r["value"] > 0 and math.isfinite(r["value"]) for r in data["rows"])
    assert set(data["ratios"]) == {"td3_vmap_speedup", "td3_paired_vs_separate"}
    assert all(v > 0 for v in data["ratios"].values())
