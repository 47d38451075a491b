"""benchmarks/bt_tick.py at a tiny size: the timed rows, and `--ops`' compiled operation counts."""

from __future__ import annotations

import functools
import json

import jax
import jax.numpy as jnp
import pytest

from benchmarks import bt_tick


def test_bt_tick_ops_rows_and_ratios(tmp_path):
    argv = ["--batches", "1,4", "--ticks", "3", "--repeats", "1", "--ops"]
    out = bt_tick.main([*argv, "--results-dir", str(tmp_path)])
    data = json.loads((tmp_path / "bt_tick.json").read_text())
    assert data["rows"] == out["rows"]
    values = {(r["name"], r["batch"]): r["value"] for r in data["rows"]}
    for batch in (1, 4):
        for name in ("tree", "lax", "tree_packed"):
            assert values[(name, batch)] > 0
            # every kernel of a tick is at least one op; each fusion holds at least one op
            assert values[(f"ops/{name}", batch)] >= 1
            assert values[(f"fused/{name}", batch)] >= 1
    assert set(data["ratios"]) == {
        "tree_vs_lax",
        "tree_packed_vs_lax",
        "tree_vs_lax_ops",
        "tree_vs_lax_fused",
    }
    ops = values[("ops/tree", 4)] / values[("ops/lax", 4)]
    assert abs(data["ratios"]["tree_vs_lax_ops"] - ops) < 1e-12


def test_compiled_ops_counts_a_scan_per_tick():
    def run(x, ticks):
        return jax.lax.scan(lambda c, _: (jnp.sin(c) * 2.0 + 1.0, None), x, None, length=ticks)[0]

    x = jnp.ones((8,))
    small = functools.partial(jax.jit(functools.partial(run, ticks=5)), x)
    large = functools.partial(jax.jit(functools.partial(run, ticks=50)), x)
    ops_small, fused_small = bt_tick.compiled_ops(small, 5)
    ops_large, fused_large = bt_tick.compiled_ops(large, 50)
    # the body's ops are counted once per tick: per tick, the counts do not grow with the ticks
    assert 1 <= ops_large <= ops_small
    assert fused_large == fused_small >= 3  # sin, multiply, add fused into the loop body


def test_bt_tick_profile_rows_come_from_a_trace_of_each_program(tmp_path):
    """`--profile` traces each program at the largest batch only: per tick, kernels and kernel
    time from the trace (XLA's host thunks on CPU), a busy fraction in (0, 1], and the ratio
    from the rows; `--dump-dir` writes each program's HLO and its kernels, which add up to the
    rows."""
    dump = tmp_path / "dump"
    argv = ["--batches", "1,4", "--ticks", "3", "--repeats", "1", "--profile"]
    out = bt_tick.main([*argv, "--results-dir", str(tmp_path), "--dump-dir", str(dump)])
    values = {(r["name"], r["batch"]): r["value"] for r in out["rows"]}
    for name in ("tree", "lax", "tree_packed"):
        assert "HloModule" in (dump / f"bt_tick_{name}.hlo.txt").read_text()
        table = json.loads((dump / f"bt_tick_{name}_kernels.json").read_text())
        assert table["batch"] == 4 and table["ticks"] == 3
        kernels = table["kernels"]
        times = [k["us_per_tick"] for k in kernels]
        assert times == sorted(times, reverse=True) and all(k["fused_ops"] >= 1 for k in kernels)
        assert sum(times) == pytest.approx(values[(f"profile/kernel_us/{name}", 4)])
        launches = sum(k["launches_per_tick"] for k in kernels)
        assert launches == pytest.approx(values[(f"profile/kernels/{name}", 4)])
        assert (f"profile/kernels/{name}", 1) not in values
        assert values[(f"profile/kernels/{name}", 4)] >= 1
        kernel_us = values[(f"profile/kernel_us/{name}", 4)]
        assert 0 < kernel_us
        assert 0 < values[(f"profile/busy_fraction/{name}", 4)] <= 1
        # the kernels' union fits in the traced run's wall-clock
        busy = values[(f"profile/busy_fraction/{name}", 4)] * values[(f"profile/wall_us/{name}", 4)]
        assert busy <= kernel_us * (1 + 1e-9)
    for name in ("tree", "tree_packed"):
        ratio = values[(f"profile/kernel_us/{name}", 4)] / values[("profile/kernel_us/lax", 4)]
        assert abs(out["ratios"][f"{name}_vs_lax_kernel_us"] - ratio) < 1e-12


def test_dump_dir_needs_a_compiled_program(tmp_path):
    with pytest.raises(ValueError, match="--dump-dir writes the programs --ops or --profile"):
        bt_tick.main(
            ["--batches", "4", "--dump-dir", str(tmp_path), "--results-dir", str(tmp_path)]
        )
