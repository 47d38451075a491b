"""Batched execution of trained components: by the Fig. 3 tree, or by the policies alone (docs/design.md#agents).

Both executors run `num_episodes` episodes (of one goal, or each of its own) in lockstep under jit and return the
trainer's per-episode statistics (`success`, `violations`, `steps`, float32 [E]) and, when
`record`, per-step records `[E, T, ...]` for explanations (`ebt_jax.explain`).

- `execute_tree`: one env step per tick in which `SafeMoveTo` acts. Each env-step slot runs a
  bounded tick-until-action loop, a `lax.while_loop` on "some episode still needs an action"
  with a cap of `max_ticks_per_step` ticks: most slots take one tick (two when `GetLk` switches
  landmark, as that tick ends without an action), so a while loop pays for the ticks that
  happen, where a fixed-trip scan would tick the cap every slot (the cost of the tree's control
  flow, even with every leaf skipped by `bt.tick_batch`). An episode whose loop hits the cap
  without an action loses that slot (or ends there, with `end_on_stall`), and is counted in
  `stalls`, never hidden. Episodes end when `Done?` succeeds or after `episode_length` env steps. Every step is paired with the trace of
  the tick that produced it.
- `execute_policy`: HIGL's evaluation, the subgoal policy conditioned on the final goal every k
  steps and no landmarks; it ends an episode at the same points (success radius, episode
  length), so with the landmark path reduced to the goal alone both give the same actions.
"""

from __future__ import annotations

import functools
import os
import re
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax import lax

from ebt_jax import bt
from ebt_jax.agents.ebt.components import Components
from ebt_jax.agents.ebt.shield import Shield, ShieldConfig
from ebt_jax.agents.ebt.tree import (
    ACTIONS,
    CONDITIONS,
    MOVE,
    ExecConfig,
    execution_tree,
    fig3_leaves,
    fig3_tree,
    init_blackboard,
    move_parts,
)
from ebt_jax.agents.registry import EXECUTORS


@struct.dataclass
class StepRecords:
    """Per env-step slot records, arrays [E, T, ...] (T = episode_length).

    valid bool: an env step happened in the slot; xy / next_xy [2]: position before / after it;
    action [2]; subgoal [2] absolute subgoal the action went to; landmark int32 node index of the
    current landmark (tree; -1 for the policy executor, whose target is the goal); target [2]
    the position the subgoal policy was conditioned on; violation float32 of the step;
    tree only (None for the policy executor): status int8 [N] of the tick in which SafeMoveTo
    acted, INVALID for the nodes that tick did not tick (py_trees' convention), ticked bool [N]
    nodes ticked by any tick of the slot, acted int32 the action node of the acting tick, ticks
    int32 ticks in the slot, done bool Done? succeeded in the slot; tick_status int8 [K, N] and
    tick_ticked bool [K, N] every tick of the slot (K = max_ticks_per_step; INVALID / False for
    nodes not ticked and ticks that did not happen); blackboard values after the slot: dist to
    the landmark, best_dist, stalled (LkUnreachable?'s counters) and moves; both executors:
    raw_action [2] the action the policy asked for and shield_scale [] the shield's scale of its
    forward command (1: unchanged, or no shield).
    """

    valid: jax.Array
    xy: jax.Array
    next_xy: jax.Array
    action: jax.Array
    subgoal: jax.Array
    landmark: jax.Array
    target: jax.Array
    violation: jax.Array
    status: jax.Array | None = None
    ticked: jax.Array | None = None
    acted: jax.Array | None = None
    ticks: jax.Array | None = None
    done: jax.Array | None = None
    tick_status: jax.Array | None = None
    tick_ticked: jax.Array | None = None
    raw_action: jax.Array | None = None
    shield_scale: jax.Array | None = None
    dist: jax.Array | None = None
    best_dist: jax.Array | None = None
    stalled: jax.Array | None = None
    moves: jax.Array | None = None


