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
from ebt_jax.agents.ebt.shield import ShieldConfig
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
        assert "GetLk SUCCESS, chose landmark 1" in summary and "Done? SUCCESS" in summary
        # py_trees' convention: a node the acting tick did not tick is INVALID in its snapshot
        for r in records:
            acting = r["ticks"][-1]
            assert {n for n, st in r["statuses"].items() if st != "INVALID"} <= set(acting)
            assert all(r["statuses"][n] == st for n, st in acting.items())
        assert records[1]["statuses"]["SafeGetSG"] == "INVALID"  # only SafeMoveTo acted then
        trees = (tmp_path / "trees.txt").read_text()
        assert "--> SafeMoveTo [*]" in trees and "--> CompLkGraph [✓]" in trees
        assert "SafeMoveTo" in (tmp_path / "trees_py_trees.txt").read_text()
    else:
        assert not tree_fields & set(records[0])
        assert not (tmp_path / "trees.txt").exists()


def _check_sentences(records: list[dict], summary: str) -> None:
    """Every sentence of a tree summary, re-derived from the records alone."""
    lines = summary.splitlines()
    # the summary is a function of the records
    assert summary == ex_mod.summarize(records, "tree")
    steps = len(records)
    viol = sum(r["violation"] for r in records)
    done = any(t.get("Done?") == "SUCCESS" for t in records[-1]["end_ticks"])
    verdict = "reached the goal" if done else "did not reach the goal"
    assert lines[0].endswith(f"{verdict} in {steps} steps, {viol} safety violations")
    for line in lines[1:-1]:
        m = re.match(r"steps? (\d+)(?:–(\d+))?: (.*)", line)
        first, last, text = int(m.group(1)), int(m.group(2) or m.group(1)), m.group(3)
        run = records[first : last + 1]
        if text.startswith("towards"):
            lk = re.match(r"towards (the goal|landmark (\d+)):", text)
            for r in run:  # one landmark followed, no planning tick, SafeMoveTo in the last tick
                assert (
                    r["landmark"]["is_goal"]
                    if lk.group(2) is None
                    else (r["landmark"]["index"] == int(lk.group(2)))
                )
                assert not {"GetLk", "CompLkGraph"} & set(r["leaves"])
            n = re.search(r"SafeMoveTo ticked (\d+) times", text)
            assert int(n.group(1)) == len(run)
            running = sum(r["ticks"][-1]["SafeMoveTo"] == "RUNNING" for r in run)
            assert (f"RUNNING {running}" in text) == (running > 0)
            sg = [r["step"] for r in run if "SafeGetSG" in r["ticks"][-1]]
            if sg:
                assert re.search(r"SafeGetSG at steps? ([\d, ]+)", text).group(
                    1
                ).strip() == ", ".join(map(str, sg))
                assert all(records[s]["ticks"][-1]["NotReadyForSG?"] == "FAILURE" for s in sg)
            else:
                assert "SafeGetSG" not in text
            d = re.search(r"distance to it ([\d.]+) → ([\d.]+)", text)
            assert float(d.group(1)) == pytest.approx(run[0]["blackboard"]["dist"], abs=0.006)
            assert float(d.group(2)) == pytest.approx(run[-1]["blackboard"]["dist"], abs=0.006)
        else:  # a planning step
            assert first == last
            r = records[first]
            planning = [t for t in r["ticks"] if {"GetLk", "CompLkGraph"} & set(t)][0]
            ticks = {**r["ticks"][-1], **planning}  # the planning tick's statuses first
            if "CompLkGraph" in text:
                assert ticks["LkGraph?"] == "FAILURE" and ticks["CompLkGraph"] == "SUCCESS"
                assert f"a graph of {r['graph']['nodes']} nodes" in text
            if "GetLk" in text:
                prev = records[first - 1]
                assert ticks["GetLk"] == "SUCCESS"
                if "LkClose? SUCCESS" in text:
                    d = np.linalg.norm(np.subtract(r["xy"], prev["landmark"]["xy"]))
                    assert d < execute.ExecConfig().lk_close
                else:
                    assert ticks["LkClose?"] == "FAILURE" and ticks["LkUnreachable?"] == "SUCCESS"
                    assert f"for {prev['blackboard']['stalled']} moves" in text
                chosen = re.search(r"(?:chose|kept) (the goal|landmark (\d+))", text)
                assert (
                    r["landmark"]["is_goal"]
                    if chosen.group(2) is None
                    else (r["landmark"]["index"] == int(chosen.group(2)))
                )
            path = re.search(r"planned path ([\d → ]+)", text).group(1).strip()
            assert path == " → ".join(map(str, r["graph"]["planned_path"]))
            for leaf, status in re.findall(
                r"(SafeGetSG|SafeMoveTo) (RUNNING|SUCCESS|FAILURE)", text
            ):
                assert r["ticks"][-1][leaf] == status
    end = records[-1]["end_ticks"]
    if end:
        for name, status in re.findall(r"(\S+) (SUCCESS|FAILURE|RUNNING)", lines[-1]):
            assert any(t.get(name) == status for t in end)


