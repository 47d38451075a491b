"""Shipped agents (docs/design.md#results): small trained checkpoints inside the package, for execution on a
fresh install without training.

One file per agent, ``ebt_jax/shipped/<agent>.npz``, made from a real run directory by::

    python -m ebt_jax.shipped.make --run RUN_DIR --agent NAME

**Format** (``ebt-jax-shipped/1``, no pickle): an ``.npz`` whose entry ``meta`` is the UTF-8 bytes
(uint8 array) of a JSON object ``{"format", "agent", "config" (the run's TrainConfig as
``config.json`` holds it), "run_dir", "steps", "seeds" (sweep indices kept), "replay_sample",
"sha256", "leaves": [{"key", "path", "shape", "dtype", "stored_dtype", "max_abs_err",
"axis1_prefix"}]}`` and entries ``a000``, ``a001`` … the arrays, each the leaf at ``path``
(``jax.tree_util.keystr`` of the run's ``TrainState``) with a leading seed axis. Float leaves are
stored as float16 when that is lossless enough (max abs error ≤ ``rtol`` × max |x|, no overflow),
else float32. ``sha256`` covers the stored bytes of all arrays in key order.

What is shipped: the parameters execution reads (both levels' actor and critic networks) and
``replay_sample`` low-level replay observations (the pool the execution tree's CompLkGraph samples
landmarks from), written into the first slots of the replay buffer (``axis1_prefix``) with its
``size``/``position`` set to that count. Everything else of the ``TrainState`` (optimiser
moments, target networks, RND, adjacency, the rest of the buffers) is a fresh ``init``: a shipped
agent is for execution, not for resuming training.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ebt_jax.agents.registry import row_checkpoints, shipped_agents
from ebt_jax.train import config_from_json

FORMAT = "ebt-jax-shipped/1"
SHIPPED_DIR = os.path.dirname(os.path.abspath(__file__))
# TrainState paths shipped by default (prefixes of jax.tree_util.keystr paths).
PARAM_PREFIXES = (
    ".agent.low.actor_params",
    ".agent.low.critic_params",
    ".agent.high.actor_params",
    ".agent.high.critic_params",
)
REPLAY_OBS = ".agent.low_buf.data.obs"
REPLAY_COUNTERS = (".agent.low_buf.size", ".agent.low_buf.position")


class ShippedAgentError(RuntimeError):
    """A shipped agent file is missing, corrupt, or does not fit this version of ebt-jax."""


def _check_shipped(agent: str) -> None:
    if agent not in shipped_agents():
        raise ValueError(f"unknown agent {agent!r}; choose from {shipped_agents()}")


def make_command(agent: str) -> str:
    return f"python -m ebt_jax.shipped.make --run RUN_DIR --agent {agent}"


def path_for(agent: str, directory: str | None = None) -> str:
    return os.path.join(directory or SHIPPED_DIR, f"{agent}.npz")


def _digest(arrays: Sequence[np.ndarray]) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _store(x: np.ndarray, rtol: float) -> tuple[np.ndarray, float]:
    """``x`` as float16 when lossless enough (else float32, or as is when not float); max abs error."""
    if not np.issubdtype(x.dtype, np.floating):
        return x, 0.0
    x = x.astype(np.float32)
    with np.errstate(over="ignore"):
        h = x.astype(np.float16)
    finite = np.array_equal(np.isfinite(h), np.isfinite(x))
    err = float(np.max(np.abs(h.astype(np.float32) - x), initial=0.0)) if finite else np.inf
    scale = float(np.max(np.abs(x), initial=0.0))
    if finite and err <= rtol * scale:
        return h, err
    return x, 0.0


def write_shipped(
    path: str,
    agent: str,
    state,
    config_json: str,
    run_dir: str,
    steps: int,
    seeds: Sequence[int] | None = None,
    replay_sample: int = 2000,
    rtol: float = 1e-3,
) -> dict:
    """Write the shipped file of ``state`` (a ``TrainState`` with a leading seed axis); returns meta."""
    _check_shipped(agent)
    cfg = json.loads(config_json)
    trained = cfg["agent"]["name"]
    if trained not in row_checkpoints(agent):
        raise ValueError(
            f"{run_dir} trained {trained!r}: it cannot be shipped as {agent!r} (its row executes "
            f"{' or '.join(row_checkpoints(agent))} checkpoints)"
        )
    leaves = {
        jax.tree_util.keystr(p): np.asarray(x)
        for p, x in jax.tree_util.tree_leaves_with_path(state)
    }
    # the replay buffer stores flat rows; its observations are a view (``ReplayBuffer.data``)
    buf = getattr(getattr(state, "agent", None), "low_buf", None)
    if buf is not None:
        leaves[REPLAY_OBS] = np.asarray(buf.data.obs)
    num_seeds = next(iter(leaves.values())).shape[0]
    seeds = list(range(num_seeds)) if seeds is None else [int(s) for s in seeds]
    if not seeds or any(s < 0 or s >= num_seeds for s in seeds):
        raise ValueError(f"seeds {seeds} outside the run's {num_seeds} seeds")
    chosen = [p for p in leaves if p.startswith(PARAM_PREFIXES)]
    if not chosen:
        raise ValueError(f"the state has no leaves under {PARAM_PREFIXES}: unknown state layout")
    entries, arrays = [], {}
    for p in chosen:
        entries.append((p, leaves[p][seeds], False))
    if replay_sample > 0:
        if REPLAY_OBS not in leaves or any(c not in leaves for c in REPLAY_COUNTERS):
            raise ValueError(f"the state has no replay buffer at {REPLAY_OBS}")
        obs, size = leaves[REPLAY_OBS], leaves[REPLAY_COUNTERS[0]]
        sample, counts = [], []
        for s in seeds:
            n = int(size[s])
            if n < 1:
                raise ValueError(f"seed {s}: the replay buffer is empty")
            idx = np.unique(np.linspace(0, n - 1, min(n, replay_sample)).round().astype(int))
            counts.append(len(idx))
            sample.append(obs[s, idx])
        m = min(counts)
        entries.append((REPLAY_OBS, np.stack([x[:m] for x in sample]), True))
        for c in REPLAY_COUNTERS:
            entries.append((c, np.full((len(seeds),), m, leaves[c].dtype), False))
    meta_leaves = []
    for i, (p, x, prefix) in enumerate(entries):
        stored, err = _store(x, rtol)
        key = f"a{i:03d}"
        arrays[key] = stored
        meta_leaves.append(
            dict(key=key, path=p, shape=list(x.shape), dtype=str(x.dtype),
                 stored_dtype=str(stored.dtype), max_abs_err=err, axis1_prefix=prefix)
        )  # fmt: skip
    meta = {
        "format": FORMAT,
        "agent": agent,
        "config": cfg,
        "run_dir": os.path.abspath(run_dir),
        "steps": int(steps),
        "seeds": seeds,
        "replay_sample": int(replay_sample),
        "rtol": rtol,
        "sha256": _digest([arrays[k] for k in sorted(arrays)]),
        "leaves": meta_leaves,
    }
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp.npz"
    np.savez_compressed(tmp, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays)
    os.replace(tmp, path)
    return meta


@dataclasses.dataclass(frozen=True)
class ShippedAgent:
    """A loaded shipped agent: its run config and the shipped leaves (float32, leading seed axis)."""

    # the training run's TrainConfig (num_seeds = number of shipped seeds)
    config: object
    # TrainState path -> array [S, ...] (replay observations: [S, n, O], the first n buffer slots)
    params: Mapping[str, np.ndarray]
    # the file's meta (format, agent, run_dir, steps, seeds, leaves, ...)
    meta: Mapping


def _corrupt(agent: str, path: str, why: str) -> ShippedAgentError:
    return ShippedAgentError(
        f"shipped agent {agent!r} at {path} is corrupt or unreadable ({why}); remake it from a "
        f"trained run with `{make_command(agent)}`"
    )


def load_shipped(agent: str, directory: str | None = None) -> ShippedAgent:
    """Read ``<directory>/<agent>.npz`` (default: inside the package), verified by its checksum."""
    _check_shipped(agent)
    path = path_for(agent, directory)
    if not os.path.exists(path):
        raise ShippedAgentError(
            f"no shipped agent {agent!r}: {path} does not exist; make it from a trained run with "
            f"`{make_command(agent)}`"
        )
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode())
            stored = {e["key"]: z[e["key"]] for e in meta["leaves"]}
    except Exception as e:  # zipfile, json and numpy raise many types for damaged files
        raise _corrupt(agent, path, f"{type(e).__name__}: {e}") from e
    if meta.get("format") != FORMAT:
        raise _corrupt(agent, path, f"format {meta.get('format')!r}, expected {FORMAT!r}")
    if _digest([stored[k] for k in sorted(stored)]) != meta.get("sha256"):
        raise _corrupt(agent, path, "checksum mismatch")
    cfg = config_from_json(json.dumps(meta["config"]))
    cfg = dataclasses.replace(cfg, num_seeds=len(meta["seeds"]))
    params = {}
    for e in meta["leaves"]:
        x = stored[e["key"]]
        if list(x.shape) != e["shape"]:
            raise _corrupt(agent, path, f"{e['path']} has shape {x.shape}, meta says {e['shape']}")
        params[e["path"]] = x.astype(e["dtype"])
    return ShippedAgent(cfg, params, meta)


def into_state(template, shipped: ShippedAgent):
    """``template`` (a ``TrainState`` of the shipped config, e.g. ``trainer.init_state()``) with the
    shipped leaves put in; raises ``ShippedAgentError`` when a shape does not fit."""
    agent = shipped.meta["agent"]
    seen = set()

    def put(path, x):
        p = jax.tree_util.keystr(path)
        if p not in shipped.params:
            return x
        seen.add(p)
        v = shipped.params[p]
        prefix = next(e["axis1_prefix"] for e in shipped.meta["leaves"] if e["path"] == p)
        if prefix:
            if v.shape[0] != x.shape[0] or v.shape[2:] != x.shape[2:] or v.shape[1] > x.shape[1]:
                raise ShippedAgentError(
                    f"shipped {agent!r}: {p} {v.shape} does not fit the state's {x.shape}"
                )
            return x.at[:, : v.shape[1]].set(jnp.asarray(v, x.dtype))
        if v.shape != x.shape:
            raise ShippedAgentError(
                f"shipped {agent!r}: {p} has shape {v.shape}, this ebt-jax's state {x.shape}; "
                f"remake it with `{make_command(agent)}`"
            )
        return jnp.asarray(v, x.dtype)

    state = jax.tree_util.tree_map_with_path(put, template)
    if REPLAY_OBS in shipped.params:
        # replay observations go into the first slots of the buffer's rows (a view, not a leaf)
        seen.add(REPLAY_OBS)
        obs = shipped.params[REPLAY_OBS]
        buf = state.agent.low_buf
        data = buf.data
        if obs.shape[0] != data.obs.shape[0] or obs.shape[2:] != data.obs.shape[2:]:
            raise ShippedAgentError(
                f"shipped {agent!r}: {REPLAY_OBS} {obs.shape} does not fit the state's "
                f"{data.obs.shape}; remake it with `{make_command(agent)}`"
            )
        data = data._replace(obs=data.obs.at[:, : obs.shape[1]].set(jnp.asarray(obs)))
        rows = jax.vmap(lambda d: buf.layout.flatten(d, buf.capacity))(data)
        state = state.replace(agent=state.agent.replace(low_buf=buf.replace(rows=rows)))
    missing = sorted(set(shipped.params) - seen)
    if missing:
        raise ShippedAgentError(
            f"shipped {agent!r} holds {missing}, which this ebt-jax's state does not have; remake "
            f"it with `{make_command(agent)}`"
        )
    return state
