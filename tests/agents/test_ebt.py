"""The Fig. 3 execution EBT: control flow tick by tick, the batched executors, goal checks."""

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ebt_jax import bt
from ebt_jax.agents import agent_config, ebt
from ebt_jax.agents.ebt import demo, execute
from ebt_jax.agents.ebt.scripted import scripted_components
from ebt_jax.agents.higl import make_higl
from ebt_jax.envs import PointMaze
from ebt_jax.train import preset

S = bt.Status
U_LANDMARKS = [(4.0, 0.0), (8.0, 0.0), (8.0, 4.0), (8.0, 8.0), (4.0, 8.0)]


@functools.cache
def _env(episode_length=200):
    return PointMaze(backend="kinematic", sensors=True, episode_length=episode_length)


def _safe_agent(env, **agent_fields):
    """A fresh higl_safe agent (tiny-preset schedule) acting in ``env``, and its state."""
    cfg = preset("tiny", "higl_safe")
    cfg = dataclasses.replace(cfg, agent=agent_config("higl_safe", **agent_fields))
    agent = make_higl(cfg, env)
    return agent, agent.init(jax.random.PRNGKey(0))


# ----- the tree on scripted (stub) leaves, tick by tick ----------------------------------------


def test_fig3_control_flow_on_scripted_leaves_tick_by_tick():
    program = bt.compile(
        ebt.fig3_tree(demo.stub_leaves()), example_blackboard=demo.stub_blackboard()
    )
    idx = {n: program.node_index(n) for n in program.node_names}
    B, ticks = 4, 40
    bbs = jax.vmap(demo.stub_blackboard)(jnp.linspace(0.0, 0.6, B))
    state = jax.vmap(lambda _: bt.init(program))(jnp.arange(B))
    step = jax.jit(lambda s, b: bt.tick_batch(program, s, b))
    prev_status = np.asarray(state.status)
    halted_running_move = done_seen = 0
    graph_ticks = np.zeros(B, int)
    for t in range(ticks):
        root, state, bbs, tr = step(state, bbs)
        st, tk, acted = np.asarray(tr.status), np.asarray(tr.ticked), np.asarray(tr.acted)
        graph_ticks += tk[:, idx["CompLkGraph"]]
        for e in range(B):
            lk_close = tk[e, idx["LkClose?"]] and st[e, idx["LkClose?"]] == S.SUCCESS
            # GetLk exactly when LkClose? holds
            assert tk[e, idx["GetLk"]] == lk_close, (t, e)
            if lk_close:
                # ... and it halts a running SafeMoveTo, and no move happens in that tick
                if prev_status[e, idx["SafeMoveTo"]] == S.RUNNING:
                    assert st[e, idx["SafeMoveTo"]] == S.INVALID
                    halted_running_move += 1
                assert not tk[e, idx["SafeMoveTo"]]
            if tk[e, idx["Done?"]] and st[e, idx["Done?"]] == S.SUCCESS:
                # Done? ends the episode: the tree succeeds without any action
                assert acted[e] == -1 and root[e] == S.SUCCESS
                assert not tk[e, idx["Navigate"]]
                done_seen += 1
            if tk[e, idx["SafeMoveTo"]]:
                assert acted[e] == idx["SafeMoveTo"]
        prev_status = st
    # the graph is built once per episode, on the first tick
    np.testing.assert_array_equal(graph_ticks, np.ones(B))
    assert halted_running_move > 0 and done_seen > 0


# ----- the executor with real leaves over scripted components --------------------------------


@pytest.fixture(scope="module")
def scripted_run():
    env = _env()
    comp = scripted_components(env, U_LANDMARKS)
    ex = ebt.run("tree", comp, env, (0.0, 8.0), jax.random.PRNGKey(0), 3, record=True)
    return env, comp, jax.device_get(ex)


