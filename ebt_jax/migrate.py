"""Carry a run directory written in the checkpoint layout before the op-count cuts (after the
agent interface, before the three changes below) over to the current layout, values unchanged.

Three layouts changed (benchmarks/README.md): TD3's twin critics are one network with stacked
heads (``networks.stack_twin``); Adam states of TD3, RND and the adjacency net are flat vectors
over ``ravel_pytree`` of their parameters; replay buffers store flat rows per dtype. Each is a
re-arrangement of the same numbers, so the migrated run evaluates, executes and resumes exactly
as the old one would have.

    python -m ebt_jax.migrate OLD_RUN_DIR NEW_RUN_DIR
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
import tyro

from ebt_jax.train import HostConfig, Trainer, config_from_json, seed_keys

_TOKEN = re.compile(r"\.(\w+)|\['([^']+)'\]|\[(\d+)\]")
_CRITIC = re.compile(r"^(\.agent\.(?:low|high))\.(critic_params|target_critic_params)(.*)$")
_TD3_OPT = re.compile(r"^(\.agent\.(?:low|high))\.(actor|critic)_opt_state\.(mu|nu)$")
_FLAT_OPT = re.compile(r"^\.agent\.(rnd|adj)\.opt_state\[0\]\.(mu|nu)$")
_ROWS = re.compile(r"^\.agent\.(low_buf|high_buf)\.rows\['(\w+)'\]$")


def _get(tree, path: str):
    """The node of a raw (restored without template) pytree at a ``keystr`` path."""
    for attr, key, index in _TOKEN.findall(path):
        if index:
            tree = tree[int(index)]
        elif isinstance(tree, dict):
            tree = tree[attr or key]
        else:
            tree = getattr(tree, attr)
    return tree


def _stack_heads(tree: dict) -> dict:
    """``{"params": {"q1": t, "q2": t}}`` with a leading seed axis -> heads stacked on axis 1."""
    heads = tree["params"]
    return {"params": jax.tree.map(lambda a, b: np.stack([a, b], 1), heads["q1"], heads["q2"])}


def _ravel(tree) -> np.ndarray:
    """``ravel_pytree`` per seed: every leaf ``[S, ...]`` -> ``[S, P]`` in tree-flatten order."""
    leaves = jax.tree.leaves(tree)
    return np.concatenate([np.reshape(x, (x.shape[0], -1)) for x in leaves], axis=1)


def migrate_state(old: dict, template):
    """The current-layout ``TrainState`` (leading seed axis) holding ``old``'s numbers.

    ``old``: the raw checkpoint pytree (nested dicts); ``template``: a state of the run's config
    (e.g. ``jax.eval_shape`` of the trainer's init), which fixes the new layout and is checked
    leaf by leaf (shape and dtype).
    """

    def convert(path, leaf):
        k = jax.tree_util.keystr(path)
        if m := _CRITIC.match(k):
            value = _get(_stack_heads(_get(old, f"{m[1]}.{m[2]}")), m[3])
        elif m := _TD3_OPT.match(k):
            moments = _get(old, f"{m[1]}.{m[2]}_opt_state.{m[3]}")
            value = _ravel(_stack_heads(moments) if m[2] == "critic" else moments)
        elif m := _FLAT_OPT.match(k):
            value = _ravel(_get(old, f".agent.{m[1]}.opt_state[0].{m[2]}"))
        elif m := _ROWS.match(k):
            buf = _get(template, f".agent.{m[1]}")
            fields = _get(old, f".agent.{m[1]}.data")
            treedef = buf.layout.treedef
            names = type(jax.tree.unflatten(treedef, list(range(treedef.num_leaves))))._fields
            items = jax.tree.unflatten(treedef, [fields[f] for f in names])
            seeds, capacity = leaf.shape[0], buf.capacity
            per_seed = jax.vmap(lambda it: buf.layout.flatten(it, capacity))(items)
            value = per_seed[m[2]]
            assert value.shape[0] == seeds
        else:
            value = _get(old, k)
        value = np.asarray(value)
        if value.shape != leaf.shape or value.dtype != leaf.dtype:
            raise ValueError(
                f"migrate: {k} converts to {value.shape} {value.dtype}, the current layout "
                f"wants {leaf.shape} {leaf.dtype}"
            )
        return jnp.asarray(value)

    return jax.tree_util.tree_map_with_path(convert, template)


def migrate_run(src: str, dst: str, log=print) -> str:
    """Write ``dst``: ``src``'s config, metrics and newest checkpoint in the current layout."""
    with open(os.path.join(src, "config.json")) as f:
        cfg = config_from_json(f.read())
    steps = sorted(int(d) for d in os.listdir(os.path.join(src, "checkpoints")) if d.isdigit())
    if not steps:
        raise FileNotFoundError(f"no checkpoint in {os.path.join(src, 'checkpoints')}")
    step = steps[-1]
    old = ocp.StandardCheckpointer().restore(os.path.join(src, "checkpoints", str(step), "state"))
    trainer = Trainer(cfg, HostConfig(out_dir=dst), log=lambda s: None)
    template = jax.eval_shape(trainer._init, seed_keys(cfg))
    state = migrate_state(old, template)
    os.makedirs(dst, exist_ok=True)
    for name in os.listdir(src):
        if name == "config.json" or name.startswith("metrics_seed"):
            shutil.copy(os.path.join(src, name), os.path.join(dst, name))
    trainer.checkpoints().save(step, state)
    log(f"migrated {src} (checkpoint {step}) -> {dst}")
    return dst


@dataclasses.dataclass(frozen=True)
class MigrateArgs:
    """Carry an older run directory over to the current checkpoint layout."""

    # run directory written by an older ebt-jax (config.json, checkpoints/, metrics_seed*.jsonl)
    src: tyro.conf.Positional[str]
    # where the migrated run directory goes
    dst: tyro.conf.Positional[str]


if __name__ == "__main__":
    args = tyro.cli(MigrateArgs)
    migrate_run(args.src, args.dst)
