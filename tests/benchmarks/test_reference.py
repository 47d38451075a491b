"""benchmarks/reference_pytrees.py: the paper-style stack (py_trees + MuJoCo C + numpy) does the
same work as ebt-jax's tree executor.

- its py_trees tree is the compiled Fig. 3 program, node for node;
- its numpy networks and numpy CompLkGraph equal the JAX ones;
- on a small fixed workload (3 goals x 2 episodes, scripted components, 80-step episodes) on
  MJX it agrees with `ebt.run("tree", ...)` episode by episode: same success, steps, ticks,
  stalls and violations, and positions after every env step within 1e-4 (MuJoCo C float64 vs
  MJX float32; measured ~3e-6). One MJX compile in this module.
- trained-network-shaped components (HIGL 32-32 networks, 20 landmarks) agree on the kinematic
  twin too (MuJoCo C stepping from rest equals the twin's teleport-and-revert).
"""

from __future__ import annotations

import functools
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np
import py_trees
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from benchmarks import reference_pytrees as ref  # noqa: E402
from benchmarks.ebt import components_for  # noqa: E402
from ebt_jax import bt  # noqa: E402
from ebt_jax.agents import ebt  # noqa: E402
from ebt_jax.agents.ebt import tree as ebt_tree  # noqa: E402
from ebt_jax.agents.ebt.scripted import scripted_components  # noqa: E402
from ebt_jax.envs import PointMaze  # noqa: E402

U_LANDMARKS = [(4.0, 0.0), (8.0, 0.0), (8.0, 4.0), (8.0, 8.0), (4.0, 8.0)]
# (0, 8) needs ~100 steps round the U: it fails within 80; the other two succeed.
GOALS = [(0.0, 8.0), (8.0, 8.0), (8.0, 2.0)]
EPISODES, LENGTH, TOL = 2, 80, 1e-4


@functools.cache
def _higl_env_comp():
    env = PointMaze(backend="kinematic", sensors=True, episode_length=30)
    return env, components_for(env, (32, 32))


def _compare(ex, out, tol):
    """Per-episode equality of the executor's Execution and the reference's results."""
    for e, r in enumerate(out):
        assert r["success"] == ex.stats["success"][e], e
        assert r["steps"] == ex.stats["steps"][e], e
        assert r["ticks"] == ex.stats["ticks"][e], e
        assert r["stalls"] == ex.stats["stalls"][e], e
        assert r["violations"] == ex.stats["violations"][e], e
        xy = ex.records.next_xy[e][ex.records.valid[e]]
        assert xy.shape == r["xy"].shape
        np.testing.assert_allclose(r["xy"], xy, atol=tol, rtol=0)


def _shape(n):
    """(name, kind, memory, children) of a py_trees subtree."""
    if isinstance(n, py_trees.composites.Composite):
        kind = type(n).__name__
        return (n.name, kind, getattr(n, "memory", None), [_shape(c) for c in n.children])
    return (n.name, "leaf", None, [])


def _fig3_by_hand() -> py_trees.behaviour.Behaviour:
    """The paper's Fig. 3 written directly in py_trees (Sec. IV-B), independent of ebt-jax."""
    leaf = py_trees.behaviours.Dummy
    seq, sel = py_trees.composites.Sequence, py_trees.composites.Selector
    follow = seq(
        "FollowLk",
        memory=True,
        children=[
            sel("EnsureSG", memory=False, children=[leaf("NotReadyForSG?"), leaf("SafeGetSG")]),
            leaf("SafeMoveTo"),
        ],
    )
    # GetLk replans when the landmark is reached or cannot be reached (no progress towards it)
    done = sel("LkDone", memory=False, children=[leaf("LkClose?"), leaf("LkUnreachable?")])
    switch = seq("SwitchLk", memory=True, children=[done, leaf("GetLk")])
    navigate = sel("Navigate", memory=False, children=[switch, follow])
    return seq(
        "root",
        memory=True,
        children=[
            sel("EnsureLkGraph", memory=False, children=[leaf("LkGraph?"), leaf("CompLkGraph")]),
            sel("ReachGoal", memory=False, children=[leaf("Done?"), navigate]),
        ],
    )