def test_tree_follows_landmarks_and_stops_when_done(scripted_run):
    env, comp, ex = scripted_run
    names = ebt.node_names()
    get_lk, comp_graph = names.index("GetLk"), names.index("CompLkGraph")
    close, lost = names.index("LkClose?"), names.index("LkUnreachable?")
    cfg = ebt.ExecConfig()
    r = ex.records
    nodes = ex.nodes[0]
    unreachable_seen = 0
    for e in range(3):
        valid = r.valid[e]
        n = int(ex.stats["steps"][e])
        assert ex.stats["success"][e] == 1.0 and ex.stats["stalls"][e] == 0
        # one env step per slot until Done?, none after
        assert valid[:n].all() and not valid[n:].any()
        assert r.done[e, n] and not r.done[e, :n].any()
        # the graph is built once, in the first slot
        np.testing.assert_array_equal(np.flatnonzero(r.ticked[e, :, comp_graph]), [0])
        switches = np.flatnonzero(r.ticked[e, :n, get_lk])
        assert len(switches) >= len(U_LANDMARKS) - 1
        # the landmark changes only in slots where GetLk ran
        changed = np.flatnonzero(np.diff(r.landmark[e, :n])) + 1
        assert set(changed) <= set(switches)
        for t in switches:
            prev = int(r.landmark[e, t - 1])
            first = r.tick_status[e, t, 0]  # the tick in which GetLk ran, then the acting tick
            assert r.ticks[e, t] == 2 and first[get_lk] == S.SUCCESS
            if first[close] == S.SUCCESS:  # LkClose?: the agent was close to its landmark
                assert np.linalg.norm(r.xy[e, t] - nodes[prev]) < cfg.lk_close
                assert first[lost] == S.INVALID  # the fallback stopped at its first child
            else:  # LkUnreachable?: no progress towards it for stuck_moves moves
                assert first[lost] == S.SUCCESS and r.stalled[e, t - 1] >= cfg.stuck_moves
                assert np.linalg.norm(r.xy[e, t] - nodes[prev]) >= cfg.lk_close
                unreachable_seen += 1
            # the new landmark is never one the agent is already close to
            assert np.linalg.norm(r.xy[e, t] - nodes[r.landmark[e, t]]) >= cfg.lk_close
        assert r.landmark[e, n - 1] == len(U_LANDMARKS)  # the goal is the last landmark
        assert ex.stats["ticks"][e] == n + len(switches) + 1  # + the Done? tick
        # the acting tick's snapshot: nodes it did not tick are INVALID (py_trees' convention)
        for t in range(n):
            acting = r.tick_status[e, t, r.ticks[e, t] - 1]
            np.testing.assert_array_equal(acting, r.status[e, t])
            assert (acting[~r.tick_ticked[e, t, r.ticks[e, t] - 1]] == S.INVALID).all()
    assert unreachable_seen == 0  # the scripted controller reaches every landmark it picks


def test_unreachable_landmarks_are_given_up_and_not_chosen_again():
    """A controller that cannot move: LkUnreachable? succeeds every stuck_moves moves, GetLk
    blocks the landmark it gave up and picks another from the agent's position, until every
    node is blocked and the goal is kept."""
    env = _env()
    comp = scripted_components(env, U_LANDMARKS)
    frozen = comp.replace(low_action_fn=lambda p, obs, sg: jnp.zeros(obs.shape[:-1] + (2,)))
    cfg = ebt.ExecConfig()
    ex = jax.device_get(
        ebt.run("tree", frozen, env, (0.0, 8.0), jax.random.PRNGKey(0), 2, record=True)
    )
    names = ebt.node_names()
    lost, get_lk = names.index("LkUnreachable?"), names.index("GetLk")
    r = ex.records
    n_nodes = len(U_LANDMARKS) + 1
    for e in range(2):
        switches = np.flatnonzero(r.ticked[e, :, get_lk])
        # every stuck_moves moves (the first landmark chosen at step 0)
        np.testing.assert_array_equal(
            switches[:n_nodes], cfg.stuck_moves * np.arange(1, n_nodes + 1)
        )
        assert all(r.tick_status[e, t, 0, lost] == S.SUCCESS for t in switches)
        chosen = [int(r.landmark[e, 0])] + [int(r.landmark[e, t]) for t in switches]
        # no node chosen twice before all are blocked, then the goal for good
        assert len(set(chosen[:n_nodes])) == n_nodes
        assert set(chosen[n_nodes:]) == {n_nodes - 1}
        assert ex.stats["success"][e] == 0 and ex.stats["stalls"][e] == 0


