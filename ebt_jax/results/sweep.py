"""``ebt-jax sweep``: a grid of run configs × seeds in as few compiled programs as possible, one
results folder with a summary table.

**Grid.** Every preset × every agent × every combination of ``--set FIELD=V1,V2,...`` values is
one run: the preset's :class:`~ebt_jax.train.TrainConfig` for the agent with the overrides applied
and ``num_seeds = seeds``, trained by :class:`~ebt_jax.train.Trainer` into its own run directory
``<out_dir>/<name>`` (named by preset, agent and overrides, e.g.
``quick-higl__agent.critic_lr=0.003``): config.json, metrics JSONL, checkpoints and progress lines,
as ``ebt-jax train`` writes them, so ``ebt-jax eval`` / ``explain`` / ``figure5 --from-run`` work on
each. Every config of the grid is built and validated before the first run trains.

**Programs.** A TrainConfig is static (a frozen dataclass closed over when the program is
compiled), so runs whose hyperparameters differ need different programs: distinct configs are
compiled and run one after another. A run's seeds are one program, vmapped
(``TrainConfig.num_seeds``; seed i uses ``fold_in(PRNGKey(seed), i)``). The base ``seed`` is not
compiled in (the keys are the program's input), so runs whose configs are identical up to the seed
(a ``--set seed=0,100`` axis) form one group: one program compiled once, run for each of them in
turn (:meth:`~ebt_jax.train.Trainer.with_seed`). More seeds in one vmapped run: raise ``--seeds``.
With ``--one-program``, runs whose configs differ only in their agent's values (HIGL, HIGL Safe
and the EBT: :mod:`ebt_jax.train.joint`) are one program instead, their runs x seeds vmapped
together, each run still written to its own directory.

**Values.** ``FIELD`` is a dotted TrainConfig field path (``agent.critic_lr``, ``env.backend``,
``total_steps``, ``seed``); values are separated by commas and parsed to the field's type (ints
also as ``1e5``, bools as true/false; each value is parsed by tyro as the field's flag would be). A tuple field takes one value as ``64,64`` and several in
brackets: ``agent.hidden=(64,64),(128,128)``. ``num_seeds`` is ``--seeds``, ``agent.name`` is
``--agents``.

**Results.** ``sweep.json`` (the runs of the folder: name, preset, agent, overrides, config; a
later sweep into the same folder adds its runs) and, at the end or with ``--summary-only``,
``summary.json`` / ``summary.md``: one row per run from its metrics JSONL (the trainer's
evaluations on ``env.eval_goal``): final eval success mean ± std over seeds, best (max over
evaluations of the seed mean), steps to the first evaluation whose seed mean is ≥
:data:`SOLVED_SUCCESS`, final eval violations, the run's wall-clock (the trainer's count,
compile included).
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import io
import itertools
import json
import os
import time
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Annotated, Any, Literal

import tyro

from ebt_jax.agents.registry import AGENTS, agent_names
from ebt_jax.checkpoint import Checkpoints
from ebt_jax.results import figure5 as fig5
from ebt_jax.results.experiments import AgentName, PresetName
from ebt_jax.runs import device_kind
from ebt_jax.train import (
    PRESETS,
    HostConfig,
    NonFiniteError,
    TrainConfig,
    Trainer,
    config_json,
    joint,
    make_env,
    preset,
    read_history,
)
from ebt_jax.train.config import normalize_config
from ebt_jax.train.trainer import EXTENDABLE
from ebt_jax.validation import check_int, check_real

# an evaluation "solves" the maze at this seed-mean success (docs/design.md#results: >= 90% on (0, 8))
SOLVED_SUCCESS = 0.9
# fields the grid sets through its own options
_OWN_OPTIONS = {"num_seeds": "--seeds", "agent.name": "--agents"}
MANIFEST = "sweep.json"


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """A grid of presets × agents × ``--set`` values, each run trained for ``seeds`` seeds."""

    # presets of the grid (each crossed with every agent and every --set combination)
    presets: tuple[PresetName, ...] = ("quick",)
    # agents of the grid
    agents: tuple[AgentName, ...] = agent_names()
    # seeds per run, vmapped in its program (TrainConfig.num_seeds)
    seeds: int = 2
    # a grid axis FIELD=V1,V2,... over a dotted TrainConfig field (agent.critic_lr=1e-3,3e-3;
    # a tuple field: agent.hidden=64,64 is one value, agent.hidden=(64,64),(128,128) two); repeat
    # --set for more axes
    set: Annotated[tuple[str, ...], tyro.conf.UseAppendAction] = ()
    # runs go to <out_dir>/<run name>/; sweep.json and summary.{json,md} to out_dir
    out_dir: str = "runs/sweep"
    # continue each run from its newest checkpoint; finished runs are not retrained
    resume: bool = False
    # wall-clock budget of the whole sweep: each run stops at its last chunk boundary within what
    # is left, later runs are not started (the first run to train always trains one chunk);
    # --resume continues them
    time_budget_s: float | None = None
    # write an orbax checkpoint after every chunk of every run
    checkpoint: bool = True
    # only (re)write summary.{json,md} from the runs recorded in <out_dir>/sweep.json
    summary_only: bool = False
    # build and validate the grid, print the runs and programs, train nothing
    dry_run: bool = False
    # runs that differ only in their agent's values (HIGL, HIGL Safe, the EBT: penalties,
    # landmark clearance, readings, executor) train as one compiled program, all their seeds
    # vmapped together (ebt_jax.train.joint); seed ids are shared across the agents
    one_program: bool = False

    def validate(self) -> None:
        """Fail before anything is built on options that cannot run."""
        for name, given, known in (
            ("presets", self.presets, tuple(PRESETS)),
            ("agents", self.agents, tuple(AGENTS)),
        ):
            if not given or len(set(given)) != len(given):
                raise ValueError(f"{name} must be distinct and non-empty, got {given}")
            bad = [g for g in given if g not in known]
            if bad:
                raise ValueError(f"unknown {name} {bad}; choose from {known}")
        check_int("seeds", self.seeds, low=1)
        if self.time_budget_s is not None:
            check_real("time_budget_s", self.time_budget_s, low=0)
        if self.summary_only and self.dry_run:
            raise ValueError("summary_only and dry_run exclude each other")


# ---- the grid --------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Axis:
    """One ``--set`` axis: a dotted TrainConfig field and its values (parsed to the field's type)."""

    field: str
    values: tuple


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One grid point: its run directory name, labels and validated TrainConfig."""

    # run directory name under out_dir: <preset>-<agent>[__<field>=<value>...]
    name: str
    preset: str
    agent: str
    # (field, value) of every --set axis, in --set order
    overrides: tuple[tuple[str, Any], ...]
    # the run's config (num_seeds = the sweep's seeds)
    cfg: Any


def field_type(path: str):
    """The type of the dotted TrainConfig field ``path``; ValueError naming an unknown part."""
    cls, parts = TrainConfig, path.split(".")
    for i, part in enumerate(parts):
        hints = typing.get_type_hints(cls)
        where = ".".join(parts[: i + 1])
        if part not in hints:
            close = difflib.get_close_matches(part, list(hints), 1)
            hint = f"; did you mean {'.'.join([*parts[:i], close[0]])!r}?" if close else ""
            raise ValueError(f"--set {path}: {cls.__name__} has no field {part!r}{hint}")
        tp = hints[part]
        last = i == len(parts) - 1
        if dataclasses.is_dataclass(tp) and last:
            some = dataclasses.fields(tp)[1].name
            raise ValueError(
                f"--set {path}: {where!r} is a group of fields; set one of them (e.g. {where}.{some})"
            )
        if not dataclasses.is_dataclass(tp) and not last:
            raise ValueError(f"--set {path}: {where!r} is a field, not a group of fields")
        cls = tp
    return tp


def _members(tp) -> tuple:
    """The alternatives of a union type (``X | None``), or ``(tp,)``."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return typing.get_args(tp)
    return (tp,)


def _is_tuple(tp) -> bool:
    return typing.get_origin(tp) is tuple


def _bracketed(text: str) -> bool:
    return len(text) >= 2 and text[0] + text[-1] in ("()", "[]")


def _split_top(text: str) -> list[str]:
    """``text`` split at the commas outside brackets, each part stripped."""
    parts, depth, cur = [], 0, ""
    for c in text:
        if c in "([":
            depth += 1
        elif c in ")]":
            depth -= 1
        if c == "," and depth == 0:
            parts.append(cur.strip())
            cur = ""
        else:
            cur += c
    return [*parts, cur.strip()]


def parse_value(text: str, tp):
    """``text`` as a value of type ``tp`` (bool, int, float, str, Literal, tuple, ``X | None``)."""
    members = _members(tp)
    if len(members) > 1:
        if text == "None" and type(None) in members:
            return None
        # a bracketed value is read as the tuple alternative first, any other as a scalar first
        order = sorted(
            (m for m in members if m is not type(None)),
            key=lambda m: _is_tuple(m) != _bracketed(text),
        )
        for m in order:
            try:
                return parse_value(text, m)
            except ValueError:
                pass
        raise ValueError(f"{text!r} is not a {_type_name(tp)}")
    if _is_tuple(tp):
        args = typing.get_args(tp)
        inner = text[1:-1] if _bracketed(text) else text
        items = _split_top(inner) if inner.strip() else []
        if len(items) > 1 and items[-1] == "" and _bracketed(text):
            items = items[:-1]  # (64,) as in Python
        if len(args) == 2 and args[1] is Ellipsis:
            args = (args[0],) * len(items)
        if len(items) != len(args):
            raise ValueError(f"{text!r} is not a {_type_name(tp)} ({len(args)} elements)")
        return tuple(parse_value(x, a) for x, a in zip(items, args, strict=True))
    if not text:
        raise ValueError(f"an empty value is not a valid {_type_name(tp)}")
    if tp is bool and text.lower() in _BOOL_WORDS:
        text = _BOOL_WORDS[text.lower()]
    try:
        return tyro_value(text, tp)
    except ValueError:
        if tp is int and _integral_float(text):
            return int(float(text))  # 1e5
        raise


# bool spellings accepted besides tyro's own True / False
_BOOL_WORDS = {
    "true": "True",
    "yes": "True",
    "1": "True",
    "false": "False",
    "no": "False",
    "0": "False",
}


def _integral_float(text: str) -> bool:
    try:
        return float(text).is_integer()
    except ValueError:
        return False


def tyro_value(text: str, tp):
    """One command-line value of type ``tp`` parsed by tyro (as a flag of that type would be);
    ValueError naming the value and the type when tyro refuses it."""
    if not (tp in (bool, int, float, str) or typing.get_origin(tp) is Literal):
        raise ValueError(f"fields of type {_type_name(tp)} cannot be set from the command line")
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        try:
            return tyro.cli(tp, args=[text])
        except SystemExit:
            pass
    if typing.get_origin(tp) is Literal:
        raise ValueError(f"{text!r} is not one of {typing.get_args(tp)}")
    name = _type_name(tp)
    what = (
        "a bool (true or false)" if tp is bool else f"{'an' if name[0] in 'aeiou' else 'a'} {name}"
    )
    raise ValueError(f"{text!r} is not {what}")


def _type_name(tp) -> str:
    return tp.__name__ if isinstance(tp, type) else str(tp).replace("typing.", "")


def parse_set(spec: str) -> Axis:
    """One ``--set FIELD=V1,V2,...`` option as an :class:`Axis`; ValueError naming the field or the
    value that cannot be used."""
    path, eq, raw = spec.partition("=")
    path, raw = path.strip(), raw.strip()
    if not eq or not path:
        raise ValueError(f"--set expects FIELD=V1,V2,..., got {spec!r}")
    if path in _OWN_OPTIONS:
        raise ValueError(f"--set {path}: use {_OWN_OPTIONS[path]} for it")
    tp = field_type(path)
    if not raw:
        raise ValueError(f"--set {path}: no values given")
    tuple_only = all(_is_tuple(m) or m is type(None) for m in _members(tp))
    # a tuple field without brackets is one value (agent.hidden=64,64)
    texts = [raw] if tuple_only and not any(c in raw for c in "()[]") else _split_top(raw)
    values = []
    for text in texts:
        try:
            values.append(parse_value(text, tp))
        except ValueError as e:
            raise ValueError(f"--set {path}: {e} ({path} is {_type_name(tp)})") from None
    return Axis(path, tuple(values))


def apply_overrides(obj, overrides: Mapping[str, Any]):
    """``obj`` (a nested frozen config) with dotted-path ``overrides``, each level replaced once so
    that a config's own checks see all its new values together."""
    direct: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for path, value in overrides.items():
        head, _, rest = path.partition(".")
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            direct[head] = value
    for head, sub in nested.items():
        direct[head] = apply_overrides(getattr(obj, head), sub)
    return dataclasses.replace(obj, **direct) if direct else obj


def value_label(value) -> str:
    """A value as it appears in run names and tables (tuples as 64x64)."""
    if isinstance(value, tuple):
        return "x".join(value_label(v) for v in value)
    return str(value).replace(os.sep, "_").replace(" ", "_")


def run_name(preset: str, agent: str, overrides: Sequence[tuple[str, Any]]) -> str:
    return f"{preset}-{agent}" + "".join(f"__{f}={value_label(v)}" for f, v in overrides)


def expand_grid(cfg: SweepConfig) -> list[RunSpec]:
    """Every run of the grid, its TrainConfig built and validated (ValueError naming the run or
    ``--set`` option that cannot run); nothing is compiled."""

    cfg.validate()
    axes = [parse_set(s) for s in cfg.set]
    fields = [a.field for a in axes]
    repeated = sorted({f for f in fields if fields.count(f) > 1})
    if repeated:
        raise ValueError(f"--set names {repeated} more than once: give one axis per field")
    runs, seen = [], {}
    for p, a in itertools.product(cfg.presets, cfg.agents):
        for combo in itertools.product(*(ax.values for ax in axes)):
            overrides = tuple(zip(fields, combo, strict=True))
            name = run_name(p, a, overrides)
            try:
                tcfg = apply_overrides(preset(p, a, num_seeds=cfg.seeds), dict(overrides))
                tcfg.validate()
            except (ValueError, TypeError) as e:
                raise ValueError(f"run {name}: {e}") from None
            if tcfg in seen:
                what = (
                    f"run {name} twice" if seen[tcfg] == name else f"runs {seen[tcfg]} and {name}"
                )
                raise ValueError(f"the grid has {what} with the same config (a repeated value?)")
            seen[tcfg] = name
            runs.append(RunSpec(name, p, a, overrides, tcfg))
    return runs


def _program_key(config: Mapping) -> str:
    """What a compiled program depends on: the config as JSON without its base seed."""
    return json.dumps({**config, "seed": 0}, sort_keys=True, default=str)


def group_runs(runs: Sequence[RunSpec], one_program: bool = False) -> list[list[RunSpec]]:
    """Runs grouped by config up to the base seed (one compiled program per group), in grid
    order; ``one_program``: by config up to the agent's per-run values instead (one joint
    program per group, its runs trained together; :mod:`ebt_jax.train.joint`)."""
    groups: dict[str, list[RunSpec]] = {}
    for r in runs:
        if one_program:
            key = json.dumps([joint.program_fields(r.cfg), r.cfg.seed], sort_keys=True, default=str)
        else:
            key = _program_key(dataclasses.asdict(r.cfg))
        groups.setdefault(key, []).append(r)
    return list(groups.values())


# ---- training --------------------------------------------------------------------------------


def _chunks_done(run_dir: str, tcfg) -> int:
    """Chunks a run directory holds: its newest checkpoint, or (never checkpointed) its metrics."""
    ck = os.path.join(run_dir, "checkpoints")
    if os.path.isdir(ck):
        ckpts = Checkpoints(ck, config_json(tcfg))
        step = ckpts.latest_step()
        ckpts.close()
        return step or 0
    return len(read_history(run_dir, tcfg.num_seeds))


def check_run_dirs(runs: Sequence[RunSpec], cfg: SweepConfig) -> None:
    """Refuse, before training, run directories that hold another run (or any run, without
    ``--resume``: a sweep never overwrites results)."""

    for r in runs:
        d = os.path.join(cfg.out_dir, r.name)
        path = os.path.join(d, "config.json")
        if not os.path.exists(path):
            continue
        if not cfg.resume:
            raise ValueError(
                f"{d} already holds a run: pass --resume to continue the sweep, or choose another "
                "--out-dir"
            )
        try:
            with open(path) as f:
                # as the trainer reads it on resume: fields added since it was written filled in
                have = normalize_config(json.load(f))
        except (TypeError, ValueError) as e:
            raise ValueError(f"{path} cannot be read: {e}") from None
        want = json.loads(config_json(r.cfg))
        # as the trainer compares them: a resumed run may extend its budget
        diff = sorted(
            k for k in set(have) | set(want) if k not in EXTENDABLE and have.get(k) != want.get(k)
        )
        if diff:
            raise ValueError(f"{d} holds a run of another config (fields differ: {diff})")


def _jsonable(value):
    return list(value) if isinstance(value, tuple) else value


def _read_manifest(out_dir: str) -> dict:
    path = os.path.join(out_dir, MANIFEST)
    if not os.path.exists(path):
        return {"runs": []}
    with open(path) as f:
        return json.load(f)


def _write_manifest(out_dir: str, manifest: dict) -> None:
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, MANIFEST), "w") as f:
        json.dump(manifest, f, indent=1)


