"""benchmarks/profile_scaling.py: two profile_chunk results compared part by part."""

from __future__ import annotations

import json
import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from benchmarks import profile_scaling  # noqa: E402


def profile(seeds: int, work: float, launch: float, device: str = "NVIDIA H200") -> dict:
    """A profile_chunk result whose 'rnd' part grows as the seeds and 'env_actor' stays flat."""
    parts = {"rnd": {"kernel_s": work * seeds}, "env_actor": {"kernel_s": launch}}
    kernel_s = work * seeds + launch
    return {"device": device, "versions": {"jax": "0.0"}, "rows": [], "ratios": {},
            "profile": {"parts": parts, "kernel_s": kernel_s, "wall_s": 1.25 * kernel_s,
                        "seeds": seeds, "preset": "paper", "agent": "higl", "backend": "mjx",
                        "env_steps_per_seed": 500}}  # fmt: skip


def write(tmp_path, name: str, doc: dict) -> str:
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(doc))
    return str(path)


def test_a_part_that_grows_as_the_seeds_has_growth_one_a_flat_part_zero(tmp_path):
    small = write(tmp_path, "a", profile(8, 0.01, 0.2))
    large = write(tmp_path, "b", profile(24, 0.01, 0.2))
    out = profile_scaling.main([large, small, "--name", "s", "--results-dir", str(tmp_path)])
    assert out["parts"]["rnd"]["growth"] == pytest.approx(1.0)
    assert out["parts"]["env_actor"]["growth"] == pytest.approx(0.0)
    assert out["seeds_ratio"] == 3.0
    assert out["kernel_s_ratio"] == pytest.approx((0.24 + 0.2) / (0.08 + 0.2))
    written = json.loads((tmp_path / "s.json").read_text())
    assert written["device"] == "NVIDIA H200" and written["versions"] == {"jax": "0.0"}
    assert written["ratios"]["rnd_growth"] == pytest.approx(1.0)
    assert {r["batch"] for r in written["rows"]} == {8, 24}


def test_profiles_that_cannot_be_compared_are_refused(tmp_path):
    base = write(tmp_path, "a", profile(8, 0.01, 0.2))
    other_card = write(tmp_path, "b", profile(24, 0.01, 0.2, device="NVIDIA H100 80GB HBM3"))
    same_seeds = write(tmp_path, "c", profile(8, 0.02, 0.2))
    with pytest.raises(ValueError, match="differ in device"):
        profile_scaling.main([base, other_card, "--results-dir", str(tmp_path)])
    with pytest.raises(ValueError, match="both profiles have 8 seeds"):
        profile_scaling.main([base, same_seeds, "--results-dir", str(tmp_path)])
    not_a_profile = write(tmp_path, "d", {"device": "cpu", "rows": []})
    with pytest.raises(ValueError, match="not a benchmarks.profile_chunk result"):
        profile_scaling.main([base, not_a_profile, "--results-dir", str(tmp_path)])
