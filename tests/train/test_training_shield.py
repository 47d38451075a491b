"""Training with the safety shield (``agent.shield``): on the kinematic twin every training and
evaluation step of a run is safe, the replay holds the actions taken, and the same run without
the shield (same seeds) does violate, so the zero is the shield's."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ebt_jax.agents import make_agent
from ebt_jax.agents.ebt.shield import Shield, ShieldConfig
from ebt_jax.train import HostConfig, Trainer, preset
from ebt_jax.train.acting import training_unroll
from ebt_jax.train.program import make_env
from ebt_jax.validation import ConfigError

# the tiny preset starting 0.7 from the wall below the start cell: exploration hits walls
START = (0.0, -1.3)


def _cfg(shield: bool):
    cfg = preset("tiny", "higl", num_seeds=2)
    env = dataclasses.replace(cfg.env, start=START)
    return dataclasses.replace(cfg, env=env, agent=dataclasses.replace(cfg.agent, shield=shield))


def _fit(cfg, tmp_path, name):
    host = HostConfig(out_dir=str(tmp_path / name), checkpoint=False)
    return Trainer(cfg, host, log=lambda s: None).fit()


def test_training_with_the_shield_has_zero_violations_on_the_twin(tmp_path):
    _, plain = _fit(_cfg(False), tmp_path, "plain")
    _, safe = _fit(_cfg(True), tmp_path, "shield")
    # without the shield the same seeds violate in training: the control that makes the zero real
    assert sum(np.sum(h["train/violations"]) for h in plain) > 0
    for h in safe:
        np.testing.assert_array_equal(h["train/violations"], 0.0)
        np.testing.assert_array_equal(h["eval/violations"], 0.0)
    assert [h["steps"] for h in safe] == [h["steps"] for h in plain]


def test_the_training_unroll_records_the_shields_action():
    cfg = _cfg(True)
    env = make_env(cfg)
    agent = make_agent(cfg, env)
    state = agent.init(jax.random.PRNGKey(0))
    shield = Shield(env, ShieldConfig())
    key = jax.random.PRNGKey(4)
    run = jax.jit(lambda s, sh: training_unroll(agent, env, s, key, 8, sh), static_argnums=1)
    plain, safe = jax.device_get((run(state, None), run(state, shield)))
    assert plain.violation.sum() > 0 and safe.violation.sum() == 0
    # the first step is the same state and exploration draw: the record is the shield's action
    first = jax.vmap(env.reset)(jax.random.split(jax.random.split(key)[0], 8))
    iv = jax.device_get(jax.vmap(shield)(first, jnp.asarray(plain.action[0])))
    np.testing.assert_array_equal(safe.action[0], iv.action)
    np.testing.assert_array_equal(safe.obs[0], plain.obs[0])


def test_a_shield_flag_that_is_not_a_bool_is_refused():
    cfg = _cfg(True)
    bad = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, shield="yes"))
    with pytest.raises(ConfigError, match="agent.shield"):
        bad.validate()