def _record_runs(out_dir: str, runs: Sequence[RunSpec]) -> dict:
    """Add (or refresh) the grid's runs in ``<out_dir>/sweep.json``; earlier runs stay."""
    manifest = _read_manifest(out_dir)
    by_name = {e["name"]: e for e in manifest["runs"]}
    for r in runs:
        old = by_name.get(r.name, {})
        by_name[r.name] = {
            "name": r.name,
            "preset": r.preset,
            "agent": r.agent,
            "overrides": {f: _jsonable(v) for f, v in r.overrides},
            "config": dataclasses.asdict(r.cfg),
            # who trained it, and how it failed, until it is trained again
            **{k: old[k] for k in ("device", "error") if k in old},
        }
    manifest["runs"] = list(by_name.values())
    _write_manifest(out_dir, manifest)
    return manifest


def _note_run(out_dir: str, manifest: dict, name: str, **fields) -> None:
    entry = next(e for e in manifest["runs"] if e["name"] == name)
    entry.pop("error", None)
    entry.update(fields)
    _write_manifest(out_dir, manifest)


def run_sweep(cfg: SweepConfig, log: Callable[[str], None] = print) -> dict:
    """Train the grid (or, ``summary_only``, only summarise ``out_dir``) and write the summary.

    Returns :func:`write_summary`'s dict (``dry_run``: ``{"runs", "groups"}``, nothing written).
    """
    cfg.validate()
    if cfg.summary_only:
        return write_summary(cfg.out_dir, log)

    runs = expand_grid(cfg)
    groups = group_runs(runs, cfg.one_program)
    if cfg.one_program:
        for g in groups:
            try:
                joint.check_joinable([r.cfg for r in g])
            except ValueError as e:
                raise ValueError(f"--one-program: {e}") from None
    envs: dict = {}
    for r in runs:  # every env built (and checked) once, before anything trains
        if r.cfg.env not in envs:
            try:
                envs[r.cfg.env] = make_env(r.cfg)
            except ValueError as e:
                raise ValueError(f"run {r.name}: {e}") from None
    check_run_dirs(runs, cfg)
    log(f"ebt-jax sweep: {_n(len(runs), 'run')} in {_n(len(groups), 'program')}, "
        f"{_n(cfg.seeds, 'seed')} each -> {cfg.out_dir}")  # fmt: skip
    for i, g in enumerate(groups, 1):
        log(f"  program {i}: {', '.join(r.name for r in g)}")
    if cfg.dry_run:
        return {"runs": runs, "groups": groups}
    manifest = _record_runs(cfg.out_dir, runs)
    device = device_kind()
    if cfg.one_program:
        return _run_joint(cfg, groups, manifest, device, log)
    t0, index, started = time.perf_counter(), 0, False
    for gi, group in enumerate(groups, 1):
        program = None  # compiled for the group's first run that trains, then reused
        for r in group:
            index += 1
            run_dir = os.path.join(cfg.out_dir, r.name)
            head = f"== run {index}/{len(runs)} (program {gi}/{len(groups)}) {r.name}"
            done = _chunks_done(run_dir, r.cfg) if cfg.resume else 0
            if done >= r.cfg.num_chunks:
                log(f"{head}: complete ({done} chunks), not retrained")
                continue
            left = None
            if cfg.time_budget_s is not None:
                left = cfg.time_budget_s - (time.perf_counter() - t0)
            # like a run's first chunk, the sweep's first run to train always starts
            if left is not None and left <= 0 and started:
                log(f"time budget of {cfg.time_budget_s:.0f}s spent: stopping before run "
                    f"{index}/{len(runs)} (--resume continues the sweep)")  # fmt: skip
                return write_summary(cfg.out_dir, log)
            log(f"{head}: {r.cfg.num_seeds} seeds x {r.cfg.total_steps} steps, "
                f"{r.cfg.env.backend} -> {run_dir}")  # fmt: skip
            started = True
            host = HostConfig(out_dir=run_dir, checkpoint=cfg.checkpoint)
            if program is None:
                program = Trainer(r.cfg, host, env=envs[r.cfg.env], log=log)
            trainer = program.with_seed(r.cfg.seed).with_host_options(out_dir=run_dir)
            try:
                trainer.fit(resume=cfg.resume, time_budget_s=left)
            except NonFiniteError as e:
                log(f"{head} stopped: {e}")
                _note_run(cfg.out_dir, manifest, r.name, device=device, error=str(e))
                continue
            _note_run(cfg.out_dir, manifest, r.name, device=device)
    return write_summary(cfg.out_dir, log)


