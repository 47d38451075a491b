"""The paper's Fig. 3 execution EBT: its shape, its blackboard and its real leaves.

```
Sequence(memory=True) root
├── Fallback EnsureLkGraph [LkGraph?, CompLkGraph]
└── Fallback ReachGoal [Done?,
                        Fallback Navigate [Sequence(memory=True) SwitchLk [
                                               Fallback LkDone [LkClose?, LkUnreachable?],
                                               GetLk],
                                           Sequence(memory=True) FollowLk [
                                               Fallback EnsureSG [NotReadyForSG?, SafeGetSG],
                                               SafeMoveTo]]]
```

Leaves (per episode, unbatched; the executor ticks them batched with `bt.tick_batch`):
- `LkGraph?`: the landmark graph of this goal exists.
- `CompLkGraph`: the graph over the coverage landmarks plus the goal (a node without outgoing
  edges): edge values from the low-level critic, capped at 0 and cut below clip_v = -38 keeping
  each node's best incoming edge (HIGL), all-pairs shortest paths (`hrl.planner`); the first
  landmark is HIGL's pick from the agent's position (`planner.select_on_graph`). The
  landmark-to-landmark block depends on no episode, so under the batched tick it is computed
  once for the whole batch (vmap leaves it unbatched); so are the goal columns when the batch
  shares its goal (`shared_goal`, what the executor passes); the first pick is per episode.
- `Done?`: the env's success of the current state (`metrics["success"]`: within its success
  radius of the goal), the one definition every executor and evaluation reads.
- `LkClose?`: the agent is within `lk_close` (1.0) of the current landmark.
- `LkUnreachable?`: the current landmark cannot be reached from here: the agent's distance to
  it has not dropped by `progress` (0.05) below its smallest value since the landmark was
  chosen for `stuck_moves` (20) moves (e.g. a landmark the safe controller will not take it
  within `lk_close` of, next to a wall, or one behind a wall the critic misjudged).
- `GetLk`: the next landmark from the graph with the agent's current position inserted
  (`planner.select_on_graph`: the low-level critic's value from the agent's state to every
  node, the same approximation as every edge, plus the node's path value to the goal; HIGL's
  rule). Not candidates: landmarks within `lk_close` of the agent (already there) and the
  landmarks found unreachable since the last one was reached (`blocked`; the goal is chosen
  when nothing else is left). When the landmark changes it marks the subgoal stale, so the next
  move asks for a new one towards the new landmark. Only the agent-to-node values are per
  episode; the landmark-to-landmark block is CompLkGraph's, once per batch.
- `NotReadyForSG?`: fewer than k moves since the last subgoal (fails every k = 10 moves).
- `SafeGetSG`: the subgoal policy conditioned on the current landmark's position.
- `SafeMoveTo`: one low-level action and one env step; RUNNING until its k-th move, then SUCCESS.
  With `ExecConfig.shield` the action passes the safety `Shield` first (agents/ebt/shield.py).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from ebt_jax import bt
from ebt_jax.agents.ebt.components import Components
from ebt_jax.agents.ebt.shield import Shield, ShieldConfig
from ebt_jax.hrl import planner

CONDITIONS = ("LkGraph?", "Done?", "LkClose?", "LkUnreachable?", "NotReadyForSG?")
ACTIONS = ("CompLkGraph", "GetLk", "SafeGetSG", "SafeMoveTo")
# The leaf whose tick is one environment step.
MOVE = "SafeMoveTo"


def fig3_tree(leaf_fns: Mapping[str, Callable[[Any], Any]]) -> bt.Node:
    """The Fig. 3 execution EBT over the given leaf functions (by node name)."""
    missing = sorted(set(CONDITIONS + ACTIONS) - set(leaf_fns))
    if missing:
        raise ValueError(f"fig3_tree: missing leaf functions {missing}")

    def cond(name: str) -> bt.Condition:
        return bt.Condition(name, leaf_fns[name])

    def act(name: str) -> bt.Action:
        return bt.Action(name, leaf_fns[name])

    # Fig. 3 from the leaves up; every Sequence has memory (it resumes at its running child)
    lk_done = bt.Fallback("LkDone", [cond("LkClose?"), cond("LkUnreachable?")])
    switch_lk = bt.Sequence("SwitchLk", [lk_done, act("GetLk")], memory=True)
    ensure_sg = bt.Fallback("EnsureSG", [cond("NotReadyForSG?"), act("SafeGetSG")])
    follow_lk = bt.Sequence("FollowLk", [ensure_sg, act("SafeMoveTo")], memory=True)
    reach_goal = bt.Fallback(
        "ReachGoal", [cond("Done?"), bt.Fallback("Navigate", [switch_lk, follow_lk])]
    )
    ensure_graph = bt.Fallback("EnsureLkGraph", [cond("LkGraph?"), act("CompLkGraph")])
    return bt.Sequence("root", [ensure_graph, reach_goal], memory=True)


@dataclasses.dataclass(frozen=True)
class ExecConfig:
    """Execution settings of the Fig. 3 tree."""

    # LkClose? radius: GetLk moves on when the agent is this close to its landmark (paper 1.0)
    lk_close: float = 1.0
    # LkUnreachable?: moves without progress towards the current landmark before it is given up
    stuck_moves: int = 20
    # LkUnreachable?: the distance decrease (below its smallest so far) that counts as progress
    progress: float = 0.05
    # bound on ticks per env step (the tick-until-action loop); Fig. 3 needs at most 2
    max_ticks_per_step: int = 8
    # an action leaf that part of the batch ticks runs on those episodes alone, gathered into
    # the smallest sub-batch that holds them (bt.tick_batch's compact), of sizes batch times
    # this fraction, halved down to compact_min: out-of-step episodes ask for subgoals and
    # landmarks on different ticks, and the second tick of a slot concerns the few that switched
    # landmark; 0: off
    compact_fraction: float = 0.5
    # the smallest gathered sub-batch: XLA's CPU matmul rounds differently below about 50 rows
    # (seen with 300-300 networks), and a gathered episode must act bit for bit as in the whole
    # batch (records must not depend on how many episodes shared its tick)
    compact_min: int = 64
    # the safety shield over SafeMoveTo's action (agents/ebt/shield.py); None: off
    shield: ShieldConfig | None = None
    # run SafeMoveTo's move (policy, shield, env step) once per env-step slot, after its ticks,
    # for the episodes that moved, when the structure lets nothing tick after SafeMoveTo in a
    # tick (bt.ends_its_tick: Fig. 3 does); the same records, with one env step per slot where
    # the tick-until-action loop otherwise steps the env in every tick some episode moves in
    defer_move: bool = True
    # the deferred move on the moving episodes alone, gathered as the leaves are (compact):
    # every sub-batch size compiles its own env step, so on MJX the compile time grows with the
    # number of sizes (log of the batch); False: one env step over the batch when some episode
    # moves, as `execute_policy` steps it
    compact_move: bool = False
    # an episode whose slot hits max_ticks_per_step without an action ends there (a stuck
    # tree; the search over structures stops paying for it); False: it loses the slot only
    end_on_stall: bool = False

    def compact(self, batch: int) -> tuple[int, ...] | None:
        """The gathered sub-batch sizes for `batch` episodes, ascending (None: off)."""
        sizes, c = [], int(batch * self.compact_fraction)
        while c >= max(1, self.compact_min):
            if c < batch:
                sizes.append(c)
            c //= 2
        return tuple(sorted(set(sizes))) or None

    def __post_init__(self):
        if not self.lk_close > 0:
            raise ValueError(f"lk_close must be > 0, got {self.lk_close}")
        if self.stuck_moves < 1:
            raise ValueError(f"stuck_moves must be >= 1, got {self.stuck_moves}")
        if not self.progress >= 0:
            raise ValueError(f"progress must be >= 0, got {self.progress}")
        if self.max_ticks_per_step < 1:
            raise ValueError(f"max_ticks_per_step must be >= 1, got {self.max_ticks_per_step}")
        if not 0.0 <= self.compact_fraction <= 1.0:
            raise ValueError(f"compact_fraction must be in [0, 1], got {self.compact_fraction}")
        if self.compact_min < 1:
            raise ValueError(f"compact_min must be >= 1, got {self.compact_min}")


@struct.dataclass
class Blackboard:
    """All the Fig. 3 leaves read and write, for one episode (batched: a leading axis B).

    env_state: the env `State`; goal [2]; graph_built bool []; nodes [L + 1, 2] graph nodes
    (landmarks, then the goal); successor int32 [L + 1] the next node on the best path to the
    goal from each node (`planner.next_on_path`: the planned path, for explanations); to_goal
    [L + 1] each node's best path value to the goal (what GetLk adds to the agent's values);
    landmark int32 [] current node (L = the goal); best_dist [] the agent's smallest distance to
    it since it was chosen; stalled int32 [] moves since that distance last dropped by
    `progress`; blocked bool [L + 1] landmarks found unreachable since the last one reached;
    subgoal [2] relative subgoal; moves int32 [] moves since the last subgoal; action [2] last
    low-level action taken, raw_action [2] the one the policy asked for and shield_scale [] the
    shield's scale of its forward command (1: unchanged, or no shield); violations float32 [] and steps int32 [] counted over the episode's env
    steps.
    """

    env_state: Any
    goal: jax.Array
    graph_built: jax.Array
    nodes: jax.Array
    successor: jax.Array
    to_goal: jax.Array
    landmark: jax.Array
    best_dist: jax.Array
    stalled: jax.Array
    blocked: jax.Array
    subgoal: jax.Array
    moves: jax.Array
    action: jax.Array
    raw_action: jax.Array
    shield_scale: jax.Array
    violations: jax.Array
    steps: jax.Array


def init_blackboard(components: Components, env_state: Any) -> Blackboard:
    """Blackboard of a fresh episode (unbatched; vmap over env states for a batch)."""
    n = components.num_landmarks + 1
    goal = env_state.info["goal"]
    return Blackboard(
        env_state=env_state,
        goal=goal,
        graph_built=jnp.bool_(False),
        nodes=jnp.zeros((n, 2), jnp.float32).at[-1].set(goal),
        successor=jnp.full((n,), n - 1, jnp.int32),
        to_goal=jnp.zeros((n,), jnp.float32),
        landmark=jnp.int32(n - 1),
        best_dist=jnp.float32(jnp.inf),
        stalled=jnp.int32(0),
        blocked=jnp.zeros((n,), bool),
        subgoal=jnp.zeros(2, jnp.float32),
        moves=jnp.int32(components.k),
        action=jnp.zeros(2, jnp.float32),
        raw_action=jnp.zeros(2, jnp.float32),
        shield_scale=jnp.float32(1),
        violations=jnp.float32(0),
        steps=jnp.int32(0),
    )


def _xy(b: Blackboard) -> jax.Array:
    return b.env_state.obs[:2]


def comp_lk_graph(
    components: Components, b: Blackboard, shared_goal: jax.Array | None = None
) -> Blackboard:
    """CompLkGraph's work: the (landmarks + goal) graph and the first landmark (see module doc).

    shared_goal [2]: the goal of every episode of the batch, when they share one (the graph is
    then one per batch under the batched tick; only the first pick depends on the episode).
    """
    if components.num_landmarks == 0:  # the graph is the goal alone
        return _follow(b.replace(graph_built=jnp.bool_(True)), jnp.int32(0))
    graph = goal_graph(components, b.goal if shared_goal is None else shared_goal)
    return comp_lk_graph_on(components, b, graph)


def goal_graph(components: Components, goal: jax.Array) -> tuple[jax.Array, ...]:
    """The episode-independent part of CompLkGraph for `goal` [2]: (nodes [L + 1, 2], dists
    [L + 1, L + 1] path values, successor int32 [L + 1]); needs L >= 1 landmarks."""
    cfg = components.planner_config
    n = components.num_landmarks
    vf = components.planner_value_fn()
    lm_xy, lm_obs = components.landmark_xy, components.landmark_obs
    nodes = jnp.concatenate([lm_xy, goal[None]], axis=0)
    v_ll = planner.edge_values(vf, lm_xy, lm_obs)  # no episode data: unbatched under tick_batch
    v_lg = vf(lm_xy, jnp.broadcast_to(goal, lm_xy.shape), lm_obs)
    values = jnp.zeros((n + 1, n + 1), jnp.float32)
    values = values.at[:n, :n].set(v_ll).at[:n, n].set(v_lg)
    goal_node = jnp.arange(n + 1) == n
    weights = planner.build_graph(values, cfg, no_outgoing=goal_node)
    d_ll, d_lg = planner.landmark_goal_paths(vf, lm_xy, goal[None], cfg, lm_obs)
    dists = jnp.full((n + 1, n + 1), -cfg.cut_penalty, jnp.float32)
    dists = dists.at[:n, :n].set(d_ll).at[:n, n].set(d_lg[:, 0]).at[n, n].set(0.0)
    # The path is all the explanations need of the graph: one successor per node (a small
    # blackboard is cheap to carry through every tick; the [L + 1, L + 1] matrices are not).
    successor = jax.vmap(lambda c: planner.next_on_path(weights, dists, c, n))(jnp.arange(n + 1))
    return nodes, dists, successor


def comp_lk_graph_on(components: Components, b: Blackboard, graph: tuple) -> Blackboard:
    """CompLkGraph's per-episode part on a `goal_graph`: the graph onto the blackboard and the
    first landmark, HIGL's pick from the agent's position."""
    nodes, dists, successor = graph
    n = nodes.shape[0] - 1
    vf = components.planner_value_fn()
    obs = b.env_state.obs
    cfg = components.planner_config
    _, first = planner.select_on_graph(vf, nodes, dists, obs[:2], cfg, current_obs=obs)
    b = b.replace(
        graph_built=jnp.bool_(True), nodes=nodes, successor=successor, to_goal=dists[:, n]
    )
    return _follow(b, first)


def _follow(b: Blackboard, landmark: jax.Array) -> Blackboard:
    """`b` following `landmark`: its progress counters restarted from the agent's position."""
    return b.replace(
        landmark=landmark,
        best_dist=jnp.linalg.norm(_xy(b) - b.nodes[landmark]),
        stalled=jnp.int32(0),
    )


