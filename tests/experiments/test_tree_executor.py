"""The EBT row's executor, `ebt_jax.agents.ebt.evaluate_tree`, on the tiny higl_safe run."""

import jax
import numpy as np
import pytest

from ebt_jax import evaluate
from ebt_jax.agents import ebt
from ebt_jax.results import experiments as ex

GOALS = np.asarray(((0.0, 8.0), (2.3, 1.2)), np.float32)


@pytest.fixture(scope="module")
def safe_run(tiny_table1):
    return ex.load_run(tiny_table1["table"]["runs"]["higl_safe"]["run_dir"])


def test_report_has_the_policy_executors_contract(safe_run):
    tree = ebt.evaluate_tree(safe_run.trainer, safe_run.state, GOALS, episodes=3, seed=5)
    policy = evaluate.evaluate_trainer(safe_run.trainer, safe_run.state, GOALS, episodes=3, seed=5)
    for n in ("success", "violations", "steps"):
        assert tree[n].shape == policy[n].shape == (2, 2, 3)
    np.testing.assert_array_equal(tree["goals"], GOALS)
    T = safe_run.trainer.cfg.env.episode_length
    # 0 steps: the episode started within the success radius (Done? holds at the first tick)
    assert np.all((tree["steps"] >= 0) & (tree["steps"] <= T))
    assert set(np.unique(tree["success"])) <= {0.0, 1.0}
    assert np.all(tree["violations"] <= tree["steps"])
    # an unsuccessful episode ran the whole episode; a successful one ended early or at T
    assert np.all(tree["steps"][tree["success"] == 0] == T)
    # every step needs at least one tick; nothing is lost at the tick cap
    assert np.all(tree["ticks"] >= tree["steps"]) and not np.any(tree["stalls"])
    again = ebt.evaluate_tree(safe_run.trainer, safe_run.state, GOALS, episodes=3, seed=5)
    for n in ("success", "violations", "steps", "ticks"):
        np.testing.assert_array_equal(tree[n], again[n])


def test_the_goal_alone_as_landmark_path_is_the_policy_row(safe_run):
    """With no coverage landmarks the tree's landmark path is the goal alone: it then executes
    HIGL's evaluation, episode for episode (the same start states: docs/design.md#agents)."""
    trainer = safe_run.trainer
    tree = ebt.evaluate_tree(trainer, safe_run.state, GOALS, episodes=4, seed=9, num_landmarks=0)
    policy = evaluate.evaluate_trainer(trainer, safe_run.state, GOALS, episodes=4, seed=9)
    for n in ("success", "violations", "steps"):
        np.testing.assert_array_equal(tree[n], policy[n])


def test_tree_refuses_a_higl_run_and_bad_goals_before_compiling(tiny_table1, monkeypatch):
    higl = ex.load_run(tiny_table1["table"]["runs"]["higl"]["run_dir"])
    safe = ex.load_run(tiny_table1["table"]["runs"]["higl_safe"]["run_dir"])

    def no_compile(*a, **k):
        raise AssertionError("compiled before refusing")

    monkeypatch.setattr(jax, "jit", no_compile)
    monkeypatch.setattr(ebt.evaluate, "run", no_compile)
    with pytest.raises(ValueError, match="tree executes higl_safe or ebt checkpoints"):
        ebt.evaluate_tree(higl.trainer, higl.state, GOALS, episodes=2)
    with pytest.raises(ValueError, match="goal"):
        ebt.evaluate_tree(safe.trainer, safe.state, [(2.0, 4.0)], episodes=2)  # inside a wall
    with pytest.raises(ValueError, match="goal"):
        ebt.evaluate_tree(safe.trainer, safe.state, [(50.0, 0.0)], episodes=2)  # out of bounds
    with pytest.raises(ValueError, match="episodes"):
        ebt.evaluate_tree(safe.trainer, safe.state, GOALS, episodes=0)
    with pytest.raises(ValueError, match="num_landmarks"):
        ebt.evaluate_tree(safe.trainer, safe.state, GOALS, episodes=2, num_landmarks=99)