def _run_joint(
    cfg: SweepConfig,
    groups: Sequence[Sequence[RunSpec]],
    manifest: dict,
    device: str,
    log: Callable[[str], None],
) -> dict:
    """Train each group as one joint program (``--one-program``), then write the summary."""
    t0 = time.perf_counter()
    for gi, group in enumerate(groups, 1):
        left = None
        if cfg.time_budget_s is not None:
            left = cfg.time_budget_s - (time.perf_counter() - t0)
            if left <= 0 and gi > 1:
                log(f"time budget of {cfg.time_budget_s:.0f}s spent: stopping before program "
                    f"{gi}/{len(groups)} (--resume continues the sweep)")  # fmt: skip
                break
        todo = [r for r in group if not cfg.resume or
                _chunks_done(os.path.join(cfg.out_dir, r.name), r.cfg) < r.cfg.num_chunks]  # fmt: skip
        if not todo:
            log(f"== program {gi}/{len(groups)}: complete, not retrained")
            continue
        log(f"== program {gi}/{len(groups)}: {', '.join(r.name for r in todo)} as one program, "
            f"{todo[0].cfg.num_seeds} seeds each")  # fmt: skip
        runs = [
            (
                r.cfg,
                HostConfig(out_dir=os.path.join(cfg.out_dir, r.name), checkpoint=cfg.checkpoint),
            )
            for r in todo
        ]
        try:
            joint.JointTrainer(runs, log=log).fit(resume=cfg.resume, time_budget_s=left)
        except NonFiniteError as e:
            log(f"program {gi} stopped: {e}")
            for r in todo:
                _note_run(cfg.out_dir, manifest, r.name, device=device, error=str(e))
            continue
        for r in todo:
            _note_run(cfg.out_dir, manifest, r.name, device=device)
    return write_summary(cfg.out_dir, log)


