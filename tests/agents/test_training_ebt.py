"""The training EBT (docs/design.md#agents): training through the tree equals the plain
higl_safe loop, and its learning leaves are real conditionals under the trainer's seed vmap."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.extend import core as jcore

from ebt_jax.agents import make_agent
from ebt_jax.agents.ebt.training import EBTTrainingAgent
from ebt_jax.train import Trainer, preset
from ebt_jax.train.program import make_env, make_train

SEEDS = 2


def _cfg(agent: str):
    """The tiny preset as the trainer runs it (200-step chunks of two episode rounds of 2 envs x
    50 steps; the planner starts at step 200, the adjacency retrains every 400 steps): the
    trainings of the Table I, explain and migrate tests compile the same higl_safe chunk."""
    return preset("tiny", agent, num_seeds=SEEDS)


def _two_chunks(agent: str):
    """The trainer's own compiled chunk, run twice: chunk 0 has one round before the planner
    starts and one with it, chunk 1 has the planner throughout and one adjacency retraining."""
    trainer = Trainer(_cfg(agent), log=lambda s: None)
    ts = trainer.init_state()
    keys = jax.device_get(ts.key)
    metrics = []
    for chunk in range(2):
        ts, m = trainer._run_chunk(ts, jnp.int32(chunk))
        metrics.append(jax.device_get(m))
    return jax.device_get(ts), metrics, keys


def _eval_key(cfg, key, chunk: int):
    """The evaluation key of chunk ``chunk`` of a seed whose run key starts at ``key`` (the
    program's splits: three per episode, then one for the evaluation)."""
    for _chunk in range(chunk + 1):
        for _ in range(cfg.chunk_episodes):
            key = jax.random.split(key, 3)[0]
        key, k_eval = jax.random.split(key)
    return k_eval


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
    after two chunks (vmapped over seeds, as the trainer runs them), to float tolerance (the two
    programs compile to different fusions; on an AMD EPYC one value of 64 differed by 3.7e-9),
    and the trace says which learning leaves ran."""
    ts_h, m_h, _ = _two_chunks("higl_safe")
    ts_e, m_e, keys = _two_chunks("ebt")
    leaves_h, tree_h = jax.tree.flatten(ts_h)
    leaves_e, tree_e = jax.tree.flatten(ts_e)
    assert tree_h == tree_e
    for a, b in zip(leaves_h, leaves_e, strict=True):
        a, b = np.asarray(a), np.asarray(b)
        if np.issubdtype(a.dtype, np.floating):
            np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6)
        else:  # counters, indices, flags: exactly
            np.testing.assert_array_equal(b, a)
    # chunk means over each chunk's two episode rounds: which leaves ran in which chunk
    every_round = {"StoreEpisode": 1.0, "UpdateNovelty": 1.0, "UpdateLowAndRND": 1.0,
                   "AddTrajectories": 1.0}  # fmt: skip
    expected = [
        {
            **every_round,
            "UpdateHighNoPlanner": 0.5,  # round 1 (global step 100 < planner_start_step)
            "UpdateHighWithLandmarks": 0.5,  # round 2
            "RetrainAdjacency": 0.0,
        },
        {
            **every_round,
            "UpdateHighNoPlanner": 0.0,
            "UpdateHighWithLandmarks": 1.0,
            "RetrainAdjacency": 0.5,  # round 2 reaches adj_every_steps (400)
        },
    ]
    for chunk, (mh, me, want) in enumerate(zip(m_h, m_e, expected, strict=True)):
        assert set(mh) < set(me)
        for name in (n for n in mh if not n.startswith("eval/")):  # the tree evaluates the EBT
            np.testing.assert_allclose(
                np.asarray(me[name]), np.asarray(mh[name]), rtol=1e-5, atol=1e-6,
                err_msg=f"chunk {chunk}: {name}",
            )  # fmt: skip
        ran = {n[len("tree/") :]: np.asarray(v) for n, v in me.items() if n.startswith("tree/")}
        if chunk == 1:  # the EBT's evaluation is the Fig. 3 tree's, on the seed's components
            _check_tree_evaluation(ts_e, me, keys)
        assert set(ran) == set(want)
        for name, value in want.items():
            np.testing.assert_array_equal(
                ran[name], np.full((SEEDS,), value), err_msg=f"chunk {chunk}: {name}"
            )


def _check_tree_evaluation(ts, metrics, keys):
    from ebt_jax.agents.ebt.components import from_higl_replay
    from ebt_jax.agents.ebt.execute import execute_tree

    cfg = _cfg("ebt")
    env = make_env(cfg)
    agent = make_agent(cfg, env)
    for s in range(SEEDS):
        k_landmarks, k_episodes = jax.random.split(_eval_key(cfg, keys[s], 1))
        state = jax.tree.map(lambda x, s=s: x[s], ts.agent)
        components = from_higl_replay(agent, state, k_landmarks)
        goal = jnp.asarray(cfg.env.eval_goal, jnp.float32)
        ex = jax.jit(execute_tree, static_argnums=(1, 4))(
            components, env, goal, k_episodes, cfg.eval_episodes
        )
        for name in ("success", "violations", "steps"):
            np.testing.assert_allclose(
                metrics[f"eval/{name}"][s], np.mean(np.asarray(ex.stats[name])), rtol=1e-5
            )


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
