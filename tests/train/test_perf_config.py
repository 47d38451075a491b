"""The performance options live in one config (``AgentConfig.perf``); configs written when they
were agent fields load into it unchanged."""

from __future__ import annotations

import dataclasses
import json

import pytest

from ebt_jax import shipped
from ebt_jax.agents import PerfConfig
from ebt_jax.train import config_from_json, config_json, preset


def test_configs_with_the_options_as_agent_fields_load_into_perf():
    cfg = preset("tiny", num_seeds=2)
    old = json.loads(config_json(cfg))
    del old["agent"]["perf"]
    old["agent"].update(network_pass_rows=100, paired_passes=True)
    loaded = config_from_json(json.dumps(old))
    assert loaded.agent.perf == PerfConfig(network_pass_rows=100, paired_passes=True)
    assert loaded == dataclasses.replace(
        cfg, agent=dataclasses.replace(cfg.agent, perf=loaded.agent.perf)
    )
    # the shipped agents were written with the old form
    assert shipped.load_shipped(cfg.agent.name).config.agent.perf == PerfConfig()


@pytest.mark.parametrize(
    "over, match",
    [
        (dict(network_pass_rows=0), "network_pass_rows"),
        (dict(paired_passes="yes"), "paired_passes"),
        (dict(tick_join="zip"), "tick_join"),
    ],
)
def test_bad_performance_options_are_refused(over, match):
    with pytest.raises(ValueError, match=match):
        PerfConfig(**over)
