"""One compiled program for runs whose agents differ in values, not in program
(docs/design.md#training).

HIGL, HIGL Safe and the training EBT run the same computation with other values: the safety
penalties (``C_low``, ``C_sg``: 0 for HIGL), the landmarks' wall clearance (0 for HIGL), the
proximity readings in the observation (zero for HIGL) and the executor of the chunk
evaluation (the Fig. 3 tree for the EBT, the policy otherwise). The training EBT's tree runs
the plain loop's updates with the same keys (``agents/ebt/training.py``), so a program with an
EBT run learns through that tree for every run. :func:`make_joint_train` builds that program
once, its per-run values (:class:`RunValues`) an input vmapped with the seeds: ``R`` runs of
``S`` seeds are one ``[R * S]`` batch, seed ``i`` of every run keyed by ``fold_in(PRNGKey(seed),
i)`` as when the run trains alone.

A run that observes fewer dimensions than the program (HIGL: 7 of 15) starts from its own
initial state with zeros inserted where the readings enter (:func:`pad_state`): its networks'
weights from the readings start at zero and, the readings being zero, get zero gradients, so
they stay zero and the run computes what it computes alone (up to the rounding of the longer
dot products: the tolerance of the one-program test). Checkpoints are written per run in the
run's own shapes (:func:`unpad_state`), so every run directory is the one ``ebt-jax train``
writes and resumes.

:class:`JointTrainer` drives it: each run keeps its own directory, config.json, metrics,
checkpoints and progress lines.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax.flatten_util import ravel_pytree

from ebt_jax.agents.config import AgentConfig
from ebt_jax.agents.registry import check_agent, executor_of
from ebt_jax.hrl import novelty
from ebt_jax.rl import replay, td3
from ebt_jax.train.acting import ObsMask, evaluation_env
from ebt_jax.train.config import HostConfig, TrainConfig
from ebt_jax.train.program import make_env, make_train
from ebt_jax.train.trainer import RunLog, Trainer, progress_line, stop_for_budget

# the agent fields a joint program takes per run (the rest are the program's)
VALUE_FIELDS = ("name", "safe", "C_low", "C_sg", "landmark_clearance")


@struct.dataclass
class RunValues:
    """One run's values in the joint program (float32 [] unless said)."""

    # low-level penalty on a violation (0 without the safety terms)
    C_low: jax.Array
    # subgoal penalty on an unsafe subgoal (0 without the safety terms)
    C_sg: jax.Array
    # wall clearance of training landmarks
    landmark_clearance: jax.Array
    # 1 on the observation dimensions the run observes, 0 elsewhere [O]
    obs_mask: jax.Array
    # the chunk evaluation runs the execution tree (bool [])
    tree_eval: jax.Array


def program_fields(cfg: TrainConfig) -> dict:
    """What the joint program is built from: the config without its per-run values, the env's
    readings and the base seed (the keys are the program's input)."""
    d = dataclasses.asdict(cfg)
    for name in VALUE_FIELDS:
        d["agent"].pop(name)
    d["env"].pop("sensors")
    d.pop("seed")
    return d


def check_joinable(cfgs: Sequence[TrainConfig]) -> None:
    """ValueError naming why ``cfgs`` cannot train as one program: none given, an agent with
    its own config class, agents built by other code than HIGL's learner (a registry entry's
    ``make``), or configs that differ in more than the per-run values."""
    if not cfgs:
        raise ValueError("the joint program needs at least one run config")
    for cfg in cfgs:
        cfg.validate()
        if type(cfg.agent) is not AgentConfig:
            raise ValueError(
                f"agent {cfg.agent.name!r} has its own config class "
                f"{type(cfg.agent).__name__}: only AgentConfig agents share a program"
            )
    makes = {_make(c.agent.name) for c in cfgs}
    tree = [c.agent.name for c in cfgs if executor_of(c.agent.name) == "tree"]
    # a tree-executed agent (the training EBT) learns the model of the agent its row executes
    # (registry row_from), through a tree that runs that agent's updates
    allowed = {_make(n) for n in tree} | {_make(check_agent(n).row_from or n) for n in tree}
    if (tree and not makes <= allowed) or (not tree and len(makes) > 1):
        raise ValueError(
            f"agents {sorted({c.agent.name for c in cfgs})} are built by different code "
            f"({sorted(makes)}): they cannot share one program"
        )
    first = program_fields(cfgs[0])
    for cfg in cfgs[1:]:
        other = program_fields(cfg)
        diff = sorted(_differences(first, other))
        if diff:
            raise ValueError(
                f"runs of {cfgs[0].agent.name!r} and {cfg.agent.name!r} differ in {diff}: "
                f"one program takes only {list(VALUE_FIELDS)} and env.sensors per run"
            )