def test_every_sentence_is_re_derived_from_the_records(env, tmp_path):
    comp = scripted_components(env, U_LANDMARKS)
    summary = ex_mod.explain(comp, env, (0.0, 8.0), jax.random.PRNGKey(7), str(tmp_path))
    records = _read(tmp_path / "records.jsonl")
    assert summary == (tmp_path / "summary.txt").read_text()
    _check_sentences(records, summary)
    # a changed record changes the sentence that reads it
    records[1]["blackboard"]["dist"] += 1.0  # the first step of a run: its sentence reads it
    assert ex_mod.summarize(records, "tree") != summary
    # a controller that cannot move: landmarks given up by LkUnreachable?, the goal not reached
    frozen = comp.replace(low_action_fn=lambda p, obs, sg: jnp.zeros(obs.shape[:-1] + (2,)))
    out = tmp_path / "frozen"
    summary = ex_mod.explain(frozen, env, (0.0, 8.0), jax.random.PRNGKey(7), str(out))
    records = _read(out / "records.jsonl")
    assert "LkUnreachable? SUCCESS" in summary and "did not reach the goal" in summary
    _check_sentences(records, summary)


@pytest.mark.parametrize("goal", [(2.0, 4.0), (-5.0, 0.0), (1.0, 2.0, 3.0)])
def test_bad_goal_is_an_error_before_anything_compiles(env, tmp_path, monkeypatch, goal):
    def no_compile(*a, **k):
        raise AssertionError("compiled before checking the goal")

    monkeypatch.setattr(execute, "_run_jit", no_compile)
    comp = scripted_components(env, U_LANDMARKS)
    with pytest.raises(ValueError, match="inside a wall|outside the maze|one \\(x, y\\) point"):
        ex_mod.explain(comp, env, goal, jax.random.PRNGKey(0), str(tmp_path / "out"))
    assert not (tmp_path / "out").exists()


def test_shield_interventions_are_recorded_and_explained(env, tmp_path):
    comp = scripted_components(env, U_LANDMARKS)
    # a controller that drives into the walls at full speed
    wild = comp.replace(low_action_fn=lambda p, obs, sg: jnp.stack(
        [jnp.ones(obs.shape[:-1]), 0.3 * jnp.sin(7.0 * obs[..., 0] + obs[..., 1])], -1))  # fmt: skip
    config = execute.ExecConfig(shield=ShieldConfig())
    summary = ex_mod.explain(
        wild, env, (0.0, 8.0), jax.random.PRNGKey(3), str(tmp_path), config=config
    )
    records = _read(tmp_path / "records.jsonl")
    cut = [r for r in records if "shield" in r]
    assert cut and sum(r["violation"] for r in records) == 0
    for r in cut:
        sh = r["shield"]
        assert sh["scale"] < 1 and sh["next_clearance"] >= env.config.eps
        assert sh["move_to"] == pytest.approx(sh["scale"] * sh["move_from"], abs=1e-6)
        assert r["action"][0] == pytest.approx(sh["scale"] * np.clip(sh["raw_action"][0], -1, 1))
    # every intervention is named by step in the summary, and no other step is
    named = set()
    for m in re.finditer(r"steps? (\d+)(?:–(\d+))?: the shield shortened", summary):
        named |= set(range(int(m.group(1)), int(m.group(2) or m.group(1)) + 1))
    assert named == {r["step"] for r in cut}
    _check_sentences(records, summary)
