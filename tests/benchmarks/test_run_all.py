"""benchmarks/run_all.py at a tiny size: every part runs in one process and writes a well-formed
docs/design.md#benchmarks file `<device>.json` with the names issues read (no timing asserts)."""

from __future__ import annotations

import json
import math
import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from benchmarks import run_all  # noqa: E402

TINY = [
    "--repeats", "1", "--env-batches", "2", "--env-backends", "kinematic", "--env-steps", "3",
    "--c-steps", "20", "--tick-batches", "4", "--ticks", "3", "--goals", "2",
    "--episodes-per-goal", "2", "--episode-length", "10", "--env-only-steps", "3", "--hidden", "8,8",
    "--ref-goals", "2", "--ref-episodes", "1", "--train-preset", "tiny",
    "--train-backend", "kinematic", "--train-seeds", "4", "--train-ops-preset", "tiny",
    "--train-ops-backends", "kinematic", "--train-ops-seeds", "1",
]  # fmt: skip


def test_tiny_run_writes_well_formed_json(tmp_path):
    out = run_all.main([*TINY, "--results-dir", str(tmp_path)])
    path = tmp_path / f"{run_all.result_name(out_device())}.json"
    assert out["path"] == str(path)
    data = json.loads(path.read_text())
    assert set(data) == {"device", "versions", "rows", "ratios"}
    assert isinstance(data["device"], str) and data["versions"]["py_trees"] != "not installed"
    for r in data["rows"]:
        assert set(r) == {"name", "batch", "value", "unit"}
        assert isinstance(r["batch"], int) and math.isfinite(r["value"]) and r["unit"]
    names = {r["name"] for r in data["rows"]}
    for name in (
        "table1_agent_steps_per_s",
        "table1_agent_steps_per_s/kinematic",
        "train_paper_4seeds_seconds",
        "reference_agent_steps_per_s",
        "env/kinematic",
        "env/mujoco_c",
        "bt_tick/tree",
        "bt_tick/tree_packed",
        "train_ops/kinematic",
        "reference_agree/success",
    ):
        assert name in names, name
    assert set(data["ratios"]) == {
        "tree_vs_lax",
        "tree_packed_vs_lax",
        "table1_vs_reference",
        "table1_vs_reference_matmul_bound",
        "table1_vs_reference_env_bound",
        "table1_vs_env_only",
    }
    by = {r["name"]: r["value"] for r in data["rows"]}
    # ratios come from rows of the same run
    assert data["ratios"]["table1_vs_reference"] == pytest.approx(
        by["table1_agent_steps_per_s"] / by["reference_agent_steps_per_s"]
    )
    assert data["ratios"]["table1_vs_reference_env_bound"] == pytest.approx(
        by["table1/mjx/env_only_steps_per_s"] / by["reference_agent_steps_per_s"]
    )
    assert data["ratios"]["table1_vs_env_only"] == pytest.approx(
        by["table1_agent_steps_per_s"] / by["table1/mjx/env_only_steps_per_s"]
    )
    # both sides did the same episodes: untrained networks never succeed, every step is run
    assert by["reference_agree/success"] == 1.0 and by["reference_agree/steps"] == 1.0
    assert by["table1/mjx/seconds"] > 0 and by["reference/episodes"] == 2


def out_device() -> str:
    from benchmarks._common import device_name

    return device_name()


def test_bad_flags_fail_before_anything_runs(tmp_path):
    with pytest.raises(SystemExit):
        run_all.main(["--skip", "nope"])
    with pytest.raises(SystemExit):
        run_all.main(["--skip", "table1"])  # the reference needs the MJX Table I run
    with pytest.raises(SystemExit):
        run_all.main(["--goals", "6"])
    assert not any(tmp_path.iterdir())
    assert run_all.result_name("NVIDIA H100 80GB HBM3") == "NVIDIA_H100_80GB_HBM3"
    assert run_all.result_name("cpu") == "cpu"