def _make(name: str) -> str:
    """The registry's builder of agent ``name``, as a comparable string."""
    make = check_agent(name).make
    return make if isinstance(make, str) else f"{make.__module__}:{make.__qualname__}"


def _differences(a: dict, b: dict, prefix: str = "") -> list[str]:
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _differences(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.append(f"{prefix}{k}")
    return out


def union_config(cfgs: Sequence[TrainConfig]) -> TrainConfig:
    """The joint program's config: the runs' shared fields, the safety terms on (their weights
    are per-run values), the readings observed, and the tree-executed agent's learner when one
    of the runs is tree-executed (else the first safe run's, else the first run's)."""
    check_joinable(cfgs)
    lead = next((c for c in cfgs if executor_of(c.agent.name) == "tree"), None)
    lead = lead or next((c for c in cfgs if c.agent.safe), cfgs[0])
    return dataclasses.replace(
        lead,
        agent=dataclasses.replace(lead.agent, safe=any(c.agent.safe for c in cfgs)),
        env=dataclasses.replace(lead.env, sensors=any(c.env.sensors for c in cfgs)),
    )


def run_values(cfg: TrainConfig, obs_size: int, run_obs_size: int) -> RunValues:
    """``cfg``'s values in a joint program whose env observes ``obs_size`` dimensions, the run's
    own env ``run_obs_size`` (its first ones)."""
    a = cfg.agent
    return RunValues(
        C_low=jnp.float32(a.C_low if a.safe else 0.0),
        C_sg=jnp.float32(a.C_sg if a.safe else 0.0),
        landmark_clearance=jnp.float32(a.landmark_clearance),
        obs_mask=(jnp.arange(obs_size) < run_obs_size).astype(jnp.float32),
        tree_eval=jnp.bool_(executor_of(a.name) == "tree"),
    )


def bind(union: TrainConfig, env, eval_env, values: RunValues):
    """The per-seed training functions of one run (``values``, traced) in the joint program
    (``env`` and its ``eval_env`` built outside the trace)."""
    agent = dataclasses.replace(
        union.agent,
        C_low=values.C_low,
        C_sg=values.C_sg,
        landmark_clearance=values.landmark_clearance,
    )
    cfg = dataclasses.replace(union, agent=agent)
    masked = ObsMask(env, values.obs_mask, evaluation=eval_env)
    return make_train(cfg, masked, checked=True, tree_eval=values.tree_eval)


def _resize(x: jax.Array, shape: tuple[int, ...], split: int) -> jax.Array:
    """``x`` grown (zeros inserted) or shrunk (entries removed) at index ``split`` of the one
    axis where its shape differs from ``shape``."""
    if x.shape == tuple(shape):
        return x
    if x.ndim != len(shape):
        raise ValueError(f"cannot resize an array of shape {x.shape} to {tuple(shape)}")
    axes = [i for i, (n, m) in enumerate(zip(x.shape, shape, strict=True)) if n != m]
    if len(axes) != 1:
        raise ValueError(f"cannot resize an array of shape {x.shape} to {tuple(shape)}")
    ax, n = axes[0], shape[axes[0]] - x.shape[axes[0]]
    head = jax.lax.slice_in_dim(x, 0, split, axis=ax)
    if n < 0:
        return jnp.concatenate([head, jax.lax.slice_in_dim(x, split - n, None, axis=ax)], ax)
    zeros = jnp.zeros((*x.shape[:ax], n, *x.shape[ax + 1 :]), x.dtype)
    return jnp.concatenate([head, zeros, jax.lax.slice_in_dim(x, split, None, axis=ax)], ax)


# learner states whose Adam moments are flat (ravel_pytree) vectors of a params field:
# {state class: ((params field, optimizer state field), ...)}
_FLAT_ADAM = {
    td3.TD3State: (("actor_params", "actor_opt_state"), ("critic_params", "critic_opt_state")),
    novelty.RNDState: (("predictor", "opt_state"),),
}


def _resize_state(state: Any, like: Any, split: int) -> Any:
    """One seed's ``state`` resized leaf by leaf to the shapes of ``like`` (:func:`_resize`);
    a replay buffer's items are resized field by field and stored in ``like``'s row layout, a
    flat Adam moment as the parameters it belongs to."""
    special = (replay.ReplayBuffer, *_FLAT_ADAM)

    def plain(x, target):
        return jax.tree.map(lambda a, t: _resize(a, t.shape, split), x, target)

    def one(x, target):
        if isinstance(x, replay.ReplayBuffer):
            return _resize_buffer(x, target, split)
        if not isinstance(x, tuple(_FLAT_ADAM)):
            return _resize(x, target.shape, split)
        fields = {}
        for params, opt in _FLAT_ADAM[type(x)]:
            small, big = getattr(x, params), plain(getattr(x, params), getattr(target, params))
            flat, unravel = ravel_pytree(small)
            n_small = flat.size

            def moment(leaf, t, unravel=unravel, big=big, n_small=n_small):
                if leaf.ndim != 1 or leaf.size != n_small or leaf.shape == t.shape:
                    return _resize(leaf, t.shape, split)
                return ravel_pytree(plain(unravel(leaf), big))[0]

            fields[params] = big
            fields[opt] = jax.tree.map(moment, getattr(x, opt), getattr(target, opt))
        rest = {
            f.name: plain(getattr(x, f.name), getattr(target, f.name))
            for f in dataclasses.fields(x)
            if f.name not in fields
        }
        return x.replace(**fields, **rest)

    return jax.tree.map(one, state, like, is_leaf=lambda n: isinstance(n, special))


def _resize_buffer(x: replay.ReplayBuffer, target: Any, split: int) -> replay.ReplayBuffer:
    """A replay buffer's items resized (:func:`_resize`) and stored in ``target``'s layout."""
    layout = target.layout
    shapes = [
        jax.ShapeDtypeStruct((x.capacity, *shape), dtype) for dtype, _, shape in layout.leaves
    ]
    items = jax.tree.map(
        lambda a, t: _resize(a, t.shape, split), x.data, jax.tree.unflatten(layout.treedef, shapes)
    )
    return replay.ReplayBuffer(
        rows=layout.flatten(items, x.capacity),
        position=x.position,
        size=x.size,
        capacity=x.capacity,
        layout=layout,
    )


def pad_state(state: Any, like: Any, obs_size: int) -> Any:
    """``state`` (``[S]`` seeds) of a run observing ``obs_size`` dimensions in the shapes of
    ``like`` (one seed's, the joint program's): zeros inserted after the first ``obs_size``
    entries of every observation axis (observations and network inputs start with the
    observation; replay rows are rebuilt from their items). The same call with ``like`` one
    seed's state of the run's own program removes them again (:data:`unpad_state`)."""
    return jax.vmap(lambda s: _resize_state(s, like, obs_size))(state)


# the inverse of pad_state: resizing to the run's own shapes removes the inserted entries
unpad_state = pad_state


def make_joint_train(cfgs: Sequence[TrainConfig]):
    """``(union, values [R], run_chunk, state_like)``: the joint program's config, the runs'
    stacked values, ``run_chunk(values, state, chunk)`` of one seed of one run, and the shapes
    of one seed's state in the joint program."""
    union = union_config(cfgs)
    env = make_env(union)
    eval_env = evaluation_env(env)
    obs_size = env.observation_size
    values = [run_values(c, obs_size, make_env(c).observation_size) for c in cfgs]
    stacked = jax.tree.map(lambda *v: jnp.stack(v), *values)

    def run_chunk(v: RunValues, state, chunk):
        return bind(union, env, eval_env, v).run_chunk(state, chunk)

    def init(v: RunValues, key):
        return bind(union, env, eval_env, v).init(key)

    state_like = jax.eval_shape(init, values[0], jax.random.PRNGKey(0))
    return union, stacked, run_chunk, state_like


class JointTrainer:
    """Host driver of several runs trained as one program (module docstring): each run keeps
    its own directory (config.json, metrics JSONL, checkpoints in its own shapes) and resumes
    alone or jointly."""

    def __init__(
        self,
        runs: Sequence[tuple[TrainConfig, HostConfig]],
        log: Callable[[str], None] = print,
    ):
        """``runs``: each run's config and host options; every config has the same seeds and
        budget (they differ only in the per-run values, :func:`check_joinable`)."""
        cfgs = [c for c, _ in runs]
        self.log = log
        self.union, values, run_chunk, self.state_like = make_joint_train(cfgs)
        # every run's own trainer: its initial state, checkpoints, config.json and metrics
        self.trainers = [Trainer(c, h, log=log) for c, h in runs]
        self.seeds = cfgs[0].num_seeds
        self.obs_sizes = [t.env.observation_size for t in self.trainers]
        # values [R] -> [R * S]: run r's seeds are rows r*S .. r*S + S-1
        self.values = jax.tree.map(lambda v: jnp.repeat(v, self.seeds, axis=0), values)
        self._run_chunk = jax.jit(jax.vmap(run_chunk, in_axes=(0, 0, None)), donate_argnums=1)
        keys = jax.ShapeDtypeStruct((self.seeds, 2), jnp.uint32)
        own = [jax.eval_shape(t._init, keys) for t in self.trainers]
        # one seed's state in each run's own shapes (its checkpoints)
        self.own_like = [jax.tree.map(lambda s: s.update(shape=s.shape[1:]), o) for o in own]
        # each run's metric names: those its own program writes
        self.metric_names = [
            tuple(jax.eval_shape(t._run_chunk, o, jnp.int32(0))[1])
            for t, o in zip(self.trainers, own, strict=True)
        ]

    def _joint_state(self, states: Sequence[Any]) -> Any:
        padded = [
            pad_state(s, self.state_like, n) for s, n in zip(states, self.obs_sizes, strict=True)
        ]
        return jax.tree.map(lambda *x: jnp.concatenate(x), *padded)

    def run_state(self, state: Any, r: int) -> Any:
        """Run ``r``'s seeds of the joint ``state`` in the run's own shapes."""
        rows = jax.tree.map(lambda x: x[r * self.seeds : (r + 1) * self.seeds], state)
        return unpad_state(rows, self.own_like[r], self.obs_sizes[r])

    def fit(self, resume: bool = False, time_budget_s: float | None = None) -> list[list[dict]]:
        """Train (or continue) every run to its budget or the time budget (stopping at a chunk
        boundary); returns each run's per-chunk records. Resumed runs must stand at the same
        chunk (ValueError naming them otherwise)."""
        starts = [t._start(resume) for t in self.trainers]
        at = {t.host.out_dir: s for t, (_, s, _) in zip(self.trainers, starts, strict=True)}
        if len(set(at.values())) > 1:
            raise ValueError(
                f"the runs stand at different chunks {json.dumps(at)}: resume them alone to the "
                "same chunk first"
            )
        start, end = starts[0][1], self.union.num_chunks
        logs = [RunLog(t, s, h) for t, (_, s, h) in zip(self.trainers, starts, strict=True)]
        state = self._joint_state([s for s, _, _ in starts])
        t0, slowest = time.perf_counter(), 0.0
        for chunk in range(start, end):
            if stop_for_budget(self.log, time_budget_s, t0, slowest, chunk, start):
                break
            tc = time.perf_counter()
            state, metrics = self._run_chunk(self.values, state, jnp.int32(chunk))
            metrics = jax.device_get(metrics)
            for r, (trainer, run_log) in enumerate(zip(self.trainers, logs, strict=True)):
                rows = slice(r * self.seeds, (r + 1) * self.seeds)
                own = {n: np.asarray(metrics[n])[rows] for n in self.metric_names[r]}
                run_log.record(chunk, own, self.run_state(state, r), time.perf_counter() - t0)
                p = run_log.progress(chunk, start, end, own, time.perf_counter() - t0)
                self.log(f"{trainer.cfg.agent.name:>10s} {progress_line(p)}")
            slowest = max(slowest, time.perf_counter() - tc) if chunk > start else 0.0
        for run_log in logs:
            run_log.close()
        return [run_log.history for run_log in logs]
