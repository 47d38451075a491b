"""Injected faults: SIGKILL a tiny training at random moments, resume it, and check that it ends
exactly where an uninterrupted run ends; make a checkpoint write fail and check the error.

    python experiments/faults.py [--trials 24 --during-write 8 --damaged 4] [--out experiments/results/faults.json]

1. A reference run (``Trainer.fit`` in a subprocess, the code path of ``ebt-jax train``)
   trains the tiny preset uninterrupted; its duration sets the kill window.
2. Each trial starts the same run in a fresh directory and kills it with SIGKILL: at a uniformly
   random moment between the control run's start of training and its end (timed from the
   process start; on a loaded machine a trial's start-up can take longer, and such a kill lands
   before the first checkpoint), or (``during_write`` trials) the moment a checkpoint's
   temporary directory appears (an unfinished orbax save), or (``damaged`` trials) a random
   0-1 s after a random checkpoint (the 2nd or later) is finished; the damaged trials then
   truncate the newest finished checkpoint's array files, so the resume must fall back to the
   one before it. Every trial then resumes (``fit(resume=True)``) to the end and its
   metrics JSONL (wall-clock column aside) and final checkpoint (every array, bit for bit) must
   equal the reference's.
3. Failing writes: a run resumed under a file-size limit (RLIMIT_FSIZE: a write past it fails
   as on a full disk) and one whose checkpoint directory is read-only (chmod 0555; as root,
   which ignores permission bits, ``chattr +i``) must stop with one clear line naming the
   checkpoint, and the checkpoint before it must still load and be unchanged.

Writes ``experiments/results/faults.json`` (every trial: its kind, kill moment, what was on disk
at the kill, the resume's log line, and the comparisons).
"""

from __future__ import annotations

import dataclasses
import glob
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@dataclasses.dataclass(frozen=True)
class FaultsConfig:
    """Options of the injected-fault experiment."""

    # kill-and-resume trials in all
    trials: int = 24
    # of them, trials killed while a checkpoint is being written
    during_write: int = 8
    # of the others, trials whose newest checkpoint is truncated after the kill
    damaged: int = 4
    # the training: preset and agent
    preset: str = "tiny"
    agent: str = "higl"
    # env steps per seed of the training (the tiny preset's chunks are 200 steps)
    total_steps: int = 1000
    # seed of the kill moments and of the choices of trials
    seed: int = 0
    # the failing-write checks (RLIMIT_FSIZE and a read-only checkpoint directory)
    failing_writes: bool = True
    # file-size limit of the disk-full check, bytes: above a metrics line, below a checkpoint's
    # array file
    fsize_limit: int = 100_000
    # where run directories go (None: a fresh temporary directory, removed at the end)
    work_dir: str | None = None
    # the result file
    out: str = "experiments/results/faults.json"


@dataclasses.dataclass(frozen=True)
class WorkerConfig:
    """One training process (the experiment starts these; not for use by hand)."""

    # the run directory
    out_dir: str
    preset: str = "tiny"
    agent: str = "higl"
    total_steps: int = 1000
    # continue from the newest intact checkpoint
    resume: bool = False
    # limit the size of any file this process writes (bytes; SIGXFSZ ignored, so the write fails)
    fsize_limit: int | None = None


def worker(cfg: WorkerConfig) -> None:
    """``Trainer.fit`` of the run; a failing checkpoint write exits with status 3 and one line."""
    import resource

    from ebt_jax.checkpoint import CheckpointWriteError
    from ebt_jax.train import HostConfig, Trainer, preset

    tcfg = preset(cfg.preset, cfg.agent, total_steps=cfg.total_steps)
    trainer = Trainer(tcfg, HostConfig(out_dir=cfg.out_dir), log=lambda s: print(s, flush=True))
    if cfg.fsize_limit is not None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        hard = resource.getrlimit(resource.RLIMIT_FSIZE)[1]
        resource.setrlimit(resource.RLIMIT_FSIZE, (cfg.fsize_limit, hard))
    print("training", flush=True)
    try:
        trainer.fit(resume=cfg.resume)
    except CheckpointWriteError as e:
        print(f"write failed: {e}", flush=True)
        raise SystemExit(3) from None
    print("done", flush=True)


# ---- the experiment --------------------------------------------------------------------------


def _env(cache: str) -> dict:
    env = dict(os.environ)
    env.update(
        PYTHONPATH=ROOT + os.pathsep + env.get("PYTHONPATH", ""),
        JAX_PLATFORMS=env.get("JAX_PLATFORMS", "cpu"),
        JAX_COMPILATION_CACHE_DIR=cache,
        # programs that compile in under a second are cached too: every process loads them
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
    )
    return env