def get_lk(components: Components, config: ExecConfig, b: Blackboard) -> Blackboard:
    """GetLk's work (module doc): the next landmark from the agent's position in the graph."""
    xy, obs = _xy(b), b.env_state.obs
    n = b.nodes.shape[0] - 1
    node = jnp.arange(n + 1)
    reached = jnp.linalg.norm(xy - b.nodes[b.landmark]) < config.lk_close
    # a landmark left unreached is blocked until one is reached (the agent is elsewhere then)
    blocked = jnp.where(reached, False, b.blocked | (node == b.landmark))
    near = (jnp.linalg.norm(b.nodes - xy, axis=-1) < config.lk_close) & (node < n)
    vf = components.planner_value_fn()
    v = vf(
        jnp.broadcast_to(xy, b.nodes.shape), b.nodes, jnp.broadcast_to(obs, (n + 1,) + obs.shape)
    )
    nxt = planner.select_from_position(v, b.to_goal, components.planner_config, blocked | near)
    # a new landmark makes the subgoal stale (it pointed at the previous one)
    moves = jnp.where(nxt == b.landmark, b.moves, jnp.int32(components.k))
    return _follow(b.replace(blocked=blocked, moves=moves), nxt)


def move_parts(
    components: Components, env: Any, config: ExecConfig = ExecConfig()
) -> tuple[Callable[[Blackboard], Any], Callable[[Blackboard], Blackboard]]:
    """`SafeMoveTo`'s two halves: `count(b) -> (status, b)`, the move counted (RUNNING until the
    k-th move since the subgoal, then SUCCESS; moves and steps), and `move(b) -> b`, the move
    made (the low-level action, the shield over it, one env step and what follows from it). The
    leaf is `move` after `count`; the executor may run `move` at the end of the tick instead
    (`ExecConfig.defer_move`), as nothing `count` returns depends on it."""
    success, running = jnp.int8(bt.Status.SUCCESS), jnp.int8(bt.Status.RUNNING)
    k = components.k
    shield = None if config.shield is None else Shield(env, config.shield)

    def count(b: Blackboard):
        moves = b.moves + 1
        return jnp.where(moves >= k, success, running), b.replace(moves=moves, steps=b.steps + 1)

    def move(b: Blackboard) -> Blackboard:
        obs = b.env_state.obs
        raw = components.low_action(obs[None], b.subgoal[None])[0]
        action, scale = raw, jnp.float32(1)
        if shield is not None:  # the decorator over the move: the nearest safe action
            iv = shield(b.env_state, raw)
            action, scale = iv.action, iv.scale
        nxt = env.step(b.env_state, action)
        # HIGL carries the relative subgoal: sg' = ag + sg - ag'
        subgoal = obs[:2] + b.subgoal - nxt.obs[:2]
        dist = jnp.linalg.norm(nxt.obs[:2] - b.nodes[b.landmark])
        progressed = dist < b.best_dist - config.progress
        return b.replace(
            env_state=nxt,
            subgoal=subgoal,
            best_dist=jnp.where(progressed, dist, b.best_dist),
            stalled=jnp.where(progressed, 0, b.stalled + 1),
            action=action,
            raw_action=raw,
            shield_scale=scale,
            violations=b.violations + nxt.metrics["safety/violations"],
        )

    return count, move


