"""benchmarks/ebt.py's execution workloads: the trained one is Table I's execution of the run
(its goals, episode keys, landmark draws and episodes per goal); `--components` is refused in
one line when it cannot run."""

from __future__ import annotations

import json
import os
import sys

import jax
import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from benchmarks import ebt as bench  # noqa: E402
from ebt_jax.agents import ebt  # noqa: E402
from ebt_jax.results.experiments import Table1Config  # noqa: E402
from ebt_jax.runs import load_source  # noqa: E402


def test_components_default_to_the_shipped_ebt_row_and_the_fresh_stress_test():
    assert bench.parse_components(bench.EbtBenchConfig.components, 2500) == (
        "shipped:ebt",
        "fresh",
    )
    assert bench.parse_components("fresh", 12) == ("fresh",)


@pytest.mark.parametrize(
    "components, batch, message",
    [
        ("fresh,fresh", 2500, "each once"),
        ("shipped:ebt,shipped:higl_safe", 2500, "one trained run"),
        ("shipped:ebt,", 2500, "comma-separated"),
        ("shipped:ebt", 12, "multiple of 5"),
    ],
)
def test_bad_components_are_refused(components, batch, message):
    with pytest.raises(ValueError, match=message):
        bench.parse_components(components, batch)


def test_a_run_the_tree_cannot_execute_is_refused():
    with pytest.raises(ValueError, match="the Fig. 3 tree executes"):
        bench.trained_workload("shipped:higl", "kinematic", 10, 20)


def test_trained_workload_is_table1s_execution_of_the_run():
    work = bench.trained_workload("shipped:ebt", "kinematic", 10, 20)
    run = load_source("shipped:ebt", "kinematic")
    goals = np.asarray(Table1Config.goals, np.float32)
    episode_keys, landmark_keys = ebt.execution_keys(Table1Config.eval_seed, 1)
    assert work.episodes == 2 and len(work.batches) == len(goals)
    expected = ebt.seed_components(run.trainer, run.state, 0, landmark_keys[0])
    for (comp, goal, key), g in zip(work.batches, goals, strict=True):
        np.testing.assert_array_equal(goal, g)
        np.testing.assert_array_equal(key, episode_keys[0])
        np.testing.assert_array_equal(comp.landmark_obs, expected.landmark_obs)
    # the policy executor over the workload's batches gives Table I's report of the run
    report = ebt.evaluate_policy(run.trainer, run.state, goals, 2, Table1Config.eval_seed)
    for i, (comp, goal, key) in enumerate(work.batches):
        stats = jax.device_get(ebt.run("policy", comp, work.env, goal, key, work.episodes).stats)
        for name in ("success", "steps", "violations"):
            np.testing.assert_array_equal(stats[name], report[name][i, 0], err_msg=name)


def test_profile_dir_writes_each_executors_kernels(tmp_path):
    """`--profile-dir`: each executor traced once on the workload, its kernels per env-step slot
    slowest first (adding up to its summary), named by the JAX operations they came from, and its
    HLO beside them; the timed rows are still written."""
    prof = tmp_path / "profile"
    argv = ["--sections", "execution", "--batch", "8", "--components", "fresh", "--backends",
            "kinematic", "--episode-length", "6", "--hidden", "8,8", "--repeats", "1",
            "--results-dir", str(tmp_path), "--profile-dir", str(prof)]  # fmt: skip
    ratios = bench.main(argv)
    assert ratios["tree_vs_policy_execution_fresh_kinematic"] > 0
    for executor in ebt.EXECUTORS:
        data = json.loads((prof / f"ebt_fresh_kinematic_{executor}_kernels.json").read_text())
        assert data["slots"] == 6 and data["episodes"] == 8
        times = [k["us_per_slot"] for k in data["kernels"]]
        assert times == sorted(times, reverse=True)
        assert sum(times) == pytest.approx(data["summary"]["kernel_us"])
        # kernels are named by the JAX operation they came from in the jitted executor (the
        # networks' matmuls among them), or by the argument a copy reads; copies XLA adds have
        # no source. Which kernel is slowest at this size is timing, not asserted.
        ops = [k["source"] for k in data["kernels"] if k["source"].startswith("jit(")]
        assert any(s.endswith("dot_general") for s in ops), ops[:5]
        assert "HloModule" in (prof / f"ebt_fresh_kinematic_{executor}.hlo.txt").read_text()


def test_profile_dir_needs_the_execution_section(tmp_path):
    with pytest.raises(ValueError, match="--profile-dir traces the execution section"):
        bench.main(["--sections", "training", "--profile-dir", str(tmp_path)])