@struct.dataclass
class Execution:
    """What an executor returns. stats: {"success", "violations", "steps"} float32 [E] (as the
    trainer's evaluation), plus "ticks" and "stalls" for the tree; records: StepRecords or None;
    start_xy [E, 2]; nodes [E, L + 1, 2] the graph nodes (tree; landmarks then the goal);
    successor [E, L + 1] the graph's best next node from each node (tree: the planned path);
    end_status int8 [E, N] the statuses after the episode's last tick (tree)."""

    stats: dict[str, jax.Array]
    records: StepRecords | None
    start_xy: jax.Array
    nodes: jax.Array | None = None
    successor: jax.Array | None = None
    end_status: jax.Array | None = None


@functools.cache
def display_program() -> bt.Program:
    """The Fig. 3 tree compiled over placeholder leaves: node names and shape for displays of
    traces (`bt.unicode_tree(display_program(), status)`); never ticked."""
    conds = {n: (lambda b: b) for n in CONDITIONS}
    acts = {n: (lambda b: (jnp.int8(bt.Status.SUCCESS), b)) for n in ACTIONS}
    return bt.compile(fig3_tree({**conds, **acts}))


def node_names() -> tuple[str, ...]:
    """Pre-order node names of the Fig. 3 tree (as in traces)."""
    return tuple(display_program().node_names)


# The leaf table every executed structure is written over: Fig. 3's leaves in this order.
LEAF_NAMES = CONDITIONS + ACTIONS


def leaf_table(leaf_fns: Any) -> bt.LeafTable:
    """The Fig. 3 leaf table (`LEAF_NAMES` order) over leaf functions keyed by name."""
    return bt.LeafTable(
        [bt.Condition(n, leaf_fns[n]) for n in CONDITIONS]
        + [bt.Action(n, leaf_fns[n]) for n in ACTIONS]
    )


@functools.cache
def structure_table() -> bt.LeafTable:
    """The Fig. 3 leaf table over placeholder functions: the table structures given to
    `execute_tree(program=...)` are compiled or assembled over (the executor binds the real
    leaves by name)."""
    conds = {n: (lambda b: b) for n in CONDITIONS}
    acts = {n: (lambda b: (jnp.int8(bt.Status.SUCCESS), b)) for n in ACTIONS}
    return leaf_table({**conds, **acts})


def fig3_structure(max_nodes: int | None = None) -> bt.Program:
    """The Fig. 3 tree compiled over `structure_table()` with node budget `max_nodes`."""
    table = structure_table()
    leaves = {leaf.name: leaf.fn for leaf in table.leaves}
    return bt.compile(fig3_tree(leaves), max_nodes, leaves=table)


# The node budget of a tree read from a file (`read_tree`): room for hand-written trees well
# beyond Fig. 3's size; a larger file is refused before compiling (every recorded step of an
# explanation carries [ticks, nodes] statuses, and the tick's code grows with the nodes).
MAX_TREE_NODES = 40


def read_tree(path: str, max_nodes: int = MAX_TREE_NODES) -> bt.Program:
    """A user-defined execution tree: the BehaviorTree.CPP XML file at `path` (as
    `bt.to_btcpp_xml` and `ebt-jax evolve` write it) over `structure_table()`, exactly its
    nodes, for `run(..., program=)`. Any problem (malformed XML, an unknown node kind or leaf,
    a decorator without one child, an empty composite, more than `max_nodes` nodes) is a
    `bt.TreeFileError` (ValueError) naming the file, before anything compiles."""
    return bt.read_tree_file(path, structure_table(), max_nodes)


def tree_stem(path: str) -> str:
    """The label of a tree file in output names and table rows: its base name without the
    extension, characters other than letters, digits, '-' and '_' as '_'."""
    stem = os.path.splitext(os.path.basename(path))[0]
    return re.sub(r"[^A-Za-z0-9_-]", "_", stem) or "tree"


def _bind(program: bt.Program, table: bt.LeafTable) -> bt.Program:
    """`program` (over `structure_table()`, arrays [N] or [E, N]) over the real leaves."""
    if program.leaves is not structure_table():
        raise ValueError(
            "execute_tree: program must be compiled or assembled over "
            "ebt_jax.agents.ebt.execute.structure_table() (the Fig. 3 leaf table)"
        )
    return _over(program, table)