# ---- the summary -----------------------------------------------------------------------------


def summary_row(entry: Mapping, out_dir: str) -> dict:
    """One run's row from its metrics JSONL (``read_history``); statistics over seeds, std ddof 0."""
    config = entry["config"]
    run_dir = os.path.join(out_dir, entry["name"])
    history = read_history(run_dir, config["num_seeds"])
    row = {
        "name": entry["name"],
        "run_dir": run_dir,
        "preset": entry["preset"],
        "agent": entry["agent"],
        "overrides": entry["overrides"],
        "seeds": config["num_seeds"],
        "base_seed": config["seed"],
        "backend": config["env"]["backend"],
        "device": entry.get("device"),
        "total_steps": config["total_steps"],
        "steps": 0,
        "final_success_mean": None,
        "final_success_std": None,
        "best_success": None,
        "steps_to_solved": None,
        "final_violations_mean": None,
        "final_violations_std": None,
        "wall_s": None,
    }
    if history:
        e = fig5.entry(fig5.curve_arrays(history))
        steps, success = e["steps"], e["success_mean"]
        row.update(
            steps=int(steps[-1]),
            final_success_mean=success[-1],
            final_success_std=e["success_std"][-1],
            best_success=max(success),
            steps_to_solved=next(
                (int(s) for s, m in zip(steps, success, strict=True) if m >= SOLVED_SUCCESS), None
            ),
            final_violations_mean=e["violations_mean"][-1],
            final_violations_std=e["violations_std"][-1],
            wall_s=float(history[-1]["wall_s"][0]) if "wall_s" in history[-1] else None,
        )
    if "error" in entry:
        row["status"] = f"failed: {entry['error']}"
    elif not history:
        row["status"] = "not started"
    else:
        row["status"] = "complete" if row["steps"] >= row["total_steps"] else "partial"
    return row


