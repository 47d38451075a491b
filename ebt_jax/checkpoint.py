"""Orbax checkpoints of training state (no pickle), checked against the run on load.

Layout: ``<dir>/chunk_<n>/state`` (orbax PyTree), ``<dir>/chunk_<n>/meta.json`` (config, array
shapes and dtypes, written last: a checkpoint without it is incomplete and is ignored).
"""

from __future__ import annotations

import json
import os
import re
import shutil

import jax
import numpy as np
import orbax.checkpoint as ocp


class CheckpointError(ValueError):
    """A checkpoint does not belong to this run, or is truncated or corrupt."""


def _signature(tree) -> list[list]:
    return [[list(np.shape(x)), str(np.asarray(x).dtype) if not hasattr(x, "dtype") else str(x.dtype)]
            for x in jax.tree.leaves(tree)]  # fmt: skip


def save(directory: str, step: int, state, config_json: str, keep: int = 2) -> str:
    """Write ``state`` as checkpoint ``step``; keep the newest ``keep`` complete checkpoints."""
    path = os.path.join(directory, f"chunk_{step}")
    if os.path.exists(path):
        shutil.rmtree(path)
    os.makedirs(path)
    ckptr = ocp.StandardCheckpointer()
    ckptr.save(os.path.join(path, "state"), state)
    ckptr.wait_until_finished()
    meta = {"step": step, "config": json.loads(config_json), "leaves": _signature(state)}
    tmp = os.path.join(path, "meta.json.tmp")
    with open(tmp, "w") as f:
        json.dump(meta, f)
    os.replace(tmp, os.path.join(path, "meta.json"))
    for old in complete_steps(directory)[:-keep]:
        shutil.rmtree(os.path.join(directory, f"chunk_{old}"), ignore_errors=True)
    return path


def complete_steps(directory: str) -> list[int]:
    """Steps of the complete checkpoints under ``directory``, ascending."""
    if not os.path.isdir(directory):
        return []
    steps = []
    for name in os.listdir(directory):
        m = re.fullmatch(r"chunk_(\d+)", name)
        if m and os.path.exists(os.path.join(directory, name, "meta.json")):
            steps.append(int(m.group(1)))
    return sorted(steps)


def restore(path: str, template, config_json: str):
    """Load the checkpoint at ``path`` into the structure of ``template`` (arrays or ShapeDtypeStructs).

    Raises ``CheckpointError`` naming the problem when the config differs from this run's, the array
    shapes differ, or the files are truncated/corrupt.
    """
    meta_path = os.path.join(path, "meta.json")
    try:
        with open(meta_path) as f:
            meta = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise CheckpointError(f"checkpoint {path} has no readable meta.json ({e})") from e
    want = json.loads(config_json)
    if meta.get("config") != want:
        diff = sorted(
            k
            for k in set(want) | set(meta.get("config", {}))
            if want.get(k) != meta.get("config", {}).get(k)
        )
        raise CheckpointError(
            f"checkpoint {path} was written by a different config (fields differ: {diff})"
        )
    sig = _signature(template)
    if meta.get("leaves") != sig:
        raise CheckpointError(
            f"checkpoint {path} holds {len(meta.get('leaves', []))} arrays whose shapes/dtypes do not match "
            f"this run's {len(sig)} arrays"
        )
    abstract = jax.tree.map(lambda x: jax.ShapeDtypeStruct(np.shape(x), x.dtype), template)
    try:
        return ocp.StandardCheckpointer().restore(os.path.join(path, "state"), abstract)
    except Exception as e:  # orbax/tensorstore raise many types for truncated files
        raise CheckpointError(
            f"checkpoint {path} is truncated or corrupt: {type(e).__name__}: {e}"
        ) from e


def restore_latest(directory: str, template, config_json: str):
    """``(state, step)`` of the newest complete checkpoint, or None when there is none."""
    steps = complete_steps(directory)
    if not steps:
        return None
    step = steps[-1]
    return restore(os.path.join(directory, f"chunk_{step}"), template, config_json), step