def _with_leaf(program: bt.Program, leaf: bt.Condition | bt.Action) -> bt.Program:
    """`program` with its leaf-table entry of `leaf.name` replaced by `leaf` (same order)."""
    return _over(
        program, bt.LeafTable([leaf if x.name == leaf.name else x for x in program.leaves.leaves])
    )


def _over(program: bt.Program, table: bt.LeafTable) -> bt.Program:
    """`program`'s structure over leaf table `table`."""
    children, (_, max_nodes, names) = program.tree_flatten()
    return bt.Program.tree_unflatten((table, max_nodes, names), children)


def _goals(goal: Any, num_episodes: int) -> jax.Array:
    """The goal [2] of every episode, or one per episode [num_episodes, 2], as float32."""
    goal = jnp.asarray(goal, jnp.float32)
    if goal.shape not in ((2,), (num_episodes, 2)):
        raise ValueError(
            f"goal must be one (x, y) point or one per episode ({num_episodes}, 2), "
            f"got shape {goal.shape}"
        )
    return goal


def goal_batch(goals: Any, key: jax.Array, episodes: int) -> tuple[jax.Array, jax.Array]:
    """Several goals' episodes as one batch: (goal per episode [G * episodes, 2], episode keys
    [G * episodes, 2]), goal g's episodes starting from ``split(key, episodes)``, the starts a
    run of that goal alone gives them."""
    goals = np.asarray(goals, np.float32).reshape(-1, 2)
    per_episode = jnp.asarray(np.repeat(goals, episodes, axis=0))
    return per_episode, jnp.tile(jax.random.split(key, episodes), (len(goals), 1))


def _reset(env: Any, goal: jax.Array, key: jax.Array, num_episodes: int):
    """Episode starts from one key (split), or from per-episode keys [num_episodes, 2], to the
    goal [2] of all or each episode's [num_episodes, 2]."""
    keys = key if jnp.ndim(key) == 2 else jax.random.split(key, num_episodes)
    if keys.shape[0] != num_episodes:
        raise ValueError(f"{keys.shape[0]} episode keys for {num_episodes} episodes")
    goals = jnp.broadcast_to(goal, (num_episodes, 2))
    return jax.vmap(lambda kk, g: env.reset(kk, goal=g))(keys, goals)


