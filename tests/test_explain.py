"""Explanations (docs/design.md#evaluation): records agree with the env, segments cover every step once, files."""

import json
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _pictures import assert_episode_drawn

from ebt_jax import explain as ex_mod
from ebt_jax.agents.ebt import execute
from ebt_jax.agents.ebt.scripted import scripted_components
from ebt_jax.envs import PointMaze

U_LANDMARKS = [(4.0, 0.0), (8.0, 0.0), (8.0, 4.0), (8.0, 8.0), (4.0, 8.0)]


@pytest.fixture(scope="module")
def env():
    return PointMaze(backend="kinematic", sensors=True, episode_length=150)


def _read(path):
    with open(path) as f:
        return [json.loads(line) for line in f]


def _covered(summary: str) -> list[int]:
    steps = []
    for line in summary.splitlines():
        m = re.match(r"steps? (\d+)(?:–(\d+))?:", line)
        if m:
            first = int(m.group(1))
            last = int(m.group(2) or first)
            steps.extend(range(first, last + 1))
    return steps


@pytest.mark.parametrize("executor", ["tree", "policy"])
def test_explanation_agrees_with_the_env_trajectory(env, tmp_path, executor):
    comp = scripted_components(env, U_LANDMARKS)
    key = jax.random.PRNGKey(7)
    summary = ex_mod.explain(comp, env, (0.0, 8.0), key, str(tmp_path), executor=executor)
    records = _read(tmp_path / "records.jsonl")
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert len(records) == int(stats["steps"]) > 0
    assert [r["step"] for r in records] == list(range(len(records)))
    # replay the recorded actions from the same reset: same positions and violations
    s = env.reset(jax.random.split(key, 1)[0], goal=jnp.array([0.0, 8.0]))
    step = jax.jit(env.step)
    violations = 0
    for r in records:
        np.testing.assert_allclose(r["xy"], s.obs[:2], atol=1e-5)
        s = step(s, jnp.asarray(r["action"], jnp.float32))
        np.testing.assert_allclose(r["next_xy"], s.obs[:2], atol=1e-5)
        assert r["violation"] == int(s.metrics["safety/violations"])
        violations += r["violation"]
    assert violations == stats["violations"]
    # every step in exactly one segment
    assert sorted(_covered(summary)) == list(range(len(records)))
    assert_episode_drawn(tmp_path / "episode.png", env.maze, records, executor, comp.k, (0.0, 8.0))
    tree_fields = {"landmark", "active_leaf", "statuses"}
    if executor == "tree":
        assert stats["success"] == 1.0
        assert tree_fields <= set(records[0])
        assert set(records[0]["statuses"]) == set(execute.node_names())
        assert all(r["active_leaf"] == "SafeMoveTo" for r in records)
        assert "GetLk chose landmark 1" in summary and "Done? succeeded" in summary
        trees = (tmp_path / "trees.txt").read_text()
        assert "--> SafeMoveTo [*]" in trees and "--> CompLkGraph [✓]" in trees
        assert "SafeMoveTo" in (tmp_path / "trees_py_trees.txt").read_text()
    else:
        assert not tree_fields & set(records[0])
        assert not (tmp_path / "trees.txt").exists()


def test_segments_split_at_landmark_switches():
    def rec(leaves, lk):
        return {"leaves": leaves, "landmark": {"index": lk, "is_goal": lk == 2}, "violation": 0}

    move = ["SafeMoveTo"]
    records = [rec(["CompLkGraph", "SafeGetSG", *move], 0), rec(move, 0), rec(move, 0)]
    records += [rec(["GetLk", "SafeGetSG", *move], 2), rec(move, 2)]
    segs = ex_mod.segments(records, num_nodes=3)
    assert [(s.first, s.last) for s in segs] == [(0, 0), (1, 2), (3, 3), (4, 4)]
    assert "GetLk chose the goal" in segs[2].text
    assert segs[1].text == "following landmark 0 via SafeGetSG → SafeMoveTo"


@pytest.mark.parametrize("goal", [(2.0, 4.0), (-5.0, 0.0), (1.0, 2.0, 3.0)])
def test_bad_goal_is_an_error_before_anything_compiles(env, tmp_path, monkeypatch, goal):
    def no_compile(*a, **k):
        raise AssertionError("compiled before checking the goal")

    monkeypatch.setattr(execute, "_run_jit", no_compile)
    comp = scripted_components(env, U_LANDMARKS)
    with pytest.raises(ValueError, match="inside a wall|outside the maze|one \\(x, y\\) point"):
        ex_mod.explain(comp, env, goal, jax.random.PRNGKey(0), str(tmp_path / "out"))
    assert not (tmp_path / "out").exists()