def fig3_leaves(
    components: Components,
    env: Any,
    config: ExecConfig = ExecConfig(),
    shared_goal: jax.Array | None = None,
) -> dict[str, Callable[[Blackboard], Any]]:
    """The real Fig. 3 leaves on `Blackboard`, keyed by node name.

    env: the Point Maze (`reset`, `step`; success and violations are read from the states'
    `metrics["success"]` and `metrics["safety/violations"]`). shared_goal [2]: every episode's goal, when
    the batch shares one (CompLkGraph then builds one graph for the batch).
    """
    success = jnp.int8(bt.Status.SUCCESS)
    k = components.k
    if shared_goal is not None and components.num_landmarks > 0:
        # the batch's one graph, computed once here rather than on every tick of CompLkGraph
        # (a tree other than Fig. 3 may tick it often)
        graph = goal_graph(components, shared_goal)

        def comp(b):
            return success, comp_lk_graph_on(components, b, graph)
    else:

        def comp(b):
            return success, comp_lk_graph(components, b, shared_goal)

    def safe_get_sg(b: Blackboard):
        obs = b.env_state.obs
        target = b.nodes[b.landmark]
        sg = components.subgoal(obs[None], target[None])[0]
        return success, b.replace(subgoal=sg, moves=jnp.int32(0))

    count_move, move = move_parts(components, env, config)

    def safe_move_to(b: Blackboard):
        status, b = count_move(b)
        return status, move(b)

    return {
        "LkGraph?": lambda b: b.graph_built,
        "CompLkGraph": comp,
        "Done?": lambda b: b.env_state.metrics["success"] > 0,
        "LkClose?": lambda b: jnp.linalg.norm(_xy(b) - b.nodes[b.landmark]) < config.lk_close,
        "LkUnreachable?": lambda b: b.stalled >= config.stuck_moves,
        "GetLk": lambda b: (success, get_lk(components, config, b)),
        "NotReadyForSG?": lambda b: b.moves < k,
        "SafeGetSG": safe_get_sg,
        "SafeMoveTo": safe_move_to,
    }


def execution_tree(
    components: Components,
    env: Any,
    config: ExecConfig = ExecConfig(),
    shared_goal: jax.Array | None = None,
) -> bt.Node:
    """The Fig. 3 execution EBT with the real leaves over `components` in `env`;
    shared_goal: see `fig3_leaves`."""
    return fig3_tree(fig3_leaves(components, env, config, shared_goal))