def execute_tree(
    components: Components,
    env: Any,
    goal: jax.Array,
    key: jax.Array,
    num_episodes: int,
    config: ExecConfig | None = None,
    record: bool = False,
    program: bt.Program | None = None,
) -> Execution:
    """Execute `num_episodes` episodes to `goal` [2] by the Fig. 3 tree, batched (jit-able).

    goal: [2] for every episode, or one per episode [E, 2] (e.g. several goals' episodes in one
    batch; each episode's landmark graph then has its own goal node, while the one goal of a
    shared-goal batch gets a single graph for the batch).
    key: one key (split into the episodes' starts) or per-episode keys [E, 2].
    program: another structure over `structure_table()` (compiled or assembled; arrays [N],
    or [E, N] for one structure per episode, traced or not) executed with the same leaves;
    None: Fig. 3. An env step happens when `SafeMoveTo` acts; an episode ends when a `Done?`
    node succeeds or after `episode_length` steps. Goals are not checked here (traced); `run`
    checks them on the host first.
    """
    config = ExecConfig() if config is None else config
    E, T = num_episodes, env.episode_length
    goal = _goals(goal, E)
    shared = goal if goal.ndim == 1 else None  # per-episode goals: the blackboard's
    env0 = _reset(env, goal, key, E)
    bb0 = jax.vmap(lambda s: init_blackboard(components, s))(env0)
    example = jax.tree.map(lambda x: x[0], bb0)
    if program is None:
        program = bt.compile(
            execution_tree(components, env, config, shared_goal=shared), example_blackboard=example
        )
    else:
        table = leaf_table(fig3_leaves(components, env, config, shared_goal=shared))
        bt.validate_leaves(table, example)
        program = _bind(program, table)
    # SafeMoveTo's move at the end of the slot (ExecConfig.defer_move): the leaf only counts it
    defer = config.defer_move and bt.ends_its_tick(
        program, MOVE, (bt.Status.SUCCESS, bt.Status.RUNNING)
    )
    if defer:
        count_move, move = move_parts(components, env, config)
        program = _with_leaf(program, bt.Action(MOVE, count_move))
    done_leaf = program.leaves.index["Done?"]
    is_done = jnp.asarray(program.leaf) == done_leaf  # [N] or [E, N]
    n_nodes = program.max_nodes
    compact = config.compact(E)
    if jnp.ndim(program.kind) == 2:  # one structure per episode
        state0 = bt.init(program)
    else:
        state0 = jax.vmap(lambda _: bt.init(program))(jnp.arange(E))
    success, invalid = jnp.int8(bt.Status.SUCCESS), jnp.int8(bt.Status.INVALID)
    K = config.max_ticks_per_step
    snaps0 = (
        (jnp.zeros((E, K, n_nodes), jnp.int8), jnp.zeros((E, K, n_nodes), bool)) if record else ()
    )
    rows = jnp.arange(E)

    def slot(carry, _):
        state, bb, finished, ticks, stalls, end_status = carry
        pending0 = ~finished & (bb.steps < T)
        xy0 = bb.env_state.obs[:, :2]

        def more(c):
            n, pending = c[0], c[1]
            return (n < config.max_ticks_per_step) & jnp.any(pending)

        def tick(c):
            n, pending, state, bb, moved, done, status, ticked, acted, count, snaps = c
            steps = bb.steps
            _, state, bb, tr = bt.tick_batch(program, state, bb, mask=pending, compact=compact)
            m = bb.steps > steps  # SafeMoveTo acted: the one leaf that steps the env
            d = jnp.any(tr.ticked & (tr.status == success) & is_done, axis=-1)
            # this tick's snapshot: nodes it did not tick are INVALID (py_trees' convention)
            snap = jnp.where(tr.ticked, tr.status, invalid)
            if record:
                snaps = (snaps[0].at[:, n].set(snap), snaps[1].at[:, n].set(tr.ticked))
            return (
                n + 1,
                pending & ~m & ~d,
                state,
                bb,
                moved | m,
                done | d,
                jnp.where(m[:, None], snap, status),
                ticked | tr.ticked,
                jnp.where(m, tr.acted, acted),
                count + pending.astype(jnp.int32),
                snaps,
            )

        false = jnp.zeros((E,), bool)
        c0 = (
            jnp.int32(0),
            pending0,
            state,
            bb,
            false,
            false,
            jnp.zeros((E, n_nodes), jnp.int8),
            jnp.zeros((E, n_nodes), bool),
            jnp.full((E,), -1, jnp.int32),
            jnp.zeros((E,), jnp.int32),
            snaps0,
        )
        _, left, state, bb, moved, done, status, ticked, acted, count, snaps = lax.while_loop(
            more, tick, c0
        )
        if defer:  # nothing ticked after the move in its tick, nor in the slot after that tick
            bb = bt.map_masked(move, moved, bb, bb, (compact or ()) if config.compact_move else ())
        ticked_now = pending0
        end_status = jnp.where(ticked_now[:, None], state.status, end_status)
        finished = finished | done | (bb.steps >= T)
        if config.end_on_stall:
            finished = finished | (left & pending0)
        next_xy = bb.env_state.obs[:, :2]
        rec = None
        if record:
            rec = StepRecords(
                valid=moved,
                xy=xy0,
                next_xy=next_xy,
                action=bb.action,
                # the absolute subgoal of the action: next position + carried relative subgoal
                subgoal=next_xy + bb.subgoal,
                landmark=bb.landmark,
                target=bb.nodes[rows, bb.landmark],
                violation=jnp.where(moved, bb.env_state.metrics["safety/violations"], 0.0),
                status=status,
                ticked=ticked,
                acted=acted,
                ticks=count,
                done=done,
                raw_action=bb.raw_action,
                shield_scale=jnp.where(moved, bb.shield_scale, 1.0),
                tick_status=snaps[0],
                tick_ticked=snaps[1],
                dist=jnp.linalg.norm(next_xy - bb.nodes[rows, bb.landmark], axis=-1),
                best_dist=bb.best_dist,
                stalled=bb.stalled,
                moves=bb.moves,
            )
        carry = (state, bb, finished, ticks + count, stalls + (left & pending0), end_status)
        return carry, rec

    zeros = jnp.zeros((E,), jnp.int32)
    c0 = (state0, bb0, jnp.zeros((E,), bool), zeros, zeros, state0.status)
    (state, bb, _, ticks, stalls, end_status), rec = lax.scan(slot, c0, None, length=T)
    stats = {
        "success": bb.env_state.metrics["success"],
        "violations": bb.violations,
        "steps": bb.steps.astype(jnp.float32),
        "ticks": ticks.astype(jnp.float32),
        "stalls": stalls.astype(jnp.float32),
    }
    records = None if rec is None else jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), rec)
    return Execution(
        stats=stats,
        records=records,
        start_xy=env0.obs[:, :2],
        nodes=bb.nodes,
        successor=bb.successor,
        end_status=end_status,
    )


