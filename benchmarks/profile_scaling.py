"""How each part of a training chunk grows with the seeds vmapped, from two ``profile_chunk`` runs.

Reads two results of ``benchmarks.profile_chunk`` (the same device, preset, agent, backend and
chunk length; different seed counts) and compares them part by part: the kernel seconds per
chunk at each seed count, and their ratio against the seeds' ratio. A part whose time grows
about as the seeds do is bound by its own work (more seeds, more of it: only less work per seed
helps); a part whose time stays flat is bound by its kernels' launches (more seeds come free).
This is what decides how close the N-seed chunk can come to the 1-seed chunk's time.

    python -m benchmarks.profile_scaling A.json B.json --name profile_scaling_8_24 \\
        --results-dir benchmarks/results/h200_2026-12-24

Writes ``<results-dir>/<name>.json`` (docs/design.md#benchmarks format) with the device and
versions of the profiles (not of the machine running this). Rows per part: ``<tag>/<part>/kernel_s`` at both
seed counts (``batch`` is the seeds); ratios ``<part>_growth`` (kernel time ratio / seeds
ratio: 1 grows as the seeds, 0 flat), ``kernel_s_ratio`` and ``wall_s_ratio`` of the chunk, and
``seeds_ratio``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys

import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks._common import row, write_results  # noqa: E402

# What two profiles must share to be compared.
MUST_AGREE = ("preset", "agent", "backend", "env_steps_per_seed")


@dataclasses.dataclass(frozen=True)
class ScalingConfig:
    """Compare two profile_chunk results of different seed counts, part by part."""

    # the two profile_chunk JSON files (either order)
    profiles: tyro.conf.Positional[tuple[str, str]]
    # the result's name: <results_dir>/<name>.json
    name: str = "profile_scaling"
    # where the result is written (default: benchmarks/results)
    results_dir: str | None = None


def read_profile(path: str) -> dict:
    """A profile_chunk result (its JSON); ValueError if it is not one."""
    with open(path) as f:
        doc = json.load(f)
    if "parts" not in doc.get("profile", {}):
        raise ValueError(f"{path} is not a benchmarks.profile_chunk result (no profile.parts)")
    return doc


def growth(small: dict, large: dict) -> dict:
    """Per part ``{kernel_s: (small, large), growth}`` and the chunk's ratios; growth is
    (kernel ratio - 1) / (seeds ratio - 1): 1 grows as the seeds, 0 flat."""
    seeds = large["seeds"] / small["seeds"]
    parts = {}
    for part in small["parts"]:
        a, b = small["parts"][part]["kernel_s"], large["parts"][part]["kernel_s"]
        parts[part] = {"kernel_s": (a, b), "growth": (b / a - 1) / (seeds - 1) if a > 0 else None}
    return {
        "parts": parts,
        "seeds_ratio": seeds,
        "kernel_s_ratio": large["kernel_s"] / small["kernel_s"],
        "wall_s_ratio": large["wall_s"] / small["wall_s"],
    }


def main(argv=None) -> dict:
    cfg = tyro.cli(ScalingConfig, args=argv, description=__doc__)
    doc_a, doc_b = (read_profile(p) for p in cfg.profiles)
    for key in ("device", "versions"):
        if doc_a[key] != doc_b[key]:
            raise ValueError(f"the profiles differ in {key}: {doc_a[key]!r} and {doc_b[key]!r}")
    a, b = doc_a["profile"], doc_b["profile"]
    for key in MUST_AGREE:
        if a.get(key) != b.get(key):
            raise ValueError(f"the profiles differ in {key}: {a.get(key)!r} and {b.get(key)!r}")
    if a["seeds"] == b["seeds"]:
        raise ValueError(f"both profiles have {a['seeds']} seeds: nothing grows")
    small, large = sorted((a, b), key=lambda p: p["seeds"])
    out = growth(small, large)
    tag = f"profile_scaling/{small['agent']}_{small['backend']}"
    rows, ratios = [], {}
    for part, v in out["parts"].items():
        for seeds, kernel_s in zip((small["seeds"], large["seeds"]), v["kernel_s"], strict=True):
            rows.append(row(f"{tag}/{part}/kernel_s", seeds, kernel_s, "s of kernels per chunk"))
        if v["growth"] is not None:
            ratios[f"{part}_growth"] = v["growth"]
    for key in ("kernel_s", "wall_s"):
        for p in (small, large):
            rows.append(row(f"{tag}/{key}", p["seeds"], p[key], "s per chunk"))
        ratios[f"{key}_ratio"] = out[f"{key}_ratio"]
    ratios["seeds_ratio"] = out["seeds_ratio"]
    write_results(cfg.name, rows, ratios, results_dir=cfg.results_dir, device=doc_a["device"],
                  versions_of_run=doc_a["versions"], extra={"profiles": list(cfg.profiles)})  # fmt: skip
    return out


if __name__ == "__main__":
    main()