def test_landmark_to_landmark_values_are_computed_once_per_batch():
    """The critic's landmark -> landmark block (L * L pairs) runs in the first slot only and once
    for the whole batch; GetLk's per-episode values are L + 1 pairs from the agent."""
    L = len(U_LANDMARKS)
    calls = []

    def counted(params, src_obs, src_xy, dst_xy, inner):
        if src_xy.shape[0] == L * L:  # static: the landmark -> landmark block
            jax.debug.callback(lambda x: calls.append(1), src_xy)
        return inner(params, src_obs, src_xy, dst_xy)

    counts = {}
    for length, episodes in ((20, 2), (60, 2), (60, 4)):
        env = _env(length)
        comp = scripted_components(env, U_LANDMARKS)
        comp = comp.replace(pair_value_fn=functools.partial(counted, inner=comp.pair_value_fn))
        calls.clear()
        ex = execute.execute_tree(comp, env, jnp.array([0.0, 8.0]), jax.random.PRNGKey(1), episodes)
        jax.block_until_ready(ex.stats)
        jax.effects_barrier()
        counts[length, episodes] = len(calls)
    # as often in 60 steps as in 20, for 4 episodes as for 2 (a per-episode block would be
    # called once per episode under the batched tick)
    assert counts[20, 2] > 0 and len(set(counts.values())) == 1, counts


# ----- tree vs policy execution and the env trajectory ----------------------------------------


@pytest.fixture(scope="module")
def higl_components():
    env = _env(30)
    agent, state = _safe_agent(env, hidden=(16, 16))
    pool_xy = env.maze.sample_free(jax.random.PRNGKey(1), (100,), 0.0)
    pool = jnp.zeros((100, env.observation_size)).at[:, :2].set(pool_xy)
    landmarks = ebt.coverage_landmarks(pool, env.keeps_delta, jax.random.PRNGKey(2), 20)
    return agent, state, env, landmarks


def test_tree_with_the_goal_alone_acts_exactly_as_the_policy(higl_components):
    agent, state, env, landmarks = higl_components
    goal_only = ebt.from_higl(agent, state, landmarks[:0])
    key = jax.random.PRNGKey(3)
    tree = jax.device_get(ebt.run("tree", goal_only, env, (0.0, 8.0), key, 4, record=True))
    policy = jax.device_get(ebt.run("policy", goal_only, env, (0.0, 8.0), key, 4, record=True))
    assert tree.records.valid.all() and policy.records.valid.all()
    np.testing.assert_array_equal(tree.records.action, policy.records.action)
    np.testing.assert_array_equal(tree.records.xy, policy.records.xy)
    np.testing.assert_array_equal(tree.records.subgoal, policy.records.subgoal)
    for name in ("success", "violations", "steps"):
        np.testing.assert_array_equal(tree.stats[name], policy.stats[name])
    # the same components with 20 coverage landmarks: a graph of 21 nodes per episode
    full = ebt.from_higl(agent, state, landmarks)
    other = jax.device_get(ebt.run("tree", full, env, (0.0, 8.0), key, 4, record=True))
    assert other.nodes.shape == (4, 21, 2)


def test_the_move_deferred_to_the_slot_end_gives_the_same_records(higl_components):
    """ExecConfig.defer_move: SafeMoveTo's move once per slot, for the episodes that moved, over
    the whole batch (the default) or gathered (compact_move; 130 episodes: into 65 or run
    whole), equals the move inside every tick."""
    agent, state, env, landmarks = higl_components
    comp = ebt.from_higl(agent, state, landmarks)
    key, E = jax.random.PRNGKey(5), 130
    assert ebt.ExecConfig().compact(E) == (65,)
    configs = [
        ebt.ExecConfig(),
        ebt.ExecConfig(compact_move=True),
        ebt.ExecConfig(defer_move=False),
    ]
    runs = [
        jax.device_get(ebt.run("tree", comp, env, (0.0, 8.0), key, E, cfg, True)) for cfg in configs
    ]
    deferred, gathered, in_tick = runs
    assert int(np.sum(deferred.records.valid)) > E * 10  # episodes moved, and switched landmark
    assert int(np.sum(deferred.records.ticks > 1)) > 0
    for other in (gathered, in_tick):
        for a, b in zip(jax.tree.leaves(deferred), jax.tree.leaves(other), strict=True):
            np.testing.assert_array_equal(a, b)
    # what lets the executor defer it: nothing ticks after SafeMoveTo in a tick of Fig. 3
    program = execute.fig3_structure()
    assert bt.ends_its_tick(program, "SafeMoveTo", (S.SUCCESS, S.RUNNING))


