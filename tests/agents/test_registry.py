"""The agent registry is the one source of per-agent facts: an agent defined here, in the test
module, and registered with one entry trains, evaluates and gets a Table I row with nothing else
of the package changed."""

from __future__ import annotations

import dataclasses
import json
import os
from typing import Any

import jax
import jax.numpy as jnp
import pytest

from ebt_jax import evaluate
from ebt_jax.agents import registry
from ebt_jax.agents.registry import AGENTS, AgentEntry
from ebt_jax.results import experiments as ex
from ebt_jax.train import HostConfig, Trainer, preset, with_agent

TOY = "toy"


@dataclasses.dataclass(frozen=True, eq=False)
class ToyAgent:
    """Turns towards the goal and drives at a learned speed: one parameter, one update rule
    (the speed follows the mean episode reward). Cheap to compile; no subgoals, no replay."""

    env: Any

    def init(self, key):
        return {"speed": jnp.float32(0.5)}

    def init_actor(self, state, obs):
        return jnp.zeros(obs.shape[:1], jnp.float32)

    def episode_keys(self, key, num_steps):
        return jax.random.split(key, num_steps)

    def _act(self, state, obs, goal):
        to_goal = goal - obs[:, :2]
        turn = jnp.arctan2(to_goal[:, 1], to_goal[:, 0]) - obs[:, 2]
        turn = jnp.arctan2(jnp.sin(turn), jnp.cos(turn))
        forward = jnp.full_like(turn, jnp.clip(state["speed"], 0.0, 1.0))
        return jnp.stack([forward, jnp.clip(turn, -1.0, 1.0)], -1)

    def train_action(self, state, actor, obs, goal, t, key):
        action = self._act(state, obs, goal) + 0.1 * jax.random.normal(key, (obs.shape[0], 2))
        return jnp.clip(action, -1.0, 1.0), actor, {}

    def execution_action(self, state, actor, obs, goal, t):
        return self._act(state, obs, goal), actor, {}

    def learn(self, state, episode, key, global_step):
        speed = jnp.clip(state["speed"] + 0.01 * episode.reward.mean(), 0.05, 1.0)
        return {"speed": speed}, {"train/speed": speed}

    def count_nonfinite(self, state):
        return jnp.sum(~jnp.isfinite(state["speed"])).astype(jnp.float32)


def make_toy(cfg, env):
    return ToyAgent(env)


@pytest.fixture
def toy_registered(monkeypatch):
    monkeypatch.setitem(AGENTS, TOY, AgentEntry(make=make_toy, label="Toy"))
    yield TOY


def test_a_registered_agent_trains_evaluates_and_gets_a_table_row(toy_registered, tmp_path):
    cfg = preset("tiny", TOY, num_seeds=2)
    assert cfg.agent.name == TOY and not cfg.agent.safe and not cfg.env.sensors
    run_dir = str(tmp_path / "toy")
    trainer = Trainer(cfg, HostConfig(out_dir=run_dir), log=lambda s: None)
    state, history = trainer.fit()
    assert len(history) == cfg.num_chunks and "train/speed" in history[-1]
    assert json.load(open(os.path.join(run_dir, "config.json")))["agent"]["name"] == TOY

    # eval: the registry's executor for the agent (the policy), written beside the run
    out = evaluate.evaluate_run_dir(run_dir, goals=(0.0, 8.0, 2.3, 1.2), episodes=2)
    assert out["result"]["agent"] == TOY and out["result"]["executor"] == "policy"
    assert os.path.exists(out["png"])

    # Table I: the row of the run, its label from the registry's order and executor
    table = ex.run_table1(
        ex.Table1Config(
            agents=(TOY,), run=(f"{TOY}={run_dir}",), goals=((0.0, 8.0), (2.3, 1.2)),
            episodes_per_goal=2, out_dir=str(tmp_path / "results"),
        ),
        log=lambda s: None,
    )  # fmt: skip
    row = table["table"]["runs"][TOY]
    assert row["executor"] == "policy" and row["agent_trained"] == TOY and row["seeds"] == 2
    assert table["table"]["agents"][TOY]["episodes"] == 2 * 2 * 2  # goals x seeds x episodes
    assert TOY not in table["table"]["paper"]["agents"]  # the paper has no such row
    with open(table["paths"]["md"]) as f:
        assert f"| {TOY} | ours |" in f.read()


def test_registry_facts_are_derived_for_a_new_agent(toy_registered):
    assert registry.agent_names()[-1] == TOY
    assert registry.row_checkpoints(TOY) == (TOY,)
    assert TOY not in registry.tree_agents() and TOY not in registry.shipped_agents()
    assert registry.table_order(["zzz", TOY, registry.default_agent()]) == [
        registry.default_agent(),
        TOY,
        "zzz",
    ]
    with pytest.raises(ValueError, match="Fig. 3 tree executes"):
        registry.check_tree_agent(TOY)
    moved = with_agent(preset("tiny"), TOY)
    assert moved.agent.name == TOY and moved.agent.safe is False


def test_register_refuses_bad_entries(monkeypatch):
    monkeypatch.setattr(registry, "AGENTS", dict(AGENTS))
    with pytest.raises(ValueError, match="already registered"):
        registry.register(registry.default_agent(), AgentEntry(make=make_toy, label="x"))
    with pytest.raises(ValueError, match="unknown agents"):
        registry.register("other", AgentEntry(make=make_toy, label="x", row_from="nobody"))
    with pytest.raises(ValueError, match="identifiers"):
        registry.register("not a name", AgentEntry(make=make_toy, label="x"))
    with pytest.raises(ValueError, match="executor"):
        AgentEntry(make=make_toy, label="x", executor="planner")
    with pytest.raises(ValueError, match="module:function"):
        AgentEntry(make="no_colon", label="x")
    registry.register("other", AgentEntry(make=make_toy, label="Other"))
    assert registry.AGENTS["other"].label == "Other"