def execute_policy(
    components: Components,
    env: Any,
    goal: jax.Array,
    key: jax.Array,
    num_episodes: int,
    record: bool = False,
    shield: ShieldConfig | None = None,
) -> Execution:
    """Execute `num_episodes` episodes to `goal` [2] (or one per episode, [E, 2]) as HIGL
    evaluates (jit-able): the subgoal policy conditioned on the final goal every k steps, no
    landmarks; `shield`: its actions pass the safety `Shield` first (None: off)."""
    E, T, k = num_episodes, env.episode_length, components.k
    goal = _goals(goal, E)
    env0 = _reset(env, goal, key, E)
    goals = jnp.broadcast_to(goal, (E, 2))

    def slot(carry, _):
        env_state, sg, moves, finished, violations, steps = carry
        obs = env_state.obs
        xy = obs[:, :2]
        finished = finished | (env_state.metrics["success"] > 0) | (steps >= T)
        active = ~finished

        def pick(new, old):
            m = jnp.reshape(active, active.shape + (1,) * (jnp.ndim(new) - 1))
            return jnp.where(m, new, old)

        def move(operands):
            env_state, sg, moves = operands
            need = moves >= k
            # the subgoal policy runs on the steps where some episode needs a subgoal (every k)
            sg = lax.cond(
                jnp.any(need),
                lambda: jnp.where(need[:, None], components.subgoal(obs, goals), sg),
                lambda: sg,
            )
            moves = jnp.where(need, 0, moves)
            raw = components.low_action(obs, sg)
            action, scale = raw, jnp.ones((E,), jnp.float32)
            if shield is not None:
                iv = jax.vmap(Shield(env, shield))(env_state, raw)
                action, scale = iv.action, iv.scale
            nxt = jax.vmap(env.step)(env_state, action)
            new_sg = xy + sg - nxt.obs[:, :2]
            viol = jnp.where(active, nxt.metrics["safety/violations"], 0.0)
            # as the tree's records: the absolute subgoal is next position + carried subgoal
            abs_sg = nxt.obs[:, :2] + new_sg
            new = (jax.tree.map(pick, nxt, env_state), pick(new_sg, sg), pick(moves + 1, moves))
            return new, (action, abs_sg, viol, raw, jnp.where(active, scale, 1.0))

        def idle(operands):
            z2 = jnp.zeros((E, 2), jnp.float32)
            return operands, (z2, z2, jnp.zeros((E,), jnp.float32), z2, jnp.ones((E,)))

        # once every episode has ended, the remaining slots cost nothing
        (env_state, sg, moves), (action, abs_sg, viol, raw, scale) = lax.cond(
            jnp.any(active), move, idle, (env_state, sg, moves)
        )
        out = (env_state, sg, moves, finished, violations + viol, steps + active.astype(jnp.int32))
        rec = None
        if record:
            rec = StepRecords(
                valid=active,
                xy=xy,
                next_xy=env_state.obs[:, :2],
                action=action,
                subgoal=abs_sg,
                landmark=jnp.full((E,), -1, jnp.int32),
                target=goals,
                violation=viol,
                raw_action=raw,
                shield_scale=scale,
            )
        return out, rec

    zeros = jnp.zeros((E,), jnp.int32)
    c0 = (env0, jnp.zeros((E, 2), jnp.float32), jnp.full((E,), k, jnp.int32), jnp.zeros((E,), bool))
    c0 = c0 + (jnp.zeros((E,), jnp.float32), zeros)
    (env_state, _, _, _, violations, steps), rec = lax.scan(slot, c0, None, length=T)
    stats = {
        "success": env_state.metrics["success"],
        "violations": violations,
        "steps": steps.astype(jnp.float32),
    }
    records = None if rec is None else jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), rec)
    return Execution(stats=stats, records=records, start_xy=env0.obs[:, :2])


