"""The training EBT (SPEC §E, issue 12 must-hold 2): training through the tree equals the plain
higl_safe loop, and its learning leaves are real conditionals under the trainer's seed vmap."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.extend import core as jcore

from ebt_jax.agents import make_agent
from ebt_jax.agents.ebt.training import EBTTrainingAgent
from ebt_jax.train import preset
from ebt_jax.train.program import make_env, make_train

SEEDS = 2


def _cfg(agent: str):
    """Tiny preset, one chunk of two episodes (100 env steps each): the first before the planner
    starts and before any adjacency retraining, the second with the planner and a retraining."""
    cfg = preset("tiny", agent, num_seeds=SEEDS, total_steps=200, eval_every_steps=200)
    return dataclasses.replace(
        cfg,
        agent=dataclasses.replace(cfg.agent, planner_start_step=200, adj_every_steps=200),
    )


def _one_chunk(agent: str):
    prog = make_train(_cfg(agent))
    ts = jax.jit(jax.vmap(prog.init))(jax.random.split(jax.random.PRNGKey(3), SEEDS))
    run = jax.jit(jax.vmap(prog.run_chunk, in_axes=(0, None)))
    return run(ts, jnp.int32(0))


def test_ebt_is_the_training_tree_agent_with_safe_defaults():
    cfg = _cfg("ebt")
    assert cfg.agent.safe and cfg.agent.landmark_clearance == 0.5 and cfg.env.sensors
    ebt = make_agent(cfg, make_env(cfg))
    assert isinstance(ebt, EBTTrainingAgent)
    assert list(ebt.program.node_names) == [
        "EpisodeEnd",
        "StoreEpisode",
        "UpdateNovelty",
        "UpdateLowAndRND",
        "HighLevel",
        "PlannerHigh",
        "PlannerOn?",
        "UpdateHighWithLandmarks",
        "UpdateHighNoPlanner",
        "AddTrajectories",
        "Adjacency",
        "NotAdjacencyTime?",
        "RetrainAdjacency",
    ]
    assert ebt.actions == (
        "StoreEpisode",
        "UpdateNovelty",
        "UpdateLowAndRND",
        "UpdateHighWithLandmarks",
        "UpdateHighNoPlanner",
        "AddTrajectories",
        "RetrainAdjacency",
    )


def test_training_through_the_tree_equals_higl_safe():
    """Same seed and config: the same parameters, optimizer states, replay buffers and metrics
    after one chunk (vmapped over seeds, as the trainer runs it), to float tolerance (the two
    programs compile to different fusions; on an AMD EPYC one value of 64 differed by 3.7e-9),
    and the trace says which learning leaves ran."""
    ts_h, m_h = _one_chunk("higl_safe")
    ts_e, m_e = _one_chunk("ebt")
    leaves_h, tree_h = jax.tree.flatten(ts_h)
    leaves_e, tree_e = jax.tree.flatten(ts_e)
    assert tree_h == tree_e
    for a, b in zip(leaves_h, leaves_e, strict=True):
        a, b = np.asarray(a), np.asarray(b)
        if np.issubdtype(a.dtype, np.floating):
            np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6)
        else:  # counters, indices, flags: exactly
            np.testing.assert_array_equal(b, a)
    assert set(m_h) < set(m_e)
    for name in m_h:
        np.testing.assert_allclose(
            np.asarray(m_e[name]), np.asarray(m_h[name]), rtol=1e-5, atol=1e-6, err_msg=name
        )
    # chunk means over the two episodes: which leaves ran in this chunk
    ran = {n[len("tree/") :]: np.asarray(v) for n, v in m_e.items() if n.startswith("tree/")}
    expected = {
        "StoreEpisode": 1.0,
        "UpdateNovelty": 1.0,
        "UpdateLowAndRND": 1.0,
        "UpdateHighNoPlanner": 0.5,  # episode 1 (global step 100 < planner_start_step)
        "UpdateHighWithLandmarks": 0.5,  # episode 2
        "AddTrajectories": 1.0,
        "RetrainAdjacency": 0.5,  # episode 2 crosses adj_every_steps
    }
    assert set(ran) == set(expected)
    for name, value in expected.items():
        np.testing.assert_array_equal(ran[name], np.full((SEEDS,), value), err_msg=name)


def _subjaxprs(eqn):
    for v in eqn.params.values():
        for x in v if isinstance(v, tuple | list) else (v,):
            if isinstance(x, jcore.ClosedJaxpr):
                yield x.jaxpr
            elif isinstance(x, jcore.Jaxpr):
                yield x


def _loops(jaxpr, scope: str, conds=()) -> list[tuple]:
    """For every scan/while under named scope ``scope``: the enclosing conds' predicates, as
    True when the predicate is a traced value (a real branch), False when a literal."""
    out = []
    for e in jaxpr.eqns:
        if e.primitive.name in ("scan", "while") and scope in str(e.source_info.name_stack):
            out.append(conds)
        inner = conds
        if e.primitive.name == "cond":
            inner = conds + (not isinstance(e.invars[0], jcore.Literal),)
        for sub in _subjaxprs(e):
            out += _loops(sub, scope, inner)
    return out


@pytest.mark.parametrize("batched_step", [False, True])
def test_learning_leaves_are_real_conditionals(batched_step):
    """In the seed-vmapped chunk the adjacency retraining and the planner's high update sit
    inside a `cond` with a traced, unbatched predicate. Negative control: with a batched chunk
    index (so a batched global_step) the same conds become selects and the loops run inline."""
    prog = make_train(_cfg("ebt"))
    ts = jax.eval_shape(jax.vmap(prog.init), jax.random.split(jax.random.PRNGKey(0), SEEDS))
    chunk = jnp.zeros((SEEDS,), jnp.int32) if batched_step else jnp.int32(0)
    in_axes = (0, 0 if batched_step else None)
    jaxpr = jax.make_jaxpr(jax.vmap(prog.run_chunk, in_axes=in_axes))(ts, chunk).jaxpr
    adjacency, planner = _loops(jaxpr, "adjacency"), _loops(jaxpr, "planner")
    assert adjacency and planner
    for loops in (adjacency, planner):
        real = [any(conds) for conds in loops]
        assert all(real) != batched_step and any(real) != batched_step, loops
