"""End-to-end compiled training (docs/design.md#training), split by concern:

- ``config``: ``TrainConfig`` (compiled), ``HostConfig`` (host-only), presets, config.json;
- ``acting``: the training unroll and the evaluation unroll, written once against the agent
  interface (``ebt_jax.agents.types.Agent``);
- ``program``: ``make_train`` -> the pure per-seed ``init`` / ``run_chunk`` / ``train`` / ``evaluate``;
- ``trainer``: ``Trainer``, the host runner (sharding, progress callback, metrics, checkpoints).
"""

from ebt_jax.train.config import (
    PRESETS,
    TRAIN_ENV,
    EnvConfig,
    HostConfig,
    TrainConfig,
    config_from_json,
    config_json,
    preset,
    with_agent,
)
from ebt_jax.train.program import Program, TrainState, make_env, make_train
from ebt_jax.train.trainer import (
    NonFiniteError,
    Progress,
    Trainer,
    check_finite,
    progress_line,
    read_history,
    seed_keys,
    seed_sharding,
    split_source,
)

__all__ = [
    "PRESETS",
    "TRAIN_ENV",
    "EnvConfig",
    "HostConfig",
    "NonFiniteError",
    "Program",
    "Progress",
    "TrainConfig",
    "TrainState",
    "Trainer",
    "check_finite",
    "config_from_json",
    "config_json",
    "make_env",
    "make_train",
    "preset",
    "progress_line",
    "read_history",
    "seed_keys",
    "seed_sharding",
    "split_source",
    "with_agent",
]
