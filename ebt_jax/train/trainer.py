"""The host runner (docs/design.md#training): compiles the vmapped, sharded sweep; runs chunks; reports progress
through a callback; writes metrics and orbax checkpoints; resumes."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ebt_jax.checkpoint import Checkpoints, Restored
from ebt_jax.envs import GoalEnv
from ebt_jax.train.config import HostConfig, TrainConfig, config_json, normalize_config
from ebt_jax.train.program import TrainState, make_env, make_train


def seed_keys(cfg: TrainConfig) -> jax.Array:
    """One key per seed of the sweep: ``[num_seeds, 2]``."""
    base = jax.random.PRNGKey(cfg.seed)
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.arange(cfg.num_seeds))


def seed_sharding(num_seeds: int, devices: Sequence[jax.Device] | None = None):
    """NamedSharding of the leading seed axis over ``devices`` (default: all visible devices).

    Uses the largest number of the devices that divides ``num_seeds``. Returns None when no
    device list is given and only one device is visible (plain single-device placement).
    """
    if devices is None:
        devices = jax.devices()
        if len(devices) == 1:
            return None
    devices = list(devices)
    if not devices:
        raise ValueError("seed_sharding: the device list is empty")
    n = len(devices)
    while num_seeds % n:
        n -= 1
    mesh = jax.sharding.Mesh(np.asarray(devices[:n]), ("seed",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("seed"))


class NonFiniteError(RuntimeError):
    """A loss, metric or parameter became NaN/inf; the last good checkpoint is kept."""


@dataclasses.dataclass(frozen=True)
class Progress:
    """What the progress callback hears after every chunk."""

    # chunks done (1-based) and in the whole run
    chunk: int
    num_chunks: int
    # env steps per seed so far
    steps: int
    # env steps per second over all seeds, since this fit() started
    steps_per_s: float
    # estimated seconds until this fit() ends
    eta_s: float
    # the chunk's metrics, per seed (host numpy)
    metrics: dict


def progress_line(p: Progress) -> str:
    """One human-readable line per chunk."""
    m = p.metrics
    # a training tree (the EBT agent) reports which learning leaves ran: fraction of episodes
    tree = sorted(n for n in m if n.startswith("tree/"))
    ran = "  ran " + " ".join(f"{n[5:]} {np.mean(m[n]):.2f}" for n in tree) if tree else ""
    return (
        f"[{p.chunk:4d}/{p.num_chunks}] steps {p.steps:>8d}/seed  {p.steps_per_s:9.0f} env-steps/s  "
        f"ETA {p.eta_s:6.0f}s  eval success {np.mean(m['eval/success']):5.2f}  "
        f"eval viol {np.mean(m['eval/violations']):6.2f}  "
        f"train viol/ep {np.mean(m['train/violations']):6.1f}{ran}"
    )


class Trainer:
    """Host driver of one run: the compiled sweep, chunks, progress, metrics, checkpoints, resume."""

    def __init__(
        self,
        cfg: TrainConfig,
        host: HostConfig | None = None,
        env: GoalEnv | None = None,
        log: Callable[[str], None] = print,
        progress: Callable[[Progress], None] | None = None,
        devices: Sequence[jax.Device] | None = None,
    ):
        """``host`` (default: ``HostConfig()``); ``progress`` (default: ``log(progress_line(p))``);
        ``devices``: where the seed axis is sharded (default: every visible device)."""
        cfg.validate()
        self.cfg, self.host, self.log = cfg, host if host is not None else HostConfig(), log
        self.progress = progress if progress is not None else (lambda p: log(progress_line(p)))
        self.env = env if env is not None else make_env(cfg)
        program = make_train(cfg, self.env)
        self.sharding = seed_sharding(cfg.num_seeds, devices)
        n_dev = len(jax.devices() if devices is None else devices)
        if self.devices_used < n_dev:
            log(
                f"note: {cfg.num_seeds} seeds shard over {self.devices_used} of {n_dev} devices "
                f"(use a multiple of {n_dev} seeds to use them all)"
            )
        self._init = jax.jit(jax.vmap(program.init))
        self._run_chunk = jax.jit(jax.vmap(program.run_chunk, in_axes=(0, None)), donate_argnums=0)
        self.evaluate = program.evaluate
        # the run's agent object (e.g. a HIGLAgent): executors outside training read it
        self.agent = program.agent

    @property
    def devices_used(self) -> int:
        """How many devices the seed axis is sharded over."""
        return 1 if self.sharding is None else self.sharding.mesh.devices.size

    def _sharing_program(self, **attrs) -> Trainer:
        """A shallow copy (the same compiled functions) with ``attrs`` replaced."""
        other = object.__new__(Trainer)
        other.__dict__.update(self.__dict__, **attrs)
        return other

    def with_host_options(self, **changes) -> Trainer:
        """The same compiled program with other host-side options (``out_dir``, ...)."""
        return self._sharing_program(host=dataclasses.replace(self.host, **changes))

    def with_log(self, log: Callable[[str], None]) -> Trainer:
        """The same compiled program reporting its lines (resume, fallback) through ``log``."""
        return self._sharing_program(log=log)

    def with_seed(self, seed: int) -> Trainer:
        """The same compiled program for base seed ``seed``: the program never reads
        ``cfg.seed`` (the seeds' keys are its inputs), so configs that differ only in the base
        seed share one compile. ``cfg``, checkpoints and config.json carry the new seed."""
        return self._sharing_program(cfg=dataclasses.replace(self.cfg, seed=seed))

    def init_state(self) -> TrainState:
        # committed to a device like a restored state (jit's cache tells committed arrays from
        # uncommitted ones), so fresh and resumed runs of one program share its compiled chunk
        where = self.sharding if self.sharding is not None else jax.devices()[0]
        return self._init(jax.device_put(seed_keys(self.cfg), where))

    # ---- checkpoints -------------------------------------------------------------------------
    def config_json(self) -> str:
        return config_json(self.cfg)

    def checkpoints(self, which: str = "latest") -> Checkpoints:
        """The run directory's checkpoint manager: ``"latest"`` (the newest ``max_to_keep``
        chunks) or ``"best"`` (the best evaluation's chunk, ``HostConfig.keep_best``)."""
        if which not in CHECKPOINT_SETS:
            raise ValueError(f"unknown checkpoint set {which!r}; choose one of {CHECKPOINT_SETS}")
        path = os.path.join(self.host.out_dir, CHECKPOINT_DIRS[which])
        keep = self.host.max_to_keep if which == "latest" else 1
        return Checkpoints(
            path, self.config_json(), keep, normalize=normalize_config, ignore=EXTENDABLE
        )

    def restore(self, which: str = "latest") -> tuple[TrainState, int] | None:
        """``(state, chunks done)`` of the newest intact checkpoint (``which="best"``: of the
        best evaluation's), or None when there is none; see :meth:`restore_checkpoint`."""
        restored = self.restore_checkpoint(which)
        return None if restored is None else (restored.state, restored.step)

    def restore_checkpoint(self, which: str = "latest") -> Restored | None:
        """The newest checkpoint that can be read (``which="best"``: the best evaluation's), or
        None when there is none. A newer checkpoint whose files are truncated or corrupt is
        skipped with one log line naming it and the checkpoint read instead; one of another
        config raises :class:`~ebt_jax.checkpoint.CheckpointError`."""
        ckpts = self.checkpoints(which)
        try:
            restored = ckpts.restore_intact(jax.eval_shape(self._init, seed_keys(self.cfg)))
        finally:
            ckpts.close()
        if restored is None:
            return None
        for _, why in restored.damaged:
            self.log(f"{why}; using checkpoint {restored.step} instead")
        if self.sharding is not None:
            restored = dataclasses.replace(
                restored, state=jax.device_put(restored.state, self.sharding)
            )
        return restored

    # ---- the run -----------------------------------------------------------------------------
    def fit(
        self,
        resume: bool = False,
        max_chunks: int | None = None,
        time_budget_s: float | None = None,
    ) -> tuple[TrainState, list[dict]]:
        """Run (or continue) the sweep; returns the final state and per-chunk records (host numpy).

        ``max_chunks`` and ``time_budget_s`` stop early at a chunk boundary (the run stays
        resumable): the time budget skips the next chunk when the slowest chunk so far would not
        fit in what is left of it.
        """
        cfg = self.cfg
        state, start, history = self._start(resume)
        run_log = RunLog(self, start, history)
        end = cfg.num_chunks if max_chunks is None else min(cfg.num_chunks, start + max_chunks)
        t0 = time.perf_counter()
        slowest = 0.0
        for chunk in range(start, end):
            if stop_for_budget(self.log, time_budget_s, t0, slowest, chunk, start):
                break
            tc = time.perf_counter()
            state, metrics = self._run_chunk(state, jnp.int32(chunk))
            metrics = jax.device_get(metrics)
            run_log.record(chunk, metrics, state, time.perf_counter() - t0)
            slowest = max(slowest, time.perf_counter() - tc) if chunk > start else 0.0
            self.progress(run_log.progress(chunk, start, end, metrics, time.perf_counter() - t0))
        run_log.close()
        return state, run_log.history

    def _start(self, resume: bool) -> tuple[TrainState, int, list[dict]]:
        """``(state, first chunk, history so far)``: from the newest intact checkpoint when
        resuming (newer damaged ones are moved to ``checkpoints_damaged/``, unfinished saves of a
        killed process removed; the metrics files are cut back to that chunk by the writers)."""
        os.makedirs(self.host.out_dir, exist_ok=True)
        restored = self._resume_point() if resume else None
        # written on resume too: the budget may have been extended (atomically: a process
        # killed here leaves the old file)
        path = os.path.join(self.host.out_dir, "config.json")
        with open(path + ".tmp", "w") as f:
            f.write(self.config_json())
        os.replace(path + ".tmp", path)
        if restored is not None:
            start = restored.step
            self.log(f"resumed from chunk {start} of {self.cfg.num_chunks} ({restored.path})")
            history = read_history(self.host.out_dir, self.cfg.num_seeds)
            return restored.state, start, [r for r in history if r["chunk"] < start]
        return self.init_state(), 0, []

    def _resume_point(self) -> Restored | None:
        """:meth:`restore_checkpoint` for a resumed run, which writes on from there: damaged
        newer checkpoints set aside, unfinished saves removed."""
        ckpts = self.checkpoints()
        for path in ckpts.unfinished():
            shutil.rmtree(path, ignore_errors=True)
        restored = self.restore_checkpoint()
        for step, _ in restored.damaged if restored is not None else ():
            self.log(f"moved damaged checkpoint {step} to {ckpts.set_aside(step)}")
        ckpts.close()
        return restored


def stop_for_budget(
    log: Callable[[str], None],
    time_budget_s: float | None,
    t0: float,
    slowest: float,
    chunk: int,
    start: int,
) -> bool:
    """True (and one log line) when the next chunk would not fit in what is left of the time
    budget: the slowest chunk so far is the estimate; the first chunk always runs."""
    elapsed = time.perf_counter() - t0
    if time_budget_s is None or chunk == start or elapsed + slowest <= time_budget_s:
        return False
    log(f"time budget of {time_budget_s:.0f}s reached: stopping before chunk {chunk}")
    return True


class RunLog:
    """What a run directory keeps while its run trains: the per-chunk history, the metrics
    JSONL (and TensorBoard) files, the latest checkpoints and the best evaluation's."""

    def __init__(self, trainer: Trainer, start: int, history: list[dict]):
        """``history``: the records of the chunks before ``start`` (a resumed run's)."""
        host = trainer.host
        self.cfg, self.history = trainer.cfg, history
        self.ckpts = trainer.checkpoints() if host.checkpoint else None
        self.best = trainer.checkpoints("best") if host.checkpoint and host.keep_best else None
        self.best_success = _best_success(self.best, history)
        self.writers = _Writers(trainer.cfg, host, truncate_after=start)
        # wall-clock of the run before this fit (a resumed run continues the count)
        self.wall0 = float(history[-1].get("wall_s", [0.0])[0]) if history else 0.0

    def record(self, chunk: int, metrics: dict, state: Any, elapsed: float) -> None:
        """Check and write chunk ``chunk``'s ``metrics`` (host numpy, per seed), then checkpoint
        ``state`` (and keep it as the best when its evaluation is the best so far);
        ``elapsed``: seconds of this fit so far."""
        cfg = self.cfg
        steps = (chunk + 1) * cfg.eval_every_steps
        check_finite(metrics, steps)
        record = {
            "chunk": chunk,
            "steps": steps,
            **{n: np.asarray(v).tolist() for n, v in metrics.items()},
            # wall-clock seconds of the whole run so far (resumed runs continue the count)
            "wall_s": [self.wall0 + elapsed] * cfg.num_seeds,
        }
        self.history.append(record)
        self.writers.write(record, metrics, steps)
        if self.ckpts is not None:
            self.ckpts.save(chunk + 1, state)
        success = float(np.mean(metrics["eval/success"]))
        if self.best is not None and success > self.best_success:
            self.best.save(chunk + 1, state)
            self.best_success = success

    def progress(self, chunk: int, start: int, end: int, metrics: dict, elapsed: float) -> Progress:
        """The progress report after chunk ``chunk`` of a fit that runs chunks ``start..end-1``."""
        cfg, done = self.cfg, chunk + 1 - start
        return Progress(
            chunk=chunk + 1,
            num_chunks=cfg.num_chunks,
            steps=(chunk + 1) * cfg.eval_every_steps,
            steps_per_s=done * cfg.eval_every_steps * cfg.num_seeds / elapsed,
            eta_s=(end - chunk - 1) * elapsed / done,
            metrics=metrics,
        )

    def close(self) -> None:
        self.writers.close()


# Config fields a resumed run may change: the chunk program never reads the budget, so a run
# resumed with a larger total_steps continues exactly as a longer run would have.
EXTENDABLE = ("total_steps",)
# the checkpoint sets of a run directory (Trainer.checkpoints)
CHECKPOINT_DIRS = {"latest": "checkpoints", "best": "checkpoints_best"}
CHECKPOINT_SETS = tuple(CHECKPOINT_DIRS)


def _best_success(best: Checkpoints | None, history: list[dict]) -> float:
    """Mean eval success of the kept best checkpoint (-inf when there is none): a resumed run
    replaces it only by a strictly better evaluation."""
    step = best.latest_step() if best is not None else None
    if step is None:
        return -np.inf
    done = [r for r in history if r["chunk"] + 1 == step]
    if not done:  # the best chunk lies beyond the resumed history: it was rolled back
        return -np.inf
    return float(np.mean(done[0]["eval/success"]))


def split_source(source: str) -> tuple[str, str]:
    """``"RUN_DIR"`` -> ``(RUN_DIR, "latest")``; ``"RUN_DIR@best"`` -> ``(RUN_DIR, "best")``."""
    run_dir, sep, which = source.rpartition("@")
    if not sep:
        return source, "latest"
    if which not in CHECKPOINT_SETS:
        raise ValueError(
            f"{source!r}: unknown checkpoint set {which!r} after '@'; choose one of {CHECKPOINT_SETS}"
        )
    return run_dir, which


def check_finite(metrics: dict[str, Any], steps: int) -> None:
    """Raise :class:`NonFiniteError` naming the first non-finite metric (or parameter count)."""
    for name, value in metrics.items():
        v = np.asarray(value)
        if name == "adjacency/loss":
            v = v[~np.isnan(v)]
        if name == "nonfinite_params":
            if np.any(v > 0):
                raise NonFiniteError(
                    f"non-finite parameters after step {steps} ({int(v.max())} entries)"
                )
            continue
        if not np.all(np.isfinite(v)):
            raise NonFiniteError(f"metric {name!r} is not finite at step {steps}: {v}")


class _Writers:
    """metrics_seed{i}.jsonl (one line per chunk per seed) and, when asked, TensorBoard scalars."""

    def __init__(self, cfg: TrainConfig, host: HostConfig, truncate_after: int):
        self.files = []
        for i in range(cfg.num_seeds):
            path = os.path.join(host.out_dir, f"metrics_seed{i}.jsonl")
            rows = _read_jsonl(path) if truncate_after > 0 else []
            # cut back atomically (a process killed here keeps the old file), then append
            with open(path + ".tmp", "w") as f:
                f.writelines(json.dumps(r) + "\n" for r in rows if r["chunk"] < truncate_after)
            os.replace(path + ".tmp", path)
            self.files.append(open(path, "a"))
        self.tb = None
        if host.tensorboard:
            from tensorboardX import SummaryWriter

            # scalars logged after the resumed chunk (by a run that was cut short) are hidden
            purge = truncate_after * cfg.eval_every_steps + 1 if truncate_after > 0 else None
            self.tb = SummaryWriter(os.path.join(host.out_dir, "tb"), purge_step=purge)

    def write(self, record: dict, metrics: dict, steps: int) -> None:
        for i, f in enumerate(self.files):
            row = {n: (v[i] if isinstance(v, list) else v) for n, v in record.items()}
            f.write(json.dumps(row) + "\n")
            f.flush()
        if self.tb is not None:
            for n, v in metrics.items():
                self.tb.add_scalar(n, float(np.mean(v)), steps)

    def close(self) -> None:
        for f in self.files:
            f.close()


def read_history(out_dir: str, num_seeds: int) -> list[dict]:
    """Per-chunk history of a run directory (values are per-seed lists), from its JSONL files."""
    per_seed = []
    for i in range(num_seeds):
        path = os.path.join(out_dir, f"metrics_seed{i}.jsonl")
        if not os.path.exists(path):
            return []
        per_seed.append(_read_jsonl(path))
    history = []
    for rows in zip(*per_seed, strict=False):
        rec = {"chunk": rows[0]["chunk"], "steps": rows[0]["steps"]}
        for n in rows[0]:
            if n not in ("chunk", "steps"):
                rec[n] = [r[n] for r in rows]
        history.append(rec)
    return history


def _read_jsonl(path: str) -> list[dict]:
    """The rows of a metrics JSONL file (none when it does not exist); a last line cut short by
    a killed process (no newline, not JSON) is dropped, a damaged line before it is an error."""
    if not os.path.exists(path):
        return []
    with open(path) as f:
        lines = f.read().split("\n")
    rows = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError as e:
            if i == len(lines) - 1:  # the unfinished last write
                break
            raise ValueError(f"{path} line {i + 1} is not JSON: {e}") from None
    return rows
