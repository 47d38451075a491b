"""Landmark graph planner (HIGL ``planner/goal_plan.py``, derived from Map-planner).

Values are negative distances: ``V[i, j]`` is the min twin low-level Q of reaching node ``j``
from node ``i`` (rows = sources, columns = targets, as in HIGL's ``pairwise_dists_batch``).

HIGL's pipeline, reproduced here:

1. ``V = min(V, 0)`` (cap);
2. ``clip_dist(reserve=True)``: an edge ``i -> j`` is cut when ``V[i, j] < min(best_in[j], clip_v)``
   with ``best_in[j] = max_{i != j} V[i, j]``: edges below ``clip_v = -38`` are cut, except each
   node's best incoming edge(s). HIGL cuts by subtracting 1e6 (``cut_penalty``);
3. the diagonal is set to 0; goal nodes get no outgoing edges (HIGL fills their rows with -1e5
   before clipping, i.e. about -1.1e6 afterwards; here they are ``-cut_penalty``);
4. all-pairs shortest paths by 20 squarings ``D <- D (x) D`` of a max-plus product, either soft
   (``softmax(heat * A)``-weighted average over the middle node, HIGL's ``heat = 0.9``) or hard
   (exact max; equals Floyd-Warshall after ``ceil(log2(L))`` squarings);
5. from the current state, ``value(cur -> l) + D[l, goal]`` is maximised over landmarks (the
   current-to-landmark values are capped at 0 and cut below ``clip_v`` without the best-edge
   reserve); the goal itself is chosen when ``value(cur -> goal) > goal_thr = -10``.

Goal nodes have no outgoing edges, so the paths among landmarks do not depend on the goals and
HIGL's joint graph over (landmarks + all batch goals) equals one (landmarks + goal) graph per goal.
:func:`plan` uses that: it squares the shared landmark block once and carries one goal column per
batch element (cost ``iterations * L^2 * (L + B)`` instead of ``iterations * (L + B)^3``).
HIGL's ``dist_direct_goal`` also adds ``D[goal, goal]``, which is exactly 0 (hard) or
0 up to ``exp(-heat * 1e6)`` (soft); it is omitted.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Literal

import jax
import jax.numpy as jnp

from ebt_jax.rl import networks

PairValueFn = Callable[..., jax.Array]


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """Landmark-graph planner settings (HIGL PointMaze values)."""

    # Upper cap on edge values (values are negative distances); HIGL: min(dists, 0).
    cap: float = 0.0
    # Edges with value below this are cut (except each node's best incoming edge); HIGL --clip_v -38.
    clip_v: float = -38.0
    # Pick the final goal itself when value(current -> goal) exceeds this; HIGL --goal_thr -10.
    goal_thr: float = -10.0
    # Max-plus product: "soft" (HIGL's softmax-weighted value iteration) or "hard" (exact max).
    method: Literal["soft", "hard"] = "soft"
    # Inverse temperature of the soft max-plus product; HIGL Planner(heat=0.9).
    heat: float = 0.9
    # Number of squarings D <- D (x) D; HIGL: 20.
    iterations: int = 20
    # Amount subtracted from cut edges; HIGL: 1e6. float("inf") makes cut edges -inf.
    cut_penalty: float = 1e6
    # Rows per value-function pass over a plan's pairs (11,968 for 40 landmarks and 128 goals):
    # None (one pass), an int, or "auto" (one pass on GPU / TPU, passes on CPU); performance
    # only, see ebt_jax.rl.networks.resolve_pass_rows.
    value_pass_rows: int | None | Literal["auto"] = "auto"

    def __post_init__(self):
        if self.method not in ("soft", "hard"):
            raise ValueError(f"method must be 'soft' or 'hard', got {self.method!r}")
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {self.iterations}")
        if not self.heat > 0:
            raise ValueError(f"heat must be > 0, got {self.heat}")
        if not self.cut_penalty > 0:
            raise ValueError(f"cut_penalty must be > 0, got {self.cut_penalty}")
        networks.check_pass_rows(self.value_pass_rows, "value_pass_rows")

    def pass_rows(self) -> int | None:
        """:attr:`value_pass_rows` with "auto" resolved for the backend being traced for."""
        return networks.resolve_pass_rows(self.value_pass_rows)


def _call_pair_value(pair_value_fn: PairValueFn, x, y, x_obs):
    if x_obs is None:
        return pair_value_fn(x, y)
    return pair_value_fn(x, y, x_obs)


def edge_values(
    pair_value_fn: PairValueFn, nodes: jax.Array, node_obs: jax.Array | None = None
) -> jax.Array:
    """All pair values ``V[i, j] = pair_value_fn(nodes[i], nodes[j])``: ``nodes [L, 2] -> V [L, L]``.

    ``pair_value_fn(x [P, 2], y [P, 2]) -> [P]`` (min twin low-level Q of reaching y from x). When
    ``node_obs [L, O]`` is given (HIGL evaluates from the stored landmark *state*), it is called as
    ``pair_value_fn(x, y, obs_x [P, O])``.
    """
    if nodes.ndim != 2:
        raise ValueError(f"nodes must have shape [L, D], got {nodes.shape}")
    n = nodes.shape[0]
    src = jnp.repeat(nodes, n, axis=0)
    dst = jnp.tile(nodes, (n, 1))
    src_obs = None if node_obs is None else jnp.repeat(node_obs, n, axis=0)
    v = _call_pair_value(pair_value_fn, src, dst, src_obs)
    return jnp.reshape(v, (n, n))


def _cut(v: jax.Array, keep: jax.Array, config: PlannerConfig) -> jax.Array:
    return jnp.where(keep, v, v - config.cut_penalty)


def _cut_reserve(v: jax.Array, best_in: jax.Array, config: PlannerConfig) -> jax.Array:
    """HIGL ``clip_dist(reserve=True)`` on capped values ``v [S, T]`` with ``best_in [T]``."""
    threshold = jnp.minimum(best_in, config.clip_v)
    return _cut(v, v >= threshold[None, :], config)


def build_graph(
    values: jax.Array, config: PlannerConfig, no_outgoing: jax.Array | None = None
) -> jax.Array:
    """Edge weights of the landmark graph from pair values: ``V [L, L] -> W [L, L]``.

    Caps at ``config.cap``, cuts edges below ``clip_v`` except each node's best incoming edge
    (self-edges excluded from "best"), zeroes the diagonal. ``no_outgoing [L] bool`` marks goal
    nodes: their rows become ``-cut_penalty`` (HIGL's goal rows) and they give no best incoming edge.
    """
    if values.ndim != 2 or values.shape[0] != values.shape[1]:
        raise ValueError(f"values must be square [L, L], got {values.shape}")
    n = values.shape[0]
    eye = jnp.eye(n, dtype=bool)
    v = jnp.minimum(values, config.cap)
    if no_outgoing is not None:
        no_out = jnp.asarray(no_outgoing, bool)
        if no_out.shape != (n,):
            raise ValueError(f"no_outgoing must have shape [{n}], got {no_out.shape}")
        v = jnp.where(no_out[:, None], -config.cut_penalty, v)
        excluded = eye | no_out[:, None]
    else:
        no_out = jnp.zeros((n,), bool)
        excluded = eye
    best_in = jnp.max(jnp.where(excluded, -jnp.inf, v), axis=0)
    w = _cut_reserve(v, best_in, config)
    w = jnp.where(no_out[:, None], -config.cut_penalty, w)
    return jnp.where(eye, 0.0, w)


def _maxplus_hard(a: jax.Array, b: jax.Array) -> jax.Array:
    """``C[i, j] = max_k a[i, k] + b[k, j]``."""
    return jnp.max(a[:, :, None] + b[None, :, :], axis=1)


def _soft_average(s: jax.Array, heat: float, axis: int) -> jax.Array:
    """``sum softmax(heat * s) * s`` along ``axis``; entries at -inf get weight 0 (all -inf -> -inf)."""
    finite = jnp.isfinite(s)
    any_finite = jnp.any(finite, axis=axis)
    s_safe = jnp.where(finite, s, jnp.finfo(s.dtype).min / 4)
    w = jax.nn.softmax(heat * s_safe, axis=axis)
    avg = jnp.sum(jnp.where(finite, w * s, 0.0), axis=axis)
    return jnp.where(any_finite, avg, -jnp.inf)


def _soft_average_finite(s: jax.Array, heat: float, axis: int) -> jax.Array:
    """:func:`_soft_average` for inputs without -inf (same formula, without the masks)."""
    w = jax.nn.softmax(heat * s, axis=axis)
    return jnp.sum(w * s, axis=axis)


def _maxplus_soft(a: jax.Array, b: jax.Array, heat: float) -> jax.Array:
    """HIGL ``_value_iteration``: softmax(heat * (a[i,k] + b[k,j]))-weighted mean over k."""
    return _soft_average(a[:, :, None] + b[None, :, :], heat, axis=1)


def _product(config: PlannerConfig):
    if config.method == "hard":
        return _maxplus_hard
    return lambda a, b: _maxplus_soft(a, b, config.heat)


def shortest_paths(weights: jax.Array, config: PlannerConfig) -> jax.Array:
    """All-pairs best path values by iterated max-plus squaring: ``W [L, L] -> D [L, L]``.

    The diagonal of ``W`` is set to 0 first (HIGL: ``dists * (1 - eye)``). Hard: ``D[i, j]`` is the
    exact maximum total value of a path (equals negated Dijkstra distances), -inf when unreachable.
    Soft: HIGL's softmax value iteration with ``config.heat`` (tends to hard as heat -> inf).
    """
    if weights.ndim != 2 or weights.shape[0] != weights.shape[1]:
        raise ValueError(f"weights must be square [L, L], got {weights.shape}")
    n = weights.shape[0]
    d0 = jnp.where(jnp.eye(n, dtype=bool), 0.0, weights)
    prod = _product(config)

    def body(d, _):
        return prod(d, d), None

    # unrolled: a few kernels per iteration, no loop counter or condition between them
    d, _ = jax.lax.scan(body, d0, None, length=config.iterations, unroll=True)
    return d


def _shortest_paths_with_goal_columns(
    w_ll: jax.Array, w_lg: jax.Array, config: PlannerConfig
) -> tuple[jax.Array, jax.Array]:
    """Squares the landmark block and carries per-goal columns.

    ``w_ll [L, L]`` (diagonal 0), ``w_lg [L, B]`` landmark -> goal-b edges, goal b having no
    outgoing edges except its zero self-loop. Returns ``(D_ll [L, L], D_lg [L, B])``, equal to
    :func:`shortest_paths` on each (L + 1)-node graph.
    """
    n = w_ll.shape[0]
    d0 = jnp.where(jnp.eye(n, dtype=bool), 0.0, w_ll)
    goal_col = jnp.arange(n + w_lg.shape[1]) >= n
    # With a finite cut penalty the graph has no -inf edge (cut edges are finite, HIGL's
    # -1e6), so the soft product needs no masks; the "no candidate" entry is then a finite
    # value far below any path (weight exactly 0 in the softmax, w * s = 0).
    finite = math.isfinite(config.cut_penalty)
    never = jnp.finfo(w_ll.dtype).min / 4 if finite else -jnp.inf
    soft = _soft_average_finite if finite else _soft_average

    def body(m, _):
        # m = [D_ll | D_lg]: one product per squaring for landmark and goal columns together.
        # Middle node k ranges over the landmarks and, for a goal column, the goal itself
        # (k = goal: m[i, b] + 0); other goals carry ~-1e6 outgoing values and get zero weight,
        # as in HIGL's joint graph. For landmark columns the extra candidate is -inf (weight 0).
        # The candidates k run along the last (contiguous) axis: reduced there, the product
        # stays as fast under the trainer's vmap over seeds as unbatched (a reduction along the
        # middle axis is much slower vmapped on CPU).
        through = m[:, None, :n] + m[:n, :].T[None, :, :]  # [L(i), L+B(j), L(k)]
        direct = jnp.where(goal_col, m, never)[:, :, None]  # [L(i), L+B, 1]
        a = jnp.concatenate([through, direct], axis=-1)
        if config.method == "hard":
            return jnp.max(a, axis=-1), None
        return soft(a, config.heat, axis=-1), None

    m0 = jnp.concatenate([d0, w_lg], axis=1)
    # unrolled (as in shortest_paths)
    m, _ = jax.lax.scan(body, m0, None, length=config.iterations, unroll=True)
    return m[:, :n], m[:, n:]


def select_landmark(
    value_cur_to_lm: jax.Array,
    dist_lm_to_goal: jax.Array,
    value_cur_to_goal: jax.Array,
    landmarks: jax.Array,
    goals: jax.Array,
    config: PlannerConfig,
) -> tuple[jax.Array, jax.Array]:
    """HIGL landmark choice: ``argmax_l value(cur -> l) + D[l, goal]``, or the goal when close.

    Shapes: ``value_cur_to_lm [B, L]`` raw pair values (capped and cut below ``clip_v`` here, no
    best-edge reserve, as HIGL), ``dist_lm_to_goal [B, L]`` shortest-path values, ``value_cur_to_goal
    [B]`` raw, ``landmarks [L, 2]``, ``goals [B, 2]``. Returns ``(selected [B, 2], index [B] int32)``,
    index -1 meaning the goal was chosen (ties go to the lowest landmark index).
    """
    if value_cur_to_lm.ndim != 2 or value_cur_to_lm.shape != dist_lm_to_goal.shape:
        raise ValueError(
            "value_cur_to_lm and dist_lm_to_goal must both be [B, L], got "
            f"{value_cur_to_lm.shape} and {dist_lm_to_goal.shape}"
        )
    b, n = value_cur_to_lm.shape
    if landmarks.shape[0] != n or goals.shape[0] != b or value_cur_to_goal.shape != (b,):
        raise ValueError(
            f"inconsistent shapes: landmarks {landmarks.shape}, goals {goals.shape}, "
            f"value_cur_to_goal {value_cur_to_goal.shape} for B={b}, L={n}"
        )
    v = jnp.minimum(value_cur_to_lm, config.cap)
    v = _cut(v, v >= config.clip_v, config)
    total = v + dist_lm_to_goal
    idx = jnp.argmax(total, axis=1).astype(jnp.int32)
    direct = jnp.minimum(value_cur_to_goal, config.cap)
    direct = _cut(direct, direct >= config.clip_v, config)
    use_goal = direct > config.goal_thr
    selected = jnp.where(use_goal[:, None], goals, landmarks[idx])
    index = jnp.where(use_goal, -1, idx).astype(jnp.int32)
    return selected, index


def _pair_grid(src, dst, src_obs):
    """All ``(src[s], dst[t])`` pairs, row-major: ``src [S, 2], dst [T, 2] -> ([S*T, 2], [S*T, 2], obs)``."""
    s, t = src.shape[0], dst.shape[0]
    x_obs = None if src_obs is None else jnp.repeat(src_obs, t, axis=0)
    return jnp.repeat(src, t, axis=0), jnp.tile(dst, (s, 1)), x_obs


def _pair_values_once(pair_value_fn, groups, pass_rows: int | None = None):
    """Values of several pair lists ``[(x [P_i, 2], y [P_i, 2], x_obs [P_i, O] | None)]`` from
    one ``pair_value_fn`` call on their concatenation (or equal passes of at most ``pass_rows``
    rows, see ``PlannerConfig.value_pass_rows``); returns ``[v_i [P_i]]``.

    The value function is row-wise (a network applied to each pair), so this equals one call per
    list, at the operation count of one.
    """
    sizes = [g[0].shape[0] for g in groups]
    x = jnp.concatenate([g[0] for g in groups])
    y = jnp.concatenate([g[1] for g in groups])
    with_obs = [g[2] is not None for g in groups]
    if any(with_obs) and not all(with_obs):
        raise ValueError("pass source observations for every pair list or for none")
    x_obs = jnp.concatenate([g[2] for g in groups]) if all(with_obs) else None
    v = networks.row_passes(lambda a: _call_pair_value(pair_value_fn, *a), (x, y, x_obs), pass_rows)
    bounds = [sum(sizes[:i]) for i in range(1, len(sizes))]
    return jnp.split(v, bounds)


def _pair_rows(pair_value_fn, src, dst, src_obs):
    """``V[s, t] = value(src[s] -> dst[t])``: ``src [S, 2], dst [T, 2] -> [S, T]``."""
    s, t = src.shape[0], dst.shape[0]
    x = jnp.repeat(src, t, axis=0)
    y = jnp.tile(dst, (s, 1))
    x_obs = None if src_obs is None else jnp.repeat(src_obs, t, axis=0)
    return jnp.reshape(_call_pair_value(pair_value_fn, x, y, x_obs), (s, t))


def landmark_goal_paths(
    pair_value_fn: PairValueFn,
    landmarks: jax.Array,
    goals: jax.Array,
    config: PlannerConfig,
    landmark_obs: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Graph over landmarks + each goal: ``landmarks [L, 2], goals [B, 2] -> (D_ll [L, L], D_lg [L, B])``.

    ``D_lg[l, b]`` is the path value from landmark l to goal b (HIGL's ``dists_ld2goal``).
    """
    v_ll = edge_values(pair_value_fn, landmarks, landmark_obs)
    w_ll = build_graph(v_ll, config)
    v_lg = jnp.minimum(_pair_rows(pair_value_fn, landmarks, goals, landmark_obs), config.cap)
    w_lg = _cut_reserve(v_lg, jnp.max(v_lg, axis=0), config)
    return _shortest_paths_with_goal_columns(w_ll, w_lg, config)


def plan(
    pair_value_fn: PairValueFn,
    landmarks: jax.Array,
    current: jax.Array,
    goals: jax.Array,
    config: PlannerConfig,
    *,
    landmark_obs: jax.Array | None = None,
    current_obs: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """HIGL planner end to end: ``landmarks [L, 2], current [B, 2], goals [B, 2] -> (selected [B, 2], index [B])``.

    Builds the graph over landmarks + each goal, runs the shortest paths and selects the landmark
    (index -1 = goal). ``landmark_obs [L, O]`` / ``current_obs [B, O]`` are passed to
    ``pair_value_fn`` as the source observation when given.
    """
    if landmarks.ndim != 2 or current.ndim != 2 or goals.shape != current.shape:
        raise ValueError(
            f"need landmarks [L, 2], current [B, 2], goals [B, 2]; got {landmarks.shape}, "
            f"{current.shape}, {goals.shape}"
        )
    if (landmark_obs is None) != (current_obs is None):
        raise ValueError("pass both landmark_obs and current_obs, or neither")
    n, b = landmarks.shape[0], current.shape[0]
    # Every pair value the plan needs, in ONE call of the value function (one network pass):
    # landmark -> landmark [L*L], landmark -> goal [L*B], current -> landmark [B*L], current -> goal [B].
    groups = [
        _pair_grid(landmarks, landmarks, landmark_obs),
        _pair_grid(landmarks, goals, landmark_obs),
        _pair_grid(current, landmarks, current_obs),
        (current, goals, current_obs),
    ]
    v_ll, v_lg, v_cl, v_cg = _pair_values_once(pair_value_fn, groups, config.pass_rows())
    w_ll = build_graph(v_ll.reshape(n, n), config)
    v_lg = jnp.minimum(v_lg.reshape(n, b), config.cap)
    w_lg = _cut_reserve(v_lg, jnp.max(v_lg, axis=0), config)
    _, d_lg = _shortest_paths_with_goal_columns(w_ll, w_lg, config)
    return select_landmark(v_cl.reshape(b, n), d_lg.T, v_cg, landmarks, goals, config)


def goal_graph(
    pair_value_fn: PairValueFn,
    landmarks: jax.Array,
    goal: jax.Array,
    config: PlannerConfig,
    landmark_obs: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """One goal's explicit graph for execution (CompLkGraph): ``landmarks [L, 2], goal [2]``.

    Returns ``(nodes [L + 1, 2], W [L + 1, L + 1], D [L + 1, L + 1])``; node L is the goal (no
    outgoing edges). Use with :func:`next_on_path`.
    """
    if goal.shape != (landmarks.shape[1],):
        raise ValueError(f"goal must have shape [{landmarks.shape[1]}], got {goal.shape}")
    nodes = jnp.concatenate([landmarks, goal[None]], axis=0)
    obs = None
    if landmark_obs is not None:
        obs = jnp.concatenate([landmark_obs, jnp.zeros_like(landmark_obs[:1])], axis=0)
    v = edge_values(pair_value_fn, nodes, obs)
    no_out = jnp.arange(nodes.shape[0]) == landmarks.shape[0]
    w = build_graph(v, config, no_outgoing=no_out)
    return nodes, w, shortest_paths(w, config)


def next_on_path(
    weights: jax.Array, dists: jax.Array, current: jax.Array, target: jax.Array
) -> jax.Array:
    """Next node after ``current`` on the best path to ``target`` (GetLk): int32 scalar.

    ``argmax_{k != current} W[current, k] + D[k, target]`` (ties -> lowest index); ``target`` when
    ``current == target``. ``weights``/``dists`` are ``[N, N]`` from :func:`build_graph` and
    :func:`shortest_paths` (or :func:`goal_graph`).
    """
    n = weights.shape[0]
    current = jnp.asarray(current, jnp.int32)
    target = jnp.asarray(target, jnp.int32)
    score = weights[current] + dists[:, target]
    score = jnp.where(jnp.arange(n) == current, -jnp.inf, score)
    nxt = jnp.argmax(score).astype(jnp.int32)
    return jnp.where(current == target, target, nxt)


def select_from_position(
    values: jax.Array,
    to_goal: jax.Array,
    config: PlannerConfig,
    exclude: jax.Array | None = None,
) -> jax.Array:
    """The next node from the agent's position inserted in a (landmarks + goal) graph: int32 [].

    ``values [L + 1]``: raw pair values from the agent to each landmark, then to the goal (the
    low-level critic, as every edge of the graph); ``to_goal [L + 1]``: each node's best path
    value to the goal (``D[:, L]``, 0 for the goal). The agent is a node whose outgoing edges are
    these values, capped and cut below ``clip_v`` as HIGL's :func:`select_landmark` does; the
    next node is the first hop of its best path, ``argmax_j value(cur -> j) + D[j, goal]`` over
    every node, the goal included (its direct edge is a path too), and the goal when
    ``value(cur -> goal) > goal_thr`` (HIGL's shortcut). ``exclude [L + 1] bool``: nodes that may
    not be chosen; the goal is chosen when every node is excluded.
    """
    n = values.shape[0] - 1
    if to_goal.shape != values.shape:
        raise ValueError(
            f"values and to_goal must both be [L + 1], got {values.shape}, {to_goal.shape}"
        )
    v = jnp.minimum(values, config.cap)
    v = _cut(v, v >= config.clip_v, config)
    score = v + to_goal.at[n].set(0.0)
    use_goal = v[n] > config.goal_thr
    if exclude is not None:
        score = jnp.where(exclude, -jnp.inf, score)
        use_goal = (use_goal & ~exclude[n]) | jnp.all(exclude)
    idx = jnp.argmax(score).astype(jnp.int32)
    return jnp.where(use_goal, n, idx).astype(jnp.int32)


def select_on_graph(
    pair_value_fn: PairValueFn,
    nodes: jax.Array,
    dists: jax.Array,
    current: jax.Array,
    config: PlannerConfig,
    current_obs: jax.Array | None = None,
    exclude: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """The landmark to follow from the agent's position on a :func:`goal_graph` (GetLk).

    ``nodes [L + 1, 2]`` (last = goal), ``dists [L + 1, L + 1]`` (only the goal column is read),
    ``current [2]`` (``current_obs [O]`` optional), ``exclude`` as :func:`select_from_position`.
    Returns ``(selected [2], index [] int32)``, index L meaning the goal (as a node index, unlike
    :func:`select_landmark`'s -1), so it can feed :func:`next_on_path`.
    """
    n = nodes.shape[0] - 1
    cur = jnp.broadcast_to(current, (n + 1, current.shape[-1]))
    obs = (
        None if current_obs is None else jnp.broadcast_to(current_obs, (n + 1,) + current_obs.shape)
    )
    v = _call_pair_value(pair_value_fn, cur, nodes, obs)  # [L + 1]: to each landmark, then goal
    idx = select_from_position(v, dists[:, n], config, exclude)
    return nodes[idx], idx
