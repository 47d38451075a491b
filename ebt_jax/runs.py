"""Trained runs as objects: a run's config, its checkpoint loaded into a trainer, its labels.

A *source* names a trained run: ``RUN_DIR`` (an ``ebt-jax train`` run directory, its newest
complete checkpoint), ``RUN_DIR@best`` (the checkpoint of its best evaluation) or
``shipped:<agent>`` (the agent file shipped inside the package, :mod:`ebt_jax.shipped`).
Everything that executes trained agents (``ebt-jax eval`` / ``explain``, Table I, sweeps) reads
runs through this module; it sits below evaluation and the results drivers and imports neither.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable
from typing import Any

import jax

from ebt_jax import shipped
from ebt_jax.train import HostConfig, Trainer, config_from_json, preset, split_source
from ebt_jax.train.config import PRESETS

SHIPPED_PREFIX = "shipped:"
# Fields that do not change what a run learns: ignored when recognising a run's preset.
_NOT_PRESET_FIELDS = ("num_seeds", "seed", "total_steps")


@dataclasses.dataclass(frozen=True)
class LoadedRun:
    """A trained run ready to execute: its trainer (compiled lazily), final state and labels."""

    # the run directory (config.json, checkpoints/)
    run_dir: str
    # the ebt_jax.train.Trainer of the run's config
    trainer: Any
    # the restored TrainState (leading seed axis)
    state: Any
    # environment steps per seed the checkpoint was trained for
    steps: int
    # the backend it trained on when executed on another (on_backend); None: the trainer's
    trained_backend: str | None = None
    # which checkpoint of the run: "latest" or "best" (the best evaluation's)
    checkpoint: str = "latest"
    # one line saying which checkpoint was read (and which newer ones could not be)
    read: str = ""


def run_config(source: str):
    """The ``TrainConfig`` of a run directory (its config.json) or of ``shipped:<agent>``, read
    without loading any checkpoint (for checks before anything is compiled)."""
    if source.startswith(SHIPPED_PREFIX):
        return shipped.load_shipped(source[len(SHIPPED_PREFIX) :]).config
    source = split_source(source)[0]
    cfg_path = os.path.join(source, "config.json")
    if not os.path.exists(cfg_path):
        raise FileNotFoundError(f"{cfg_path} not found: is {source!r} an `ebt-jax train` run?")
    with open(cfg_path) as f:
        return config_from_json(f.read())


def trained_agent(run_dir: str) -> str:
    """The agent name a run directory trained (its config.json), read without building the config
    (so that a run of an agent this install lacks is named, not refused)."""
    path = os.path.join(split_source(run_dir)[0], "config.json")
    if not os.path.exists(path):
        raise FileNotFoundError(f"{run_dir!r}: no config.json there (not a run directory)")
    with open(path) as f:
        return json.load(f).get("agent", {}).get("name")


def load_run(source: str) -> LoadedRun:
    """Load the newest complete checkpoint of an ``ebt-jax train`` run directory (which may have
    been moved: its path is a host option, not part of the config); ``RUN_DIR@best`` loads the
    checkpoint of its best evaluation instead (``HostConfig.keep_best``)."""
    run_dir, which = split_source(source)
    cfg = run_config(run_dir)
    host = HostConfig(out_dir=run_dir, checkpoint=False)
    trainer = Trainer(cfg, host, log=lambda s: None)
    restored = trainer.restore_checkpoint(which)
    if restored is None:
        where = trainer.checkpoints(which).directory
        raise FileNotFoundError(f"no complete checkpoint in {where}")
    chunk = restored.step
    read = f"read checkpoint {restored.path} (chunk {chunk}, {chunk * cfg.eval_every_steps} env steps per seed)"  # fmt: skip
    for step, why in restored.damaged:
        read += f" instead of checkpoint {step}: {why}"
    return LoadedRun(
        run_dir, trainer, restored.state, chunk * cfg.eval_every_steps, checkpoint=which, read=read
    )


def load_shipped_run(agent: str, directory: str | None = None) -> LoadedRun:
    """The shipped agent ``agent`` as a :class:`LoadedRun` (trainer + state), for execution."""
    ship = shipped.load_shipped(agent, directory)
    # execution only: nothing is written (no checkpoints, no metrics)
    host = HostConfig(out_dir=f"runs/shipped_{agent}", checkpoint=False)
    trainer = Trainer(ship.config, host, log=lambda s: None)
    state = shipped.into_state(trainer.init_state(), ship)
    return LoadedRun(
        f"{SHIPPED_PREFIX}{shipped.path_for(agent, directory)}", trainer, state, ship.meta["steps"]
    )


def load_source(source: str, backend: str | None = None) -> LoadedRun:
    """:func:`load_run` of a run directory, or the shipped agent of ``shipped:<agent>``;
    ``backend``: executed on that physics backend (:func:`on_backend`)."""
    if source.startswith(SHIPPED_PREFIX):
        run = load_shipped_run(source[len(SHIPPED_PREFIX) :])
    else:
        run = load_run(source)
    return on_backend(run, backend)


def on_backend(run: LoadedRun, backend: str | None, physics: str | None = None) -> LoadedRun:
    """``run`` executed on another physics backend (``"mjx"`` | ``"kinematic"``; None: its own):
    the same learned state, a trainer whose env differs only in ``env.backend``. ``physics``:
    on MJX, also this ``walls="higl"`` variant of ``envs.maze.PHYSICS`` with its own Newton caps
    (the run's cap overrides dropped; None: the run's physics). Labels record the executed
    backend and physics and ``trained_backend``."""
    cfg = run.trainer.cfg
    target = cfg.env.backend if backend is None else backend
    if physics is not None and target != "mjx":
        raise ValueError(f"physics={physics!r} is MJX physics; the run executes on {target!r}")
    env = cfg.env
    if physics is not None:
        env = dataclasses.replace(
            env, physics=physics, solver_iterations=None, solver_ls_iterations=None
        )
    if target == cfg.env.backend and env == cfg.env:
        return run
    # an unknown backend or physics is refused by the env the Trainer builds
    moved = dataclasses.replace(cfg, env=dataclasses.replace(env, backend=target))
    trainer = Trainer(moved, run.trainer.host, log=run.trainer.log)
    trained = run.trained_backend or cfg.env.backend
    return dataclasses.replace(run, trainer=trainer, trained_backend=trained)


def train_run(
    preset_name: str,
    agent: str,
    seeds: int,
    run_dir: str,
    total_steps: int | None = None,
    resume: bool = False,
    log: Callable[[str], None] = print,
) -> LoadedRun:
    """Train ``agent`` with a preset for ``seeds`` seeds (one compiled sweep) into ``run_dir``."""
    over: dict[str, Any] = dict(num_seeds=seeds)
    if total_steps is not None:
        over["total_steps"] = total_steps
    cfg = preset(preset_name, agent, **over)
    trainer = Trainer(cfg, HostConfig(out_dir=run_dir), log=log)
    state, history = trainer.fit(resume=resume)
    return LoadedRun(run_dir, trainer, state, int(history[-1]["steps"]) if history else 0)


def infer_preset(cfg) -> str:
    """The preset a run's ``TrainConfig`` was made from, ignoring seeds, budget, host fields and
    the agent's inert fields (``AgentConfig.inert_fields``):
    ``"quick"``, or ``"paper (env.backend=kinematic)"`` when up to 3 fields were overridden, or
    ``"custom"``."""

    def flat(d: dict, prefix: str = "") -> dict:
        out = {}
        for k, v in d.items():
            if isinstance(v, dict):
                out.update(flat(v, f"{prefix}{k}."))
            elif prefix or k not in _NOT_PRESET_FIELDS:
                out[f"{prefix}{k}"] = v
        return out

    ours = flat(dataclasses.asdict(cfg))
    inert = {f"agent.{f}" for f in cfg.agent.inert_fields()}
    best = None
    for name in PRESETS:
        ref = flat(dataclasses.asdict(preset(name, cfg.agent.name)))
        diff = sorted(
            k for k in set(ref) | set(ours) if k not in inert and ref.get(k) != ours.get(k)
        )
        if best is None or len(diff) < len(best[1]):
            best = (name, diff)
    name, diff = best
    if not diff:
        return name
    if len(diff) <= 3:
        return f"{name} ({', '.join(f'{k}={ours.get(k)}' for k in diff)})"
    return "custom"


def walls_of(cfg) -> str:
    """The wall model of a run. Configs from before the ``walls`` field ran the contact model."""
    return getattr(cfg.env, "walls", "contact")


def device_kind() -> str:
    """The kind of JAX's first device (e.g. ``"cpu"``, ``"NVIDIA H100 80GB HBM3"``)."""
    return jax.devices()[0].device_kind


def physics_of(cfg) -> dict | None:
    """A run config's MJX physics, ``{"physics", "solver_iterations", "solver_ls_iterations"}``
    (None: the kinematic twin, or an env without these fields)."""
    env = cfg.env
    if env.backend != "mjx" or not hasattr(env, "physics"):
        return None
    return {
        "physics": env.physics,
        "solver_iterations": env.solver_iterations,
        "solver_ls_iterations": env.solver_ls_iterations,
    }


def run_labels(run: LoadedRun) -> dict:
    """What a result made from ``run`` is labelled with."""
    cfg = run.trainer.cfg
    return {
        "run_dir": run.run_dir,
        "agent_trained": cfg.agent.name,
        "preset": infer_preset(cfg),
        "steps": run.steps,
        "checkpoint": run.checkpoint,
        "backend": cfg.env.backend,
        # the MJX physics executed (None on the kinematic twin: it has no physics variants)
        "physics": physics_of(cfg),
        "trained_backend": run.trained_backend or cfg.env.backend,
        "walls": walls_of(cfg),
        "seeds": cfg.num_seeds,
        "base_seed": cfg.seed,
        "episode_length": cfg.env.episode_length,
    }