def summarize(out_dir: str) -> dict:
    """The summary of every run recorded in ``<out_dir>/sweep.json``: ``{"out_dir",
    "solved_success", "programs", "runs": [row, ...]}``; a row's ``program`` numbers the compiled
    programs (runs identical up to the base seed share one)."""
    path = os.path.join(out_dir, MANIFEST)
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path} not found: is {out_dir!r} an `ebt-jax sweep` folder?")
    manifest = _read_manifest(out_dir)
    programs: dict[str, int] = {}
    rows = []
    for entry in manifest["runs"]:
        key = _program_key(entry["config"])
        programs.setdefault(key, len(programs) + 1)
        rows.append({**summary_row(entry, out_dir), "program": programs[key]})
    return {
        "out_dir": out_dir,
        "solved_success": SOLVED_SUCCESS,
        "programs": len(programs),
        "runs": rows,
    }


def _n(count: int, noun: str) -> str:
    return f"{count} {noun}{'' if count == 1 else 's'}"


def _pm(mean, std) -> str:
    return "—" if mean is None else f"{mean:.2f} ± {std:.2f}"


def format_markdown(summary: Mapping) -> str:
    """The summary as a Markdown table (one row per run) under a line saying what the columns are."""
    rows = summary["runs"]
    devices = sorted({r["device"] for r in rows if r["device"]})
    lines = [
        f"# Sweep {summary['out_dir']}",
        "",
        f"{_n(len(rows), 'run')} in {_n(summary['programs'], 'compiled program')}; eval on env.eval_goal: "
        "success and violations per episode at the last evaluation, mean ± std over seeds; best: "
        f"max over evaluations of the seed mean; solved at: first evaluation with seed mean ≥ "
        f"{summary['solved_success']:g}; wall-clock: the trainer's, compile included; device: "
        f"{', '.join(devices) or 'unknown'}.",
        "",
        "| run | program | preset | agent | overrides | seeds | steps | final success | best "
        "success | solved at | final violations | wall-clock | status |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        over = ", ".join(
            f"{f}={value_label(tuple(v) if isinstance(v, list) else v)}"
            for f, v in r["overrides"].items()
        )
        cells = [
            r["name"],
            str(r["program"]),
            r["preset"],
            r["agent"],
            over or "—",
            str(r["seeds"]),
            f"{r['steps']} / {r['total_steps']}",
            _pm(r["final_success_mean"], r["final_success_std"]),
            "—" if r["best_success"] is None else f"{r['best_success']:.2f}",
            "—" if r["steps_to_solved"] is None else str(r["steps_to_solved"]),
            _pm(r["final_violations_mean"], r["final_violations_std"]),
            "—" if r["wall_s"] is None else f"{r['wall_s']:.0f} s",
            r["status"],
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_summary(out_dir: str, log: Callable[[str], None] = print) -> dict:
    """Write ``summary.json`` and ``summary.md`` into ``out_dir`` and print the table; returns
    ``{"summary", "text", "paths": {"json", "md"}}``."""
    summary = summarize(out_dir)
    text = format_markdown(summary)
    paths = {
        "json": os.path.join(out_dir, "summary.json"),
        "md": os.path.join(out_dir, "summary.md"),
    }
    with open(paths["json"], "w") as f:
        json.dump(summary, f, indent=1)
    with open(paths["md"], "w") as f:
        f.write(text)
    log(text)
    log(f"wrote {paths['json']} and {paths['md']}")
    return {"summary": summary, "text": text, "paths": paths}