@pytest.mark.parametrize("executor", ["tree", "policy"])
def test_records_agree_with_the_env_trajectory(executor):
    env = _env(120)
    comp = scripted_components(env, U_LANDMARKS)
    key = jax.random.PRNGKey(4)
    ex = jax.device_get(ebt.run(executor, comp, env, (0.0, 8.0), key, 2, record=True))
    states = jax.vmap(lambda kk: env.reset(kk, goal=jnp.array([0.0, 8.0])))(
        jax.random.split(key, 2)
    )
    step = jax.jit(env.step)
    for e in range(2):
        s = jax.tree.map(lambda x, e=e: x[e], states)
        violations = 0.0
        valid = np.flatnonzero(ex.records.valid[e])
        assert len(valid) == int(ex.stats["steps"][e])
        for t in valid:
            np.testing.assert_allclose(ex.records.xy[e, t], s.obs[:2], atol=1e-5)
            s = step(s, jnp.asarray(ex.records.action[e, t]))
            np.testing.assert_allclose(ex.records.next_xy[e, t], s.obs[:2], atol=1e-5)
            assert ex.records.violation[e, t] == s.metrics["safety/violations"]
            violations += float(s.metrics["safety/violations"])
        assert violations == ex.stats["violations"][e]


@pytest.mark.parametrize("executor", ["tree", "policy"])
def test_goals_in_one_batch_run_as_each_goal_alone(higl_components, executor):
    """Episodes of two goals in one batch (one goal per episode, the same starts) give each
    goal's episodes as its own batch gives them: statistics and records, step by step."""
    agent, state, env, landmarks = higl_components
    comp = ebt.from_higl(agent, state, landmarks)
    goals, E = np.array([[0.0, 8.0], [8.0, 8.0]], np.float32), 3
    keys = jax.random.split(jax.random.PRNGKey(6), E)
    alone = [jax.device_get(ebt.run(executor, comp, env, g, keys, E, record=True)) for g in goals]
    both = jax.device_get(
        ebt.run(executor, comp, env, np.repeat(goals, E, 0), jnp.tile(keys, (2, 1)), 2 * E,
                record=True)
    )  # fmt: skip
    for g in range(2):
        part = jax.tree.map(lambda x, g=g: x[g * E : (g + 1) * E], both)
        for a, b in zip(jax.tree.leaves(alone[g]), jax.tree.leaves(part), strict=True):
            np.testing.assert_allclose(a, b, atol=1e-5)
    assert not np.array_equal(alone[0].records.xy, alone[1].records.xy)  # the goals differ


# ----- input checks ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "goal, message", [((2.0, 4.0), "inside a wall"), ((20.0, 1.0), "outside the maze")]
)
def test_bad_goal_is_refused_before_compiling(monkeypatch, goal, message):
    env = _env()
    comp = scripted_components(env, U_LANDMARKS)

    def no_compile(*a, **k):
        raise AssertionError("compiled before checking the goal")

    monkeypatch.setattr(execute, "_run_jit", no_compile)
    with pytest.raises(ValueError, match=message):
        ebt.run("tree", comp, env, goal, jax.random.PRNGKey(0), 2)
    with pytest.raises(ValueError, match=message):  # one bad goal among per-episode goals
        ebt.run("policy", comp, env, [(0.0, 8.0), goal], jax.random.PRNGKey(0), 2)
    with pytest.raises(ValueError, match="one per episode"):
        ebt.run("tree", comp, env, [(0.0, 8.0)] * 3, jax.random.PRNGKey(0), 2)
    with pytest.raises(ValueError, match="unknown executor"):
        ebt.run("trees", comp, env, (0.0, 8.0), jax.random.PRNGKey(0), 2)


def test_gathered_sub_batches_halve_from_the_fraction_down_to_the_minimum():
    cfg = ebt.ExecConfig(compact_fraction=0.5, compact_min=64)
    assert cfg.compact(2500) == (78, 156, 312, 625, 1250)
    assert cfg.compact(100) is None  # 50 < compact_min: the whole batch, always
    assert ebt.ExecConfig(compact_fraction=0.0).compact(2500) is None
    assert ebt.ExecConfig(compact_fraction=1.0, compact_min=1).compact(4) == (1, 2)
    with pytest.raises(ValueError, match="compact_min must be >= 1"):
        ebt.ExecConfig(compact_min=0)