def test_py_trees_tree_is_fig3_built_by_hand():
    comp, env = _scripted_kin()
    episode = ref.ReferenceEpisode(ref.NumpyComponents.from_components(comp, env), env)
    fig3 = _shape(_fig3_by_hand())
    # the reference's tree, and the py_trees conversion of the compiled program, are Fig. 3
    assert _shape(episode.root) == fig3
    assert _shape(bt.to_py_trees(ebt.execute.display_program())) == fig3
    leaves = {n.name for n in episode.root.iterate() if isinstance(n, ref._Leaf)}
    assert leaves == set(ebt.CONDITIONS + ebt.ACTIONS)
    # a tree that differs in one memory flag is told apart
    wrong = _fig3_by_hand()
    wrong.children[1].children[1].children[0].memory = False
    assert _shape(wrong) != fig3


@functools.cache
def _scripted_kin():
    env = PointMaze(backend="kinematic", sensors=True, episode_length=LENGTH)
    return scripted_components(env, U_LANDMARKS), env


def test_numpy_networks_equal_the_jax_ones():
    env, comp = _higl_env_comp()
    nc = ref.NumpyComponents.from_components(comp, env)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(64, env.observation_size)).astype(np.float32)
    g = (5 * rng.normal(size=(64, 2))).astype(np.float32)
    np.testing.assert_allclose(nc.low_action(obs, g), comp.low_action(obs, g), atol=1e-5)
    np.testing.assert_allclose(nc.subgoal(obs, g), comp.subgoal(obs, g), atol=1e-4)
    np.testing.assert_allclose(
        nc.pair_value(obs, obs[:, :2], g), comp.pair_value(obs, obs[:, :2], g), atol=1e-5
    )
    # the masking matters: changing the masked xy dims changes nothing of the low level
    shifted = obs.copy()
    shifted[:, :2] += 3.0
    np.testing.assert_array_equal(nc.low_action(shifted, g), nc.low_action(obs, g))


@pytest.mark.parametrize("which", ["scripted", "higl"])
def test_numpy_comp_lk_graph_equals_ebt_jax(which):
    if which == "scripted":
        comp, env = _scripted_kin()
    else:
        env, comp = _higl_env_comp()
    nc = ref.NumpyComponents.from_components(comp, env)
    graph = jax.jit(ebt_tree.comp_lk_graph)
    for seed, goal in enumerate(GOALS + [(9.5, 9.5), (-1.0, 7.0)]):
        s0 = env.reset(jax.random.PRNGKey(seed), goal=jnp.asarray(goal))
        b = graph(comp, ebt_tree.init_blackboard(comp, s0))
        nodes, succ, first, to_goal = ref.comp_lk_graph_np(
            nc, np.asarray(goal, np.float32), np.asarray(s0.obs)
        )
        np.testing.assert_array_equal(nodes, np.asarray(b.nodes))
        np.testing.assert_array_equal(succ, np.asarray(b.successor))
        assert first == int(b.landmark)
        np.testing.assert_allclose(to_goal, np.asarray(b.to_goal), rtol=1e-6)


def test_unknown_components_are_refused():
    comp, env = _scripted_kin()
    other = comp.replace(low_action_fn=lambda p, o, s: s)
    with pytest.raises(ValueError, match="no numpy twin"):
        ref.NumpyComponents.from_components(other, env)


def test_reference_agrees_with_tree_executor_on_mjx():
    # a pure-MJX physics variant: MuJoCo C steps the same MJCF the same way
    env = PointMaze(backend="mjx", sensors=True, episode_length=LENGTH, physics="merged")
    comp = scripted_components(env, U_LANDMARKS)
    successes = []
    for i, goal in enumerate(GOALS):
        key = jax.random.PRNGKey(10 + i)
        ex = jax.device_get(ebt.run("tree", comp, env, goal, key, EPISODES, record=True))
        out, _ = ref.run_reference(comp, env, goal, key, EPISODES)
        _compare(ex, out, TOL)
        successes += [r["success"] for r in out]
    # the workload is not trivial: some episodes succeed, some do not
    assert 0 < sum(successes) < len(successes)


def test_reference_agrees_with_higl_networks_on_the_kinematic_twin():
    env, comp = _higl_env_comp()
    for i, goal in enumerate(GOALS):
        key = jax.random.PRNGKey(20 + i)
        ex = jax.device_get(ebt.run("tree", comp, env, goal, key, EPISODES, record=True))
        out, _ = ref.run_reference(comp, env, goal, key, EPISODES)
        # numpy float32 networks and XLA round differently; through GetLk's replanning values of
        # untrained networks positions drift apart by about 1e-3 in 30 steps (every success,
        # step, tick, stall and violation still agrees)
        _compare(ex, out, 5e-3)
