"""Behaviour pin: tiny-preset runs reproduce the recorded metrics (CPU).

Float tolerance, not bit identity: XLA's CPU code differs between CPU models (an AMD EPYC
machine reproduced the file recorded elsewhere to a worst relative difference of 3e-5, in
``rnd/loss``, and 1e-6 or less everywhere else); a behaviour change moves the metrics by far
more. Bit identity on one device is what the resume tests check (``test_train.py``).

``fixture_metrics.json`` holds every per-chunk metric (all seeds) of two runs: the tiny preset
as one 2-seed ``higl`` sweep and one ``higl_safe`` seed, 2 chunks each (the ``higl_safe`` run
in the other form of the performance-only options: its manager's network passes split,
``network_pass_rows=100``, and each online network paired with its target,
``paired_passes=True``, the GPU's choice: neither may change results). Refactors must leave them
unchanged; an intended behaviour change re-records the file (``python -m
tests.train.test_fixture_metrics``) in the same commit and says why.
"""

import json
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
FIXTURE = os.path.join(HERE, "fixture_metrics.json")
# wall-clock seconds are not behaviour
SKIP = ("wall_s",)
# across CPU models (see above); 3x the largest difference measured
RTOL, ATOL = 1e-4, 1e-7


def run_cases(out_dir: str | None = None) -> dict:
    """Run both cases and return ``{case: [per-chunk record without wall_s]}`` (host JSON types)."""
    import dataclasses
    import tempfile

    from ebt_jax.train import HostConfig, Trainer, preset

    out = {}
    # higl_safe runs its manager's network passes (planner pair values, relabelling actions) in
    # passes of at most 100 rows and its networks paired with their targets, higl in one pass
    # and unpaired (this CPU's "auto"): both reproduce the metrics recorded with one, unpaired
    cases = {
        "higl_2seeds": ("higl", 2, dict(network_pass_rows=None, paired_passes=False)),
        "higl_safe_1seed": ("higl_safe", 1, dict(network_pass_rows=100, paired_passes=True)),
    }
    for case, (agent, seeds, options) in cases.items():
        d = out_dir or tempfile.mkdtemp(prefix=f"fixture_{case}_")
        cfg = preset("tiny", agent, num_seeds=seeds)
        perf = dataclasses.replace(cfg.agent.perf, **options)
        cfg = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, perf=perf))
        host = HostConfig(out_dir=os.path.join(d, case), checkpoint=False)
        _, history = Trainer(cfg, host, log=lambda s: None).fit()
        out[case] = [{n: v for n, v in h.items() if n not in SKIP} for h in history]
    return out


def _same(want, got, where: str) -> None:
    if isinstance(want, dict):
        assert sorted(want) == sorted(got), f"{where}: metric names differ"
        for n in want:
            _same(want[n], got[n], f"{where}/{n}")
    elif isinstance(want, list) and want and isinstance(want[0], dict):
        assert len(want) == len(got), f"{where}: number of chunks differs"
        for i, (w, g) in enumerate(zip(want, got, strict=True)):
            _same(w, g, f"{where}[{i}]")
    else:
        w = np.asarray(want, np.float64)
        g = np.asarray(got, np.float64)
        np.testing.assert_allclose(g, w, rtol=RTOL, atol=ATOL, err_msg=where)


def test_tiny_runs_reproduce_recorded_metrics(tmp_path):
    with open(FIXTURE) as f:
        want = json.load(f)
    got = json.loads(json.dumps(run_cases(str(tmp_path))))
    _same(want, got, "metrics")


if __name__ == "__main__":
    with open(FIXTURE, "w") as f:
        json.dump(run_cases(), f, indent=1, sort_keys=True)
    print(f"wrote {FIXTURE}")