def _structure_key(program: bt.Program) -> tuple:
    """A static, hashable form of one program over `structure_table()` (its encoding and node
    names), so that `_run_jit` specialises to the structure as it does to Fig. 3."""
    if program.leaves is not structure_table():
        raise ValueError(
            "run: program must be compiled or assembled over "
            "ebt_jax.agents.ebt.execute.structure_table() (see read_tree)"
        )
    if np.ndim(program.kind) != 1:
        raise ValueError("run: program must be one structure (arrays [N]), not a stack")
    enc = bt.encoding(program)
    count = program.num_nodes
    arrays = tuple(
        tuple(int(x) for x in np.asarray(enc[f])) for f in ("kind", "param", "leaf", "arity")
    )
    return arrays + (tuple(program.node_names[:count]),)


@functools.cache
def _structure_program(key: tuple) -> bt.Program:
    *arrays, names = key
    kind, param, leaf, arity = (np.asarray(a, np.int32) for a in arrays)
    return bt.assemble(kind, param, leaf, arity, structure_table(), node_names=names)


@functools.partial(
    jax.jit, static_argnames=("executor", "env", "num_episodes", "config", "record", "structure")
)
def _run_jit(components, goal, key, *, executor, env, num_episodes, config, record, structure=None):
    if executor == "tree":
        program = None if structure is None else _structure_program(structure)
        return execute_tree(components, env, goal, key, num_episodes, config, record, program)
    return execute_policy(components, env, goal, key, num_episodes, record, config.shield)


def run(
    executor: str,
    components: Components,
    env: Any,
    goal: Any,
    key: jax.Array,
    num_episodes: int,
    config: ExecConfig | None = None,
    record: bool = False,
    program: bt.Program | None = None,
) -> Execution:
    """`execute_tree` or `execute_policy` (`executor` in "tree" | "policy"), jitted, after host
    checks. goal: [2] for every episode or one per episode [num_episodes, 2]; an unknown
    executor, a goal of the wrong shape, inside a wall or out of bounds raise
    ValueError before anything compiles. program: the tree executor's structure (one program
    over `structure_table()`, e.g. `read_tree`'s; None: Fig. 3), compiled specialised to it."""
    config = ExecConfig() if config is None else config
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}; choose one of {EXECUTORS}")
    if program is not None and executor != "tree":
        raise ValueError(f"a tree structure is executed by the tree executor, not {executor!r}")
    if not isinstance(num_episodes, int) or num_episodes < 1:
        raise ValueError(f"num_episodes must be a positive int, got {num_episodes!r}")
    g = _goals(goal, num_episodes)
    env.check_goals(np.unique(np.asarray(g).reshape(-1, 2), axis=0))
    return _run_jit(
        components,
        g,
        key,
        executor=executor,
        env=env,
        num_episodes=num_episodes,
        config=config,
        record=record,
        structure=None if program is None else _structure_key(program),
    )
