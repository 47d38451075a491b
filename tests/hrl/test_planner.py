"""Landmark planner: shortest paths vs scipy, HIGL's soft iteration and clipping vs numpy ports,
landmark selection vs true shortest paths, and vmap determinism."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.sparse.csgraph import csgraph_from_dense, dijkstra

from ebt_jax.hrl.planner import (
    PlannerConfig,
    build_graph,
    goal_graph,
    landmark_goal_paths,
    next_on_path,
    plan,
    select_from_position,
    select_landmark,
    select_on_graph,
    shortest_paths,
)

HARD = PlannerConfig(method="hard")


def random_graph(rng, n, density):
    """Random directed graph: value -length on edges, -inf elsewhere, 0 on the diagonal."""
    lengths = rng.uniform(0.5, 5.0, size=(n, n)).astype(np.float32)
    edges = rng.uniform(size=(n, n)) < density
    w = np.where(edges, -lengths, -np.inf).astype(np.float32)
    np.fill_diagonal(w, 0.0)
    return w


def scipy_values(w):
    dist = np.where(np.isfinite(w), -w, np.inf).astype(np.float64)
    np.fill_diagonal(dist, np.inf)
    d = dijkstra(csgraph_from_dense(dist, null_value=np.inf), directed=True)
    return -d  # unreachable -> -inf


@pytest.mark.parametrize("seed", range(5))
def test_hard_shortest_paths_equal_scipy(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 30))
    w = random_graph(rng, n, density=float(rng.uniform(0.05, 0.5)))
    got = np.asarray(shortest_paths(jnp.asarray(w), HARD))
    want = scipy_values(w)
    np.testing.assert_array_equal(np.isneginf(got), np.isneginf(want))
    finite = np.isfinite(want)
    np.testing.assert_allclose(got[finite], want[finite], rtol=1e-5, atol=1e-4)


def test_soft_shortest_paths_converge_to_hard_as_heat_grows():
    rng = np.random.default_rng(11)
    w = random_graph(rng, 15, density=0.3)
    hard = np.asarray(shortest_paths(jnp.asarray(w), HARD))
    finite = np.isfinite(hard)
    errs = []
    for heat in (0.9, 5.0, 50.0, 500.0):
        soft = np.asarray(shortest_paths(jnp.asarray(w), PlannerConfig(method="soft", heat=heat)))
        assert np.all(np.isneginf(soft[~finite]))
        # A softmax-weighted average of path values never exceeds the best one.
        assert np.all(soft[finite] <= hard[finite] + 1e-4)
        errs.append(np.max(np.abs(soft[finite] - hard[finite])))
    assert errs[0] > 0.1  # HIGL's heat is genuinely soft on this graph
    assert errs == sorted(errs, reverse=True)
    assert errs[-1] < 1e-3


def higl_value_iteration_reference(dists, heat, iterations):
    """numpy port of HIGL ``Planner.value_iteration`` (first output)."""
    dists = dists.astype(np.float64)
    ans = dists * (1.0 - np.eye(len(dists)))
    for _ in range(iterations):
        a = ans[:, :, None] + ans[None, :, :]
        z = heat * a
        z = z - z.max(axis=1, keepdims=True)
        d = np.exp(z) / np.exp(z).sum(axis=1, keepdims=True)
        ans = (a * d).sum(axis=1)
    return ans


def higl_clip_dist_reference(dists, clip_v):
    """numpy port of HIGL ``Planner.clip_dist(reserve=True)``."""
    n = len(dists)
    mm = np.minimum((dists - 1000 * np.eye(n)).max(axis=0), clip_v)
    return dists - (dists < mm[None, :]) * 1e6


def test_build_graph_and_soft_paths_match_higl_reference():
    rng = np.random.default_rng(5)
    n = 12
    v = -rng.uniform(0, 70, size=(n, n)).astype(np.float32)
    v[3, 3] = 0.5  # positive self value: capped, then zeroed
    v[:, 7] = -rng.uniform(40, 60, size=n)  # column entirely below clip_v: its best edge survives
    cfg = PlannerConfig()
    w = np.asarray(build_graph(jnp.asarray(v), cfg))
    ref = higl_clip_dist_reference(np.minimum(v, 0.0), cfg.clip_v)
    off = ~np.eye(n, dtype=bool)
    np.testing.assert_allclose(w[off], ref[off], rtol=1e-6)
    assert np.all(np.diag(w) == 0)
    # Every node keeps at least one incoming (non-self) edge.
    assert np.all((np.where(off, w, -np.inf) > -1e5).sum(axis=0) >= 1)
    assert (w[:, 7] > -1e5).sum() == 2  # itself (0) plus its best incoming edge
    d = np.asarray(shortest_paths(jnp.asarray(w), cfg))
    d_ref = higl_value_iteration_reference(ref, cfg.heat, cfg.iterations)
    np.testing.assert_allclose(d, d_ref, rtol=1e-4, atol=1e-2)


def geometric_world(seed, n_landmarks=25, radius=3.0):
    """Landmarks in a box, values -distance within ``radius`` else -60 (cut)."""
    rng = np.random.default_rng(seed)
    landmarks = rng.uniform(0, 12, size=(n_landmarks, 2)).astype(np.float32)

    def pair_value(x, y):
        d = jnp.linalg.norm(x - y, axis=-1)
        return jnp.where(d < radius, -d, -60.0)

    return landmarks, pair_value


def reference_first_hop(landmarks, cur, goal, radius=3.0):
    """Dijkstra over nodes [current, landmarks..., goal]; returns the first landmark index."""
    nodes = np.concatenate([cur[None], landmarks, goal[None]]).astype(np.float64)
    n = len(nodes)
    dist = np.linalg.norm(nodes[:, None] - nodes[None], axis=-1)
    dist = np.where(dist < radius, dist, np.inf)
    np.fill_diagonal(dist, np.inf)
    dist[0, -1] = np.inf  # direct current -> goal only counts through goal_thr
    dist[-1, :] = np.inf  # goal has no outgoing edges
    d, pred = dijkstra(
        csgraph_from_dense(dist, null_value=np.inf),
        directed=True,
        indices=0,
        return_predecessors=True,
    )
    if not np.isfinite(d[n - 1]):
        return None, None
    node = n - 1
    while pred[node] != 0:
        node = pred[node]
    return node - 1, -d[n - 1]


def test_plan_picks_first_landmark_of_true_shortest_path():
    checked = 0
    for seed in range(12):
        landmarks, pv = geometric_world(seed)
        rng = np.random.default_rng(100 + seed)
        cur = rng.uniform(0, 12, size=(8, 2)).astype(np.float32)
        goals = rng.uniform(0, 12, size=(8, 2)).astype(np.float32)
        sel, idx = plan(pv, jnp.asarray(landmarks), jnp.asarray(cur), jnp.asarray(goals), HARD)
        sel, idx = np.asarray(sel), np.asarray(idx)
        for b in range(8):
            direct = np.linalg.norm(cur[b] - goals[b])
            first, _ = reference_first_hop(landmarks, cur[b], goals[b])
            if direct < 3.0:  # value -d > goal_thr = -10: the goal itself is chosen
                assert idx[b] == -1
                np.testing.assert_array_equal(sel[b], goals[b])
            elif first is not None:
                assert idx[b] == first, (seed, b)
                np.testing.assert_array_equal(sel[b], landmarks[first])
                checked += 1
    assert checked >= 20


@pytest.mark.parametrize("method", ["hard", "soft"])
def test_factorised_goal_columns_equal_explicit_per_goal_graphs(method):
    cfg = PlannerConfig(method=method)
    landmarks, pv = geometric_world(3, n_landmarks=15, radius=4.0)
    goals = jnp.asarray(np.random.default_rng(0).uniform(0, 12, size=(5, 2)), jnp.float32)
    d_ll, d_lg = landmark_goal_paths(pv, jnp.asarray(landmarks), goals, cfg)
    for b in range(5):
        _, _, d = goal_graph(pv, jnp.asarray(landmarks), goals[b], cfg)
        np.testing.assert_allclose(np.asarray(d_lg[:, b]), np.asarray(d[:15, 15]), rtol=1e-5)
        np.testing.assert_allclose(np.asarray(d_ll), np.asarray(d[:15, :15]), rtol=1e-5)


def test_next_on_path_follows_the_shortest_path_to_the_goal():
    landmarks, pv = geometric_world(4, n_landmarks=30)
    goal = jnp.asarray([11.0, 11.0])
    nodes, w, d = goal_graph(pv, jnp.asarray(landmarks), goal, HARD)
    w, d = np.asarray(w), np.asarray(d)
    target = 30
    for start in range(30):
        if d[start, target] < -1e5:
            continue
        node, total, steps = start, 0.0, 0
        while node != target and steps < 31:
            nxt = int(next_on_path(w, d, node, target))
            total += w[node, nxt]
            node, steps = nxt, steps + 1
        assert node == target
        np.testing.assert_allclose(total, d[start, target], rtol=1e-5, atol=1e-4)
    assert int(next_on_path(w, d, target, target)) == target


def test_select_on_goal_graph_agrees_with_plan():
    """From the agent's position inserted in the graph: HIGL's pick, except that the direct edge
    to the goal is a candidate path too (taken when it beats every landmark's route)."""
    landmarks, pv = geometric_world(6, n_landmarks=20)
    rng = np.random.default_rng(1)
    cur = jnp.asarray(rng.uniform(0, 12, size=(6, 2)), jnp.float32)
    goals = jnp.asarray(rng.uniform(0, 12, size=(6, 2)), jnp.float32)
    for cfg in (HARD, PlannerConfig()):
        sel, idx = plan(pv, jnp.asarray(landmarks), cur, goals, cfg)

        @jax.jit
        def one(goal, current, cfg=cfg):
            nodes, _, d = goal_graph(pv, jnp.asarray(landmarks), goal, cfg)
            return select_on_graph(pv, nodes, d, current, cfg), nodes, d

        for b in range(6):
            (s, i), nodes, d = one(goals[b], cur[b])
            v = np.minimum(np.asarray(pv(jnp.broadcast_to(cur[b], nodes.shape), nodes)), cfg.cap)
            v = np.where(v >= cfg.clip_v, v, v - cfg.cut_penalty)
            scores = v[:20] + np.asarray(d)[:20, 20]
            if int(idx[b]) == -1 or v[20] > scores.max():
                assert int(i) == 20
                np.testing.assert_array_equal(np.asarray(s), np.asarray(goals[b]))
            else:
                assert int(i) == int(idx[b])
                np.testing.assert_array_equal(np.asarray(s), np.asarray(sel[b]))


def test_select_from_position_excludes_nodes():
    cfg = PlannerConfig()
    values = jnp.asarray([-5.0, -6.0, -30.0])  # two landmarks, then the goal
    to_goal = jnp.asarray([-20.0, -10.0, 0.0])
    assert int(select_from_position(values, to_goal, cfg)) == 1  # -16 beats -25 and -30
    no_1 = jnp.asarray([False, True, False])
    assert int(select_from_position(values, to_goal, cfg, no_1)) == 0
    assert int(select_from_position(values, to_goal, cfg, jnp.asarray([True, True, False]))) == 2
    # everything excluded: the goal
    assert int(select_from_position(values, to_goal, cfg, jnp.ones(3, bool))) == 2
    # within goal_thr of the goal: the goal, unless it is excluded
    near = values.at[2].set(-5.0)
    assert int(select_from_position(near, to_goal, cfg)) == 2
    assert int(select_from_position(near, to_goal, cfg, jnp.asarray([False, False, True]))) == 1


def test_select_landmark_goal_threshold_and_clip():
    landmarks = jnp.asarray([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
    goals = jnp.asarray([[5.0, 5.0], [6.0, 6.0]])
    v_cl = jnp.asarray([[-1.0, -2.0, -50.0], [-1.0, -2.0, 3.0]])
    d_lg = jnp.asarray([[-30.0, -20.0, 0.0], [-30.0, -20.0, -40.0]])
    v_cg = jnp.asarray([-20.0, -9.0])
    sel, idx = select_landmark(v_cl, d_lg, v_cg, landmarks, goals, PlannerConfig())
    # Row 0: landmark 2 would win without the clip_v cut of -50; landmark 1 wins (-22 vs -31).
    assert np.asarray(idx).tolist() == [1, -1]
    np.testing.assert_array_equal(np.asarray(sel), [[1.0, 1.0], [6.0, 6.0]])


def test_planner_config_and_shapes_validated():
    with pytest.raises(ValueError):
        PlannerConfig(method="fast")
    with pytest.raises(ValueError):
        PlannerConfig(iterations=0)
    with pytest.raises(ValueError):
        shortest_paths(jnp.zeros((3, 4)), HARD)
    with pytest.raises(ValueError):
        plan(
            lambda x, y: -jnp.ones(x.shape[0]),
            jnp.zeros((4, 2)),
            jnp.zeros((3, 2)),
            jnp.zeros((2, 2)),
            HARD,
        )


def test_plan_vmap_over_seeds_is_bit_identical():
    cfg = PlannerConfig()

    def run(key):
        k1, k2, k3 = jax.random.split(key, 3)
        lms = jax.random.uniform(k1, (20, 2), minval=0, maxval=12)
        cur = jax.random.uniform(k2, (16, 2), minval=0, maxval=12)
        goals = jax.random.uniform(k3, (16, 2), minval=0, maxval=12)

        def pv(x, y):
            return -jnp.linalg.norm(x - y, axis=-1) * (1.0 + 0.1 * jnp.sin(x[:, 0]))

        return plan(pv, lms, cur, goals, cfg)

    keys = jax.random.split(jax.random.key(0), 3)
    sel_b, idx_b = jax.jit(jax.vmap(run))(keys)
    for i, k in enumerate(keys):
        sel, idx = jax.jit(run)(k)
        np.testing.assert_array_equal(np.asarray(sel_b[i]), np.asarray(sel))
        np.testing.assert_array_equal(np.asarray(idx_b[i]), np.asarray(idx))


def observed_world(world_seed, rng_seed):
    """12 landmarks, 7 current states and goals with source observations, and a value function
    that reads them and records the row count of each call: ``(lms, cur, goals, obs_l, obs_c,
    pv_obs, calls)``."""
    landmarks, pv = geometric_world(world_seed, n_landmarks=12, radius=4.0)
    rng = np.random.default_rng(rng_seed)
    cur = jnp.asarray(rng.uniform(0, 12, size=(7, 2)), jnp.float32)
    goals = jnp.asarray(rng.uniform(0, 12, size=(7, 2)), jnp.float32)
    obs_l = jnp.asarray(rng.normal(size=(12, 3)), jnp.float32)
    obs_c = jnp.asarray(rng.normal(size=(7, 3)), jnp.float32)
    calls = []

    def pv_obs(x, y, x_obs):
        calls.append(x.shape[0])
        return pv(x, y) - 0.1 * jnp.abs(x_obs[:, 0])

    return jnp.asarray(landmarks), cur, goals, obs_l, obs_c, pv_obs, calls


@pytest.mark.parametrize("method", ["hard", "soft"])
def test_plan_values_all_pairs_in_one_call_equal_to_separate_calls(method):
    """``plan`` evaluates every pair in one value-function call (one network pass) and equals
    the per-group formulation: landmark graph, landmark -> goal columns, current -> landmark,
    current -> goal, each valued by its own call."""
    from ebt_jax.hrl.planner import _cut_reserve, _pair_rows, _shortest_paths_with_goal_columns

    cfg = PlannerConfig(method=method)
    lms, cur, goals, obs_l, obs_c, pv_obs, calls = observed_world(5, 2)

    sel, idx = plan(pv_obs, lms, cur, goals, cfg, landmark_obs=obs_l, current_obs=obs_c)
    assert calls == [12 * 12 + 12 * 7 + 7 * 12 + 7]
    # the same plan from one call per pair group
    v_ll = _pair_rows(pv_obs, lms, lms, obs_l)
    w_ll = build_graph(v_ll, cfg)
    v_lg = jnp.minimum(_pair_rows(pv_obs, lms, goals, obs_l), cfg.cap)
    w_lg = _cut_reserve(v_lg, jnp.max(v_lg, axis=0), cfg)
    _, d_lg = _shortest_paths_with_goal_columns(w_ll, w_lg, cfg)
    v_cl = _pair_rows(pv_obs, cur, lms, obs_c)
    v_cg = pv_obs(cur, goals, obs_c)
    want_sel, want_idx = select_landmark(v_cl, d_lg.T, v_cg, lms, goals, cfg)
    np.testing.assert_array_equal(np.asarray(idx), np.asarray(want_idx))
    np.testing.assert_array_equal(np.asarray(sel), np.asarray(want_sel))
    assert (np.asarray(idx) >= 0).any()  # some landmark (not only goals) is chosen


@pytest.mark.parametrize("rows", [None, 1, 50, 319, 4096, "auto"])
def test_plan_value_passes_equal_one_pass(rows):
    """``value_pass_rows`` splits the pair values into equal ``lax.map`` passes (a CPU speed
    choice): the same plan as one pass, each pass at most ``rows`` rows."""
    lms, cur, goals, obs_l, obs_c, pv_obs, calls = observed_world(6, 3)

    def run(cfg):
        calls.clear()
        out = plan(pv_obs, lms, cur, goals, cfg, landmark_obs=obs_l, current_obs=obs_c)
        return out, list(calls)

    (want_sel, want_idx), _ = run(PlannerConfig(value_pass_rows=None))
    (sel, idx), traced = run(PlannerConfig(value_pass_rows=rows))
    n = 12 * 12 + 12 * 7 + 7 * 12 + 7  # 319 pairs
    limit = PlannerConfig(value_pass_rows=rows).pass_rows() or n
    passes = -(-n // limit)
    assert traced == [-(-n // passes)]  # one traced pass of equal size <= limit
    assert traced[0] <= limit
    np.testing.assert_array_equal(np.asarray(idx), np.asarray(want_idx))
    np.testing.assert_array_equal(np.asarray(sel), np.asarray(want_sel))


def test_row_passes_pad_and_drop():
    from ebt_jax.rl.networks import row_passes as _row_passes

    x = jnp.arange(23 * 2, dtype=jnp.float32).reshape(23, 2)

    def fn(a):
        x, none = a
        assert none is None
        return jnp.stack([x.sum(-1), x.prod(-1)], axis=-1)

    want = fn((x, None))
    for rows in (None, 1, 4, 7, 22, 23, 100):
        got = _row_passes(fn, (x, None), rows)
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


def test_value_pass_rows_validated():
    from ebt_jax.agents import PerfConfig

    for bad in (0, -3, 2.5, "fast", True):
        with pytest.raises(ValueError, match="value_pass_rows"):
            PlannerConfig(value_pass_rows=bad)
        with pytest.raises(ValueError, match="network_pass_rows"):
            PerfConfig(network_pass_rows=bad)
    assert PlannerConfig(value_pass_rows=None).pass_rows() is None
    assert PlannerConfig(value_pass_rows=64).pass_rows() == 64