def _worker_cmd(cfg: FaultsConfig, out_dir: str, resume: bool, fsize: int | None = None):
    cmd = [sys.executable, os.path.abspath(__file__), "worker", "--out-dir", out_dir,
           "--preset", cfg.preset, "--agent", cfg.agent, "--total-steps", str(cfg.total_steps)]  # fmt: skip
    if resume:
        cmd.append("--resume")
    if fsize is not None:
        cmd += ["--fsize-limit", str(fsize)]
    return cmd


def _run(cmd, env) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1800)


def _timed_run(cmd, env) -> tuple[float, float]:
    """Run ``cmd`` to its end: (seconds until it starts training, seconds in all)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    started = None
    for line in proc.stdout:
        if started is None and line.startswith("training"):
            started = time.perf_counter() - t0
    if proc.wait() != 0 or started is None:
        raise SystemExit(f"faults: {' '.join(cmd)} failed")
    return started, time.perf_counter() - t0


def _tmp_saves(out_dir: str) -> list[str]:
    return glob.glob(os.path.join(out_dir, "checkpoints*", "*.orbax-checkpoint-tmp*"))


def _finished(out_dir: str) -> list[int]:
    d = os.path.join(out_dir, "checkpoints")
    return sorted(int(n) for n in os.listdir(d) if n.isdigit()) if os.path.isdir(d) else []


def _kill_at(cmd, env, kind: str, moment: float, rng: random.Random, chunks: int) -> dict:
    """Start ``cmd`` and SIGKILL it: ``random``: ``moment`` s after its start;
    ``during_write``: as soon as a checkpoint write is in progress (one of its first three,
    chosen at random); ``damaged``: a random 0-1 s after its k-th checkpoint is finished (k
    random in [2, chunks - 1], so that an older one is left to fall back to). Returns what
    happened."""
    out_dir = cmd[cmd.index("--out-dir") + 1]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    t0 = time.perf_counter()
    writes_seen, target = 0, rng.randint(1, 3)
    after_finished, delay = rng.randint(2, max(2, chunks - 1)), rng.uniform(0.0, 1.0)
    seen_tmp: set[str] = set()
    while proc.poll() is None:
        now = time.perf_counter() - t0
        if kind == "random" and now >= moment:
            break
        if kind == "during_write":
            new = set(_tmp_saves(out_dir)) - seen_tmp
            if new:
                seen_tmp |= new
                writes_seen += 1
                if writes_seen >= target:
                    break
        if kind == "damaged" and (_finished(out_dir) or [0])[-1] >= after_finished:
            time.sleep(delay)
            break
        time.sleep(0.001 if kind == "during_write" else 0.01)
    if proc.poll() is not None:
        proc.communicate()
        return {"killed": False}
    proc.send_signal(signal.SIGKILL)
    at = time.perf_counter() - t0
    proc.communicate()
    return {
        "killed": True,
        "kill_at_s": round(at, 3),
        "returncode": proc.returncode,
        "unfinished_saves_at_kill": len(_tmp_saves(out_dir)),
        "finished_checkpoints_at_kill": _finished(out_dir),
    }


def _metric_rows(out_dir: str) -> list[dict]:
    with open(os.path.join(out_dir, "metrics_seed0.jsonl")) as f:
        rows = [json.loads(line) for line in f if line.strip()]
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def _damage_newest(out_dir: str) -> int:
    """Truncate every array file of the newest finished checkpoint to half; returns its step."""
    step = _finished(out_dir)[-1]
    files = glob.glob(os.path.join(out_dir, "checkpoints", str(step), "state", "**", "d", "*"),
                      recursive=True)  # fmt: skip
    for path in files:
        os.truncate(path, os.path.getsize(path) // 2)
    return step


class _Compare:
    """Loads final checkpoints of the run's config (one trainer, nothing compiled: the state's
    structure comes from ``jax.eval_shape``) and compares them array by array."""

    def __init__(self, cfg: FaultsConfig, reference_dir: str):
        from ebt_jax.train import HostConfig, Trainer, preset

        tcfg = preset(cfg.preset, cfg.agent, total_steps=cfg.total_steps)
        self.trainer = Trainer(tcfg, HostConfig(out_dir=reference_dir), log=lambda s: None)
        self.reference = self.load(reference_dir)

    def load(self, out_dir: str):
        import jax
        import numpy as np

        restored = self.trainer.with_host_options(out_dir=out_dir).restore_checkpoint()
        return restored.step, [np.asarray(x) for x in jax.tree.leaves(restored.state)]

    def equal(self, out_dir: str) -> tuple[bool, int]:
        import numpy as np

        step, leaves = self.load(out_dir)
        ref_step, ref = self.reference
        same = step == ref_step and all(
            a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
            for a, b in zip(leaves, ref, strict=True)
        )
        return same, len(leaves)


# root ignores permission bits: its read-only directory is an immutable one (chattr +i)
_READ_ONLY_BY = "chattr +i" if os.geteuid() == 0 else "chmod 0555"


def _read_only(path: str, on: bool) -> None:
    """Make directory ``path`` read-only (no entry can be added or removed), or writable again."""
    if os.geteuid() == 0:
        subprocess.run(["chattr", "+i" if on else "-i", path], check=True)
    else:
        os.chmod(path, 0o555 if on else 0o755)


def _failing_write(
    cfg: FaultsConfig, work: str, env: dict, ref_dir: str, compare: _Compare, kind: str
) -> dict:
    """Resume a copy of the reference cut back to one checkpoint, with writes that fail."""
    import numpy as np

    d = os.path.join(work, f"write_{kind}")
    shutil.copytree(ref_dir, d)
    for step in _finished(d)[1:]:  # keep only the first checkpoint: the resume must write more
        shutil.rmtree(os.path.join(d, "checkpoints", str(step)))
    shutil.rmtree(os.path.join(d, "checkpoints_best"), ignore_errors=True)
    before_step, before = compare.load(d)
    fsize, ck = None, os.path.join(d, "checkpoints")
    if kind == "disk_full":
        fsize = cfg.fsize_limit
    else:
        _read_only(ck, True)
    try:
        proc = _run(_worker_cmd(cfg, d, resume=True, fsize=fsize), env)
    finally:
        if kind == "read_only":
            _read_only(ck, False)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("write failed:")]
    after_step, after = compare.load(d)
    intact = after_step == before_step and all(
        np.array_equal(a, b, equal_nan=True) for a, b in zip(before, after, strict=True)
    )
    ok = proc.returncode == 3 and len(lines) == 1 and "could not write checkpoint" in lines[0]
    return {
        "kind": kind,
        "read_only_by": None if kind != "read_only" else _READ_ONLY_BY,
        "fsize_limit": fsize,
        "returncode": proc.returncode,
        "error_line": lines[0] if lines else proc.stdout[-500:] + proc.stderr[-500:],
        "clear_error": ok,
        "previous_checkpoint": before_step,
        "previous_checkpoint_intact": intact,
        "ok": ok and intact,
    }


def run(cfg: FaultsConfig) -> dict:
    if (
        not 0 <= cfg.during_write <= cfg.trials
        or not 0 <= cfg.damaged <= cfg.trials - cfg.during_write
    ):
        raise SystemExit("faults: need 0 <= during_write <= trials and damaged <= trials - during_write")  # fmt: skip
    rng = random.Random(cfg.seed)
    work = cfg.work_dir or tempfile.mkdtemp(prefix="ebt-jax-faults-")
    os.makedirs(work, exist_ok=True)
    cache = os.path.join(work, "xla_cache")
    env = _env(cache)
    t_start = time.perf_counter()

    ref_dir = os.path.join(work, "reference")
    t0 = time.perf_counter()
    proc = _run(_worker_cmd(cfg, ref_dir, resume=False), env)
    if proc.returncode != 0:
        raise SystemExit(f"faults: the reference run failed:\n{proc.stdout}\n{proc.stderr}")
    first_s = time.perf_counter() - t0
    # a second uninterrupted run: its duration (compiled programs cached) is the kill window,
    # and it must equal the first (the comparison's own control)
    ctrl_dir = os.path.join(work, "control")
    train_from, window = _timed_run(_worker_cmd(cfg, ctrl_dir, resume=False), env)
    ref_rows = _metric_rows(ref_dir)
    compare = _Compare(cfg, ref_dir)
    control_equal = compare.equal(ctrl_dir)[0] and _metric_rows(ctrl_dir) == ref_rows
    print(f"reference: {len(ref_rows)} chunks, {first_s:.0f}s (compiling), {window:.0f}s cached "
          f"(training from {train_from:.0f}s); control run equal: {control_equal}", flush=True)  # fmt: skip

    writes = []
    if cfg.failing_writes:
        for kind in ("disk_full", "read_only"):
            writes.append(_failing_write(cfg, work, env, ref_dir, compare, kind))
            print(f"failing write {kind}: {writes[-1]['error_line']} -> ok={writes[-1]['ok']}",
                  flush=True)  # fmt: skip

    kinds = ["during_write"] * cfg.during_write + ["damaged"] * cfg.damaged
    kinds += ["random"] * (cfg.trials - len(kinds))
    rng.shuffle(kinds)
    trials = []
    for i, kind in enumerate(kinds):
        d = os.path.join(work, f"trial_{i:02d}")
        for _attempt in range(5):
            shutil.rmtree(d, ignore_errors=True)
            # random kills: uniform over the training (after start-up)
            moment = rng.uniform(train_from, window)
            cmd = _worker_cmd(cfg, d, resume=False)
            killed = _kill_at(cmd, env, kind, moment, rng, len(ref_rows))
            if killed["killed"] and (kind != "damaged" or len(_finished(d)) >= 2):
                break
        else:
            trials.append({"trial": i, "kind": kind, "ok": False, "error": "no kill landed"})
            print(f"trial {i:2d} {kind:12s}: no kill landed in 5 attempts", flush=True)
            continue
        rec = {"trial": i, "kind": kind, **killed}
        if kind == "damaged":
            rec["damaged_checkpoint"] = _damage_newest(d)
        proc = _run(_worker_cmd(cfg, d, resume=True), env)
        log = proc.stdout.splitlines()
        rec["resume_returncode"] = proc.returncode
        rec["resume_log"] = [ln for ln in log if ln.startswith(("resumed", "checkpoint", "moved"))]
        rec["fell_back"] = any("truncated or corrupt" in ln for ln in log)
        if proc.returncode != 0:
            rec.update(ok=False, error=(proc.stdout + proc.stderr)[-2000:])
        else:
            same_state, n_arrays = compare.equal(d)
            rec["metrics_equal"] = _metric_rows(d) == ref_rows
            rec["state_equal"] = same_state
            rec["arrays_compared"] = n_arrays
            rec["ok"] = (
                rec["metrics_equal"] and same_state and (kind != "damaged" or rec["fell_back"])
            )
        trials.append(rec)
        print(f"trial {i:2d} {kind:12s} kill at {rec.get('kill_at_s', '-')}s "
              f"(finished {rec.get('finished_checkpoints_at_kill')}, unfinished saves "
              f"{rec.get('unfinished_saves_at_kill')}): ok={rec['ok']}", flush=True)  # fmt: skip

    import jax

    result = {
        "command": "python experiments/faults.py " + " ".join(sys.argv[1:]),
        "config": dataclasses.asdict(cfg),
        "device": jax.devices()[0].device_kind,
        "reference": {
            "chunks": len(ref_rows),
            "arrays": len(compare.reference[1]),
            # the first run compiles unless the work directory's XLA cache already holds it
            "first_run_s": round(first_s, 1),
            "kill_window_s": [round(train_from, 1), round(window, 1)],
            "control_run_equal": control_equal,
        },
        "trials": trials,
        "summary": {
            "trials": len(trials),
            "killed_during_checkpoint_write": sum(
                1 for t in trials if t.get("unfinished_saves_at_kill", 0) > 0
            ),
            "resumed_past_damaged_checkpoint": sum(1 for t in trials if t.get("fell_back")),
            "identical_to_uninterrupted": sum(1 for t in trials if t["ok"]),
            "failing_writes_ok": sum(1 for w in writes if w["ok"]),
            "failing_writes": len(writes),
            "all_ok": control_equal
            and all(t["ok"] for t in trials)
            and all(w["ok"] for w in writes),
        },
        "failing_writes": writes,
        "wall_clock_s": round(time.perf_counter() - t_start, 1),
    }
    os.makedirs(os.path.dirname(os.path.abspath(cfg.out)), exist_ok=True)
    with open(cfg.out, "w") as f:
        json.dump(result, f, indent=1)
        f.write("\n")
    print(json.dumps(result["summary"]), flush=True)
    print(f"wrote {cfg.out}")
    if cfg.work_dir is None:
        shutil.rmtree(work, ignore_errors=True)
    return result


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["worker"]:  # one training process of the experiment
        worker(tyro.cli(WorkerConfig, args=argv[1:]))
    else:
        run(tyro.cli(FaultsConfig, args=argv, description=__doc__))


if __name__ == "__main__":
    main()
