"""benchmarks/train_sps.py at the tiny preset: a well-formed docs/design.md#benchmarks file named by --name, rows
named by agent, preset and the preset's backend (no timing asserts)."""

from __future__ import annotations

import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from benchmarks import train_sps  # noqa: E402


def test_train_sps_on_a_preset_writes_its_rows(tmp_path):
    # the tiny preset's own sizes (2 seeds, 2 envs, 200-step chunks): the chunk the Table I,
    # explain and migrate tests' higl_safe trainings compile (the session's compilation cache)
    train_sps.main(
        ["--preset", "tiny", "--agent", "higl_safe", "--seeds", "2", "--envs", "2",
         "--chunk-steps", "200", "--name", "sps_tiny", "--results-dir", str(tmp_path)]
    )  # fmt: skip
    with open(tmp_path / "sps_tiny.json") as f:
        out = json.load(f)
    assert out["device"] and set(out) >= {"device", "versions", "rows"}
    names = {r["name"] for r in out["rows"]}
    # the tiny preset trains on the kinematic twin: its backend names the rows
    tag = "train_higl_safe_tiny_kinematic/envs2"
    assert names == {f"{tag}/{k}" for k in ("env_steps_per_s", "updates_per_s", "chunk_seconds", "first_call_seconds")}  # fmt: skip
    for r in out["rows"]:
        assert r["batch"] == 2 and r["value"] > 0


def test_timed_chunks_may_not_cross_an_adjacency_retraining():
    # tiny: planner from step 200, 200-step chunks, retraining every 400 steps: the timed chunk
    # (steps 600-800, after the first chunk 400-600) is the only one before the retraining at 800
    import pytest

    from benchmarks._common import time_steady_chunk
    from ebt_jax.train import Trainer, preset

    trainer = Trainer(preset("tiny", "higl"), log=lambda s: None)
    for repeats in (0, 2):
        with pytest.raises(ValueError, match="adjacency retraining|fewer"):
            time_steady_chunk(trainer, repeats)