def test_components_reject_bad_landmarks():
    env = _env()
    agent, state = _safe_agent(env, hidden=(8,))
    with pytest.raises(ValueError, match=r"\[L, O\]"):
        ebt.from_higl(agent, state, jnp.zeros(3))
    inside = jnp.zeros((4, env.observation_size)).at[:, :2].set(jnp.array([2.0, 4.0]))
    with pytest.raises(ValueError, match="delta clearance"):
        ebt.coverage_landmarks(inside, env.keeps_delta, jax.random.PRNGKey(0), 2)


class _Obs(NamedTuple):
    obs: jax.Array


def test_components_from_a_replay_buffer_keep_delta_clearance():
    from ebt_jax.rl import replay

    env = _env()
    agent, state = _safe_agent(env, hidden=(8,), initial_sample=64)
    xy = env.maze.sample_free(jax.random.PRNGKey(1), (50,), 0.0)
    obs = jnp.zeros((50, env.observation_size)).at[:, :2].set(xy)
    buf = replay.add(replay.init(_Obs(obs[0]), 64), _Obs(obs))
    comp = ebt.from_higl_replay(agent, state.replace(low_buf=buf), jax.random.PRNGKey(2))
    assert comp.landmark_obs.shape == (20, env.observation_size)
    assert bool(jnp.all(env.keeps_delta(comp.landmark_xy)))
    # landmarks are replay states, not made-up points
    assert all(bool(jnp.any(jnp.all(obs == lm, axis=1))) for lm in comp.landmark_obs)


# ----- other structures over the Fig. 3 leaves ------------------------------------------------


def _structure(tree_fn):
    table = execute.structure_table()
    leaf = {x.name: x for x in table.leaves}
    return bt.compile(tree_fn(leaf), max_nodes=20, leaves=table)


def _direct(leaf):
    """Subgoals towards the goal alone (no graph), until Done?."""
    return bt.Fallback(
        "direct",
        [
            leaf["Done?"],
            bt.Sequence(
                "follow",
                [
                    bt.Fallback("sg", [leaf["NotReadyForSG?"], leaf["SafeGetSG"]]),
                    leaf["SafeMoveTo"],
                ],
                memory=True,
            ),
        ],
    )


def _stuck(leaf):
    """Never acts: every slot stalls."""
    return bt.Sequence("stuck", [leaf["LkGraph?"], leaf["SafeMoveTo"]])


def test_executor_runs_given_and_mixed_structures_as_each_alone():
    env = _env(60)
    comp = scripted_components(env, U_LANDMARKS)
    goal = jnp.array([0.0, 8.0])
    keys = jax.random.split(jax.random.PRNGKey(5), 3)
    run = jax.jit(
        lambda keys, program, config=None: execute.execute_tree(
            comp, env, goal, keys, 3, config, record=True, program=program
        ),
        static_argnames="config",
    )
    default = jax.device_get(execute.execute_tree(comp, env, goal, keys, 3, record=True))
    given = jax.device_get(run(keys, execute.fig3_structure()))
    for a, b in zip(jax.tree.leaves(default), jax.tree.leaves(given), strict=True):
        np.testing.assert_array_equal(a, b)
    fig3 = execute.fig3_structure(20)
    # one structure per episode: each episode as its structure executes it alone
    structures = [fig3, _structure(_direct), _structure(_stuck)]
    mixed = jax.device_get(run(keys, bt.stack(structures)))
    for e, program in enumerate(structures):
        alone = jax.device_get(run(keys, program))
        for name in ("success", "violations", "steps", "ticks", "stalls"):
            assert mixed.stats[name][e] == alone.stats[name][e], (e, name)
        np.testing.assert_array_equal(mixed.records.action[e], alone.records.action[e])
    assert mixed.stats["steps"][0] > 0 and mixed.stats["steps"][2] == 0
    assert mixed.stats["stalls"][2] == 60  # the stuck tree loses every slot ...
    ended = jax.device_get(run(keys, bt.stack(structures), ebt.ExecConfig(end_on_stall=True)))
    assert ended.stats["stalls"][2] == 1  # ... or ends at its first stall
    np.testing.assert_array_equal(ended.stats["steps"][:2], mixed.stats["steps"][:2])
    other = bt.compile(_direct({x.name: x for x in execute.structure_table().leaves}))
    with pytest.raises(ValueError, match="structure_table"):
        execute.execute_tree(comp, env, goal, keys, 3, program=other)
