"""Smoke test of benchmarks/env_sps.py: rows, ratios and the docs/design.md#benchmarks JSON layout."""

import json

from benchmarks import env_sps


def test_env_sps_writes_spec_json(tmp_path):
    out = env_sps.main(
        ["--backends", "kinematic", "--batches", "1,8", "--steps", "5", "--c-steps", "200",
         "--repeats", "1", "--results-dir", str(tmp_path)]
    )  # fmt: skip
    data = json.loads((tmp_path / "env_sps.json").read_text())
    assert set(data) == {"device", "versions", "rows", "ratios"}
    assert data["versions"]["mujoco"] == "3.17.0"
    names = [(r["name"], r["batch"]) for r in data["rows"]]
    assert names == [("kinematic", 1), ("kinematic", 8), ("mujoco_c", 1)]
    assert all(r["value"] > 0 and r["unit"] == "env_steps/s" for r in data["rows"])
    best = max(r["value"] for r in data["rows"] if r["name"] == "kinematic")
    c = data["rows"][-1]["value"]
    assert abs(data["ratios"]["kinematic_vs_mujoco_c"] - best / c) < 1e-6 * best / c
    assert out["ratios"] == data["ratios"]
