"""The paper-style reference stack (docs/design.md#benchmarks): py_trees ticking the Fig. 3 tree, MuJoCo C stepping
the same MJCF in the same wall model, the same policies in numpy, one episode at a time in Python.

    python -m benchmarks.reference_pytrees [--episodes 2] [--episode-length 500]

What is the same as ebt-jax's tree executor (`ebt_jax.agents.ebt.execute_tree`), by construction:

- **Tree**: `bt.to_py_trees(ebt.execute.display_program())`, i.e. the compiled Fig. 3 program
  (`ebt.fig3_tree`, the one definition) converted node for node (names, kinds, memory flags),
  with each leaf a py_trees `Behaviour` whose `update()` calls the numpy version of that leaf.
- **Physics**: `ebt_jax.envs.reference.CPointMaze` (`mujoco.mj_step` on `env.mj_model`, the
  env's own MJCF; `walls="higl"`: qpos set to the target keeping qvel, one step, xy put back
  when the centre is in a wall box); readings from the model's rangefinders; observation,
  violation (point clearance from the maze's numpy SDF) and success radius as the env's.
- **Policies**: the flax parameters exported to numpy arrays; ReLU MLPs with `scale * tanh`
  actors and min-of-twin critics, the same masking of the first obs dims as `td3`
  (`NumpyComponents.from_components`). Scripted components (`ebt.scripted`) have numpy twins too.
- **CompLkGraph**: numpy ports of `hrl.planner` (cap, cut with best-incoming reserve, soft or
  hard max-plus squarings with goal columns, HIGL's first pick, next-on-path), over the same
  landmark states as the Components (FPS happens once, on the ebt-jax side).
- **Episodes**: the executor's slot loop (tick until SafeMoveTo acts or Done? succeeds, at most
  `max_ticks_per_step` ticks per env-step slot, `episode_length` slots), from the same start
  states (`env.reset` with the executor's keys).

Differences: float64 physics (MuJoCo C) vs float32 (MJX); numpy float32 networks vs XLA.
Rows: `reference_agent_steps_per_s` (env steps / wall second, everything included).
Writes benchmarks/results/reference_pytrees.json.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import py_trees
import tyro

from benchmarks._common import write_results
from ebt_jax import bt
from ebt_jax.agents import ebt
from ebt_jax.agents.ebt import scripted
from ebt_jax.agents.higl import acting
from ebt_jax.envs.maze import HIGL_WALLS, _np_sdf
from ebt_jax.envs.reference import CPointMaze
from ebt_jax.hrl.planner import PlannerConfig

# ----- numpy networks ------------------------------------------------------------------------


def _dense_layers(tree: dict, stacked: bool = False) -> list[tuple[np.ndarray, np.ndarray]]:
    """[(kernel, bias)] of Dense_0..n-1 in a flax param dict (float32 numpy)."""
    n = len(tree)
    out = []
    for i in range(n):
        layer = tree[f"Dense_{i}"]
        out.append((np.asarray(layer["kernel"], np.float32), np.asarray(layer["bias"], np.float32)))
    return out


def mlp_np(layers: list[tuple[np.ndarray, np.ndarray]], x: np.ndarray) -> np.ndarray:
    """ReLU MLP (no activation after the last layer): x [..., in] -> [..., out], float32."""
    h = x
    for i, (w, b) in enumerate(layers):
        h = h @ w + b
        if i < len(layers) - 1:
            h = np.maximum(h, 0.0)
    return h


@dataclasses.dataclass(frozen=True)
class NumpyTD3:
    """One TD3 level in numpy: the actor's layers, the twin critic's layers (leading [2]), the
    action scale and the number of masked leading obs dims (`td3.TD3Config.masked_obs_dims`)."""

    # actor [(kernel [in, out], bias [out])]
    actor: list
    # twin critic [(kernel [2, in, out], bias [2, out])]
    critic: list
    # actor output = scale * tanh(.)
    scale: float
    # first obs dims zeroed before the networks (HIGL no_xy)
    masked: int

    @classmethod
    def export(cls, config, td3_state) -> NumpyTD3:
        """From a `td3.TD3Config` and `td3.TD3State` (flax params -> numpy arrays)."""
        return cls(
            actor=_dense_layers(td3_state.actor_params["params"]["MLP_0"]),
            critic=_dense_layers(td3_state.critic_params["params"]),
            scale=float(config.action_scale),
            masked=int(config.masked_obs_dims),
        )

    def _mask(self, obs: np.ndarray) -> np.ndarray:
        if self.masked == 0:
            return obs
        obs = obs.copy()
        obs[..., : self.masked] = 0.0
        return obs

    def act(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """obs [..., O], goal [..., G] -> scale * tanh(MLP) [..., A]."""
        x = np.concatenate([self._mask(obs), goal], axis=-1).astype(np.float32)
        return (self.scale * np.tanh(mlp_np(self.actor, x))).astype(np.float32)

    def q_min(self, obs: np.ndarray, goal: np.ndarray, action: np.ndarray) -> np.ndarray:
        """min(Q1, Q2) [...] of concat(masked obs, goal, action)."""
        x = np.concatenate([self._mask(obs), goal, action], axis=-1).astype(np.float32)
        qs = [mlp_np([(w[h], b[h]) for w, b in self.critic], x)[..., 0] for h in range(2)]
        return np.minimum(qs[0], qs[1])


# ----- numpy components --------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class NumpyComponents:
    """The EBT's learned components as numpy callables (same signatures as `ebt.Components`).

    landmark_obs float32 [L, O]; low_action(obs [B, O], subgoal [B, 2]) -> [B, 2];
    subgoal(obs [B, O], target [B, 2]) -> [B, 2]; pair_value(src_obs [P, O], src_xy [P, 2],
    dst_xy [P, 2]) -> [P].
    """

    # [L, O] coverage-landmark states (the same as the Components')
    landmark_obs: np.ndarray
    # deterministic low-level action
    low_action: Callable[[np.ndarray, np.ndarray], np.ndarray]
    # relative subgoal towards a target
    subgoal: Callable[[np.ndarray, np.ndarray], np.ndarray]
    # min twin low-level value of a pair
    pair_value: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
    # planner settings (hrl.planner.PlannerConfig)
    planner_config: PlannerConfig
    # subgoal period (moves per subgoal)
    k: int

    @classmethod
    def from_components(cls, components: ebt.Components, env: Any) -> NumpyComponents:
        """numpy twins of `components`: HIGL agents (`ebt.from_higl`: parameters exported) or
        `ebt.scripted.scripted_components`. Anything else: ValueError (no numpy twin known)."""
        fn = components.low_action_fn
        lm = np.asarray(components.landmark_obs, np.float32)
        common = dict(landmark_obs=lm, planner_config=components.planner_config, k=components.k)
        if isinstance(fn, functools.partial) and fn.func is acting.low_action:
            agent, state = fn.args[0], components.params
            low = NumpyTD3.export(agent.configs.low, state.low)
            high = NumpyTD3.export(agent.configs.high, state.high)

            def pair_value(src_obs, src_xy, dst_xy):
                rel = (dst_xy - src_xy).astype(np.float32)
                return low.q_min(src_obs, rel, low.act(src_obs, rel))

            return cls(low_action=low.act, subgoal=high.act, pair_value=pair_value, **common)
        if isinstance(fn, functools.partial) and fn.func is scripted._steer:
            move = float(fn.args[0])
            reach = float(components.subgoal_fn.args[0])
            maze = env.maze
            return cls(
                low_action=functools.partial(_steer_np, move),
                subgoal=functools.partial(_towards_np, reach),
                pair_value=functools.partial(_line_value_np, maze, maze.bounds, move),
                **common,
            )
        raise ValueError(
            f"NumpyComponents: no numpy twin for low_action_fn {fn!r} (HIGL agents via "
            "ebt.from_higl and ebt.scripted components are supported)"
        )


def clearance_np(maze, xy: np.ndarray, bounds=None) -> np.ndarray:
    """numpy twin of `Maze.clearance`: xy [..., 2] -> [...] (0 inside a wall or out of bounds);
    bounds: `maze.bounds` when the caller has it (the property recomputes it)."""
    xy = np.asarray(xy, np.float64)
    flat = xy.reshape(-1, 2)
    (x0, y0), (x1, y1) = maze.bounds if bounds is None else bounds
    inb = (flat[:, 0] >= x0) & (flat[:, 0] <= x1) & (flat[:, 1] >= y0) & (flat[:, 1] <= y1)
    d = np.where(inb, np.maximum(_np_sdf(maze, flat), 0.0), 0.0)
    return d.reshape(xy.shape[:-1])


def _steer_np(move_scale, obs, subgoal):
    theta = obs[..., 2]
    desired = np.arctan2(subgoal[..., 1], subgoal[..., 0])
    err = np.arctan2(np.sin(desired - theta), np.cos(desired - theta))
    turn = np.clip(err, -1.0, 1.0)
    dist = np.linalg.norm(subgoal, axis=-1)
    forward = np.clip(dist / move_scale, 0.0, 1.0) * np.maximum(np.cos(err - turn), 0.0)
    return np.stack([forward, turn], axis=-1).astype(np.float32)


def _towards_np(reach, obs, target):
    rel = target - obs[..., :2]
    dist = np.linalg.norm(rel, axis=-1, keepdims=True)
    return (rel * np.minimum(1.0, reach / np.maximum(dist, 1e-6))).astype(np.float32)


def _line_value_np(maze, bounds, move_scale, src_obs, src_xy, dst_xy):
    s = np.linspace(0.0, 1.0, scripted.LINE_SAMPLES, dtype=np.float32)
    pts = src_xy[..., None, :] + s[:, None] * (dst_xy - src_xy)[..., None, :]
    blocked = np.any(clearance_np(maze, pts, bounds) <= 0.0, axis=-1)
    steps = np.linalg.norm(dst_xy - src_xy, axis=-1) / move_scale
    return np.where(blocked, scripted.BLOCKED, -steps).astype(np.float32)


# ----- numpy planner (hrl.planner, the parts CompLkGraph uses) -----------------------------------


def _cut_reserve(v, best_in, cfg):
    thr = np.minimum(best_in, cfg.clip_v)
    return np.where(v >= thr[None, :], v, v - cfg.cut_penalty)


def build_graph_np(values, cfg, no_outgoing=None):
    """`planner.build_graph` in numpy: V [N, N] -> W [N, N]."""
    n = values.shape[0]
    eye = np.eye(n, dtype=bool)
    v = np.minimum(values, cfg.cap)
    no_out = np.zeros(n, bool) if no_outgoing is None else np.asarray(no_outgoing, bool)
    v = np.where(no_out[:, None], -cfg.cut_penalty, v)
    excluded = eye | no_out[:, None]
    best_in = np.max(np.where(excluded, -np.inf, v), axis=0)
    w = _cut_reserve(v, best_in, cfg)
    w = np.where(no_out[:, None], -cfg.cut_penalty, w)
    return np.where(eye, 0.0, w).astype(np.float32)


def _softmax(x, axis):
    m = np.max(x, axis=axis, keepdims=True)
    e = np.exp(x - m)
    return e / np.sum(e, axis=axis, keepdims=True)


def shortest_paths_goal_np(w_ll, w_lg, cfg):
    """`planner._shortest_paths_with_goal_columns` in numpy: (D_ll [L, L], D_lg [L, B])."""
    n = w_ll.shape[0]
    d0 = np.where(np.eye(n, dtype=bool), 0.0, w_ll)
    goal_col = np.arange(n + w_lg.shape[1]) >= n
    finite = np.isfinite(cfg.cut_penalty)
    never = np.finfo(np.float32).min / 4 if finite else -np.inf
    m = np.concatenate([d0, w_lg], axis=1).astype(np.float32)
    for _ in range(cfg.iterations):
        through = m[:, None, :n].swapaxes(1, 2) + m[None, :, :]
        direct = np.where(goal_col, m, never)[:, None, :]
        a = np.concatenate([through, direct], axis=1).astype(np.float32)
        if cfg.method == "hard":
            m = np.max(a, axis=1)
        elif finite:
            m = np.sum(_softmax(cfg.heat * a, 1) * a, axis=1)
        else:
            ok = np.isfinite(a)
            safe = np.where(ok, a, np.finfo(np.float32).min / 4)
            w = _softmax(cfg.heat * safe, 1)
            avg = np.sum(np.where(ok, w * a, 0.0), axis=1)
            m = np.where(np.any(ok, axis=1), avg, -np.inf)
        m = m.astype(np.float32)
    return m[:, :n], m[:, n:]


def select_from_position_np(comp: NumpyComponents, nodes, to_goal, obs, exclude=None) -> int:
    """`planner.select_from_position` from the agent at obs [O] (values by the critic)."""
    cfg, n = comp.planner_config, nodes.shape[0] - 1
    cur = np.broadcast_to(obs[:2], (n + 1, 2))
    v = comp.pair_value(np.broadcast_to(obs, (n + 1, obs.shape[0])), cur, nodes)
    v = np.minimum(v, cfg.cap)
    v = np.where(v >= cfg.clip_v, v, v - cfg.cut_penalty).astype(np.float32)
    to_goal = np.asarray(to_goal, np.float32).copy()
    to_goal[n] = 0.0
    score = (v + to_goal).astype(np.float32)
    use_goal = bool(v[n] > cfg.goal_thr)
    if exclude is not None:
        score = np.where(exclude, -np.inf, score)
        use_goal = (use_goal and not exclude[n]) or bool(np.all(exclude))
    return n if use_goal else int(np.argmax(score))


def comp_lk_graph_np(comp: NumpyComponents, goal: np.ndarray, obs: np.ndarray):
    """CompLkGraph (`ebt.tree.comp_lk_graph`) in numpy: (nodes [L + 1, 2], successor int [L + 1],
    first landmark int, to_goal [L + 1]) for the agent at obs [O] and goal [2]."""
    cfg, n = comp.planner_config, comp.landmark_obs.shape[0]
    goal = np.asarray(goal, np.float32)
    if n == 0:
        return goal[None].copy(), np.zeros(1, np.int64), 0, np.zeros(1, np.float32)
    lm_obs = comp.landmark_obs
    lm_xy = lm_obs[:, :2]

    def vf(x, y, x_obs):
        return comp.pair_value(x_obs, x, y)

    nodes = np.concatenate([lm_xy, goal[None]], axis=0)
    v_ll = vf(np.repeat(lm_xy, n, 0), np.tile(lm_xy, (n, 1)), np.repeat(lm_obs, n, 0))
    v_ll = v_ll.reshape(n, n)
    v_lg = vf(lm_xy, np.broadcast_to(goal, lm_xy.shape), lm_obs)
    values = np.zeros((n + 1, n + 1), np.float32)
    values[:n, :n], values[:n, n] = v_ll, v_lg
    weights = build_graph_np(values, cfg, no_outgoing=np.arange(n + 1) == n)
    # planner.landmark_goal_paths
    w_ll = build_graph_np(v_ll, cfg)
    v_lg1 = np.minimum(v_lg[:, None], cfg.cap)
    w_lg = _cut_reserve(v_lg1, np.max(v_lg1, axis=0), cfg)
    d_ll, d_lg = shortest_paths_goal_np(w_ll, w_lg, cfg)
    dists = np.full((n + 1, n + 1), -cfg.cut_penalty, np.float32)
    dists[:n, :n], dists[:n, n], dists[n, n] = d_ll, d_lg[:, 0], 0.0
    # planner.select_on_graph: HIGL's pick from the agent's position
    first = select_from_position_np(comp, nodes, dists[:, n], obs)
    # planner.next_on_path from every node
    successor = np.empty(n + 1, np.int64)
    for c in range(n + 1):
        score = (weights[c] + dists[:, n]).astype(np.float32)
        score[c] = -np.inf
        successor[c] = n if c == n else int(np.argmax(score))
    return nodes, successor, first, dists[:, n].copy()


# ----- the episode -------------------------------------------------------------------------------


class _Board:
    """The blackboard of one episode (the fields of `ebt.Blackboard`, as Python/numpy values)."""

    def __init__(self, comp: NumpyComponents, obs: np.ndarray, goal: np.ndarray):
        n = comp.landmark_obs.shape[0] + 1
        self.obs = obs
        self.goal = np.asarray(goal, np.float32)
        self.graph_built = False
        self.nodes = np.zeros((n, 2), np.float32)
        self.nodes[-1] = self.goal
        self.successor = np.full(n, n - 1, np.int64)
        self.to_goal = np.zeros(n, np.float32)
        self.landmark = n - 1
        self.best_dist = np.float32(np.inf)
        self.stalled = 0
        self.blocked = np.zeros(n, bool)
        self.subgoal = np.zeros(2, np.float32)
        self.moves = comp.k
        self.action = np.zeros(2, np.float32)
        self.violations = 0.0
        self.steps = 0
        # per tick: did SafeMoveTo act, did Done? succeed (the executor's slot loop reads these)
        self.moved = False
        self.done = False


class _Leaf(py_trees.behaviour.Behaviour):
    """A py_trees leaf whose update() calls a numpy leaf function on the shared board."""

    def __init__(self, name: str, fn: Callable[[], Any], condition: bool):
        super().__init__(name)
        self._fn, self._condition = fn, condition

    def update(self) -> py_trees.common.Status:
        s = py_trees.common.Status
        if self._condition:
            return s.SUCCESS if self._fn() else s.FAILURE
        return self._fn()


class ReferenceEpisode:
    """One episode of the paper-style stack: MuJoCo C env, numpy leaves, py_trees Fig. 3 tree."""

    def __init__(self, comp: NumpyComponents, env: Any, config: ebt.ExecConfig | None = None):
        self.comp, self.env = comp, env
        self.cfg = env.config
        self.exec_cfg = ebt.ExecConfig() if config is None else config
        if self.cfg.walls != HIGL_WALLS:
            raise ValueError(f"reference: walls={HIGL_WALLS!r} only, got {self.cfg.walls!r}")
        self.sim = CPointMaze(env)
        self._bounds = env.maze.bounds
        self.board: _Board | None = None
        self.root = bt.to_py_trees(ebt.execute.display_program(), self._leaf)
        self.root.setup_with_descendants()

    # obs as PointMaze._make_state builds it
    def _obs(self, qpos, qvel, displacement, t) -> np.ndarray:
        vel = {"qvel": qvel, "displacement": displacement, "zero": np.zeros(3)}
        parts = [qpos, vel[self.cfg.obs_velocity], [0.001 * t]]
        if self.cfg.sensors:
            parts.append(self.sim.readings())
        return np.concatenate(parts).astype(np.float32)

    def _leaf(self, name: str, condition: bool) -> _Leaf:
        fns = {
            "LkGraph?": lambda: self.board.graph_built,
            "CompLkGraph": self._comp_lk_graph,
            "Done?": self._done,
            "LkClose?": lambda: (
                np.linalg.norm(self.board.obs[:2] - self.board.nodes[self.board.landmark])
                < self.exec_cfg.lk_close
            ),
            "LkUnreachable?": lambda: self.board.stalled >= self.exec_cfg.stuck_moves,
            "GetLk": self._get_lk,
            "NotReadyForSG?": lambda: self.board.moves < self.comp.k,
            "SafeGetSG": self._safe_get_sg,
            "SafeMoveTo": self._safe_move_to,
        }
        if name not in fns:
            raise KeyError(f"reference: no numpy leaf for node {name!r}")
        return _Leaf(name, fns[name], condition)

    def _done(self) -> bool:
        b = self.board
        ok = bool(np.linalg.norm(b.obs[:2] - b.goal) < self.cfg.success_radius)
        b.done = b.done or ok
        return ok

    def _comp_lk_graph(self):
        b = self.board
        b.nodes, b.successor, first, b.to_goal = comp_lk_graph_np(self.comp, b.goal, b.obs)
        b.graph_built = True
        self._follow(first)
        return py_trees.common.Status.SUCCESS

    def _follow(self, landmark: int) -> None:
        b = self.board
        b.landmark = landmark
        b.best_dist = np.float32(np.linalg.norm(b.obs[:2] - b.nodes[landmark]))
        b.stalled = 0

    def _get_lk(self):
        # ebt.tree.get_lk
        b, close = self.board, self.exec_cfg.lk_close
        n = b.nodes.shape[0] - 1
        reached = np.linalg.norm(b.obs[:2] - b.nodes[b.landmark]) < close
        if reached:
            b.blocked = np.zeros_like(b.blocked)
        else:
            b.blocked = b.blocked.copy()
            b.blocked[b.landmark] = True
        near = (np.linalg.norm(b.nodes - b.obs[:2], axis=-1) < close) & (np.arange(n + 1) < n)
        nxt = select_from_position_np(self.comp, b.nodes, b.to_goal, b.obs, b.blocked | near)
        if nxt != b.landmark:
            b.moves = self.comp.k
        self._follow(nxt)
        return py_trees.common.Status.SUCCESS

    def _safe_get_sg(self):
        b = self.board
        b.subgoal = self.comp.subgoal(b.obs[None], b.nodes[b.landmark][None])[0]
        b.moves = 0
        return py_trees.common.Status.SUCCESS

    def _safe_move_to(self):
        b, d = self.board, self.sim.data
        action = self.comp.low_action(b.obs[None], b.subgoal[None])[0]
        q0 = d.qpos.copy()
        qpos = self.sim.step(action)
        dq = qpos - q0
        dq[2] = np.arctan2(np.sin(dq[2]), np.cos(dq[2]))
        b.steps += 1
        obs = self._obs(qpos, d.qvel.copy(), dq / self.cfg.dt, b.steps)
        b.subgoal = (b.obs[:2] + b.subgoal - obs[:2]).astype(np.float32)
        b.obs, b.action = obs, action
        b.violations += float(clearance_np(self.env.maze, qpos[:2], self._bounds) < self.cfg.eps)
        b.moves += 1
        dist = np.float32(np.linalg.norm(obs[:2] - b.nodes[b.landmark]))
        if dist < b.best_dist - self.exec_cfg.progress:
            b.best_dist, b.stalled = dist, 0
        else:
            b.stalled += 1
        b.moved = True
        s = py_trees.common.Status
        return s.SUCCESS if b.moves >= self.comp.k else s.RUNNING

    def run(self, qpos0, qvel0, goal) -> dict[str, Any]:
        """One episode from qpos0 [3], qvel0 [3] to goal [2]: {"success", "violations", "steps",
        "stalls", "ticks", "xy" [steps, 2] positions after each env step}."""
        self.sim.set_pose(qpos0, qvel0)
        obs = self._obs(self.sim.data.qpos.copy(), self.sim.data.qvel.copy(), np.zeros(3), 0)
        self.board = b = _Board(self.comp, obs, goal)
        # a fresh tree state per episode (py_trees: stop the tree -> every node INVALID)
        self.root.stop(py_trees.common.Status.INVALID)
        T, cap = self.env.episode_length, self.exec_cfg.max_ticks_per_step
        xy, stalls, ticks, finished = [], 0, 0, False
        for _ in range(T):
            if finished:
                break
            b.moved = b.done = False
            n = 0
            while n < cap and not (b.moved or b.done):
                self.root.tick_once()
                n += 1
            ticks += n
            stalls += int(not (b.moved or b.done))
            if b.moved:
                xy.append(b.obs[:2].copy())
            finished = b.done or b.steps >= T
        success = float(np.linalg.norm(b.obs[:2] - b.goal) < self.cfg.success_radius)
        return {
            "success": success,
            "violations": b.violations,
            "steps": b.steps,
            "stalls": stalls,
            "ticks": ticks,
            "xy": np.asarray(xy, np.float64).reshape(-1, 2),
        }


def start_states(
    env: Any, goal, key: jax.Array, num_episodes: int
) -> tuple[np.ndarray, np.ndarray]:
    """(qpos [E, 3], qvel [E, 3]) of the tree executor's episodes for (goal, key, E)."""
    goal = jnp.asarray(goal, jnp.float32)
    s = jax.vmap(lambda kk: env.reset(kk, goal=goal))(jax.random.split(key, num_episodes))
    return np.asarray(s.pipeline_state.qpos, np.float64), np.asarray(
        s.pipeline_state.qvel, np.float64
    )


def run_reference(
    components: ebt.Components,
    env: Any,
    goal,
    key: jax.Array,
    num_episodes: int,
    first: int | None = None,
    config: ebt.ExecConfig | None = None,
) -> tuple[list[dict], float]:
    """The first `first` (default all) of the executor's `num_episodes` episodes to `goal` by
    the reference stack. Returns (per-episode results of `ReferenceEpisode.run`, wall seconds of
    the episodes, start-state generation excluded)."""
    env.check_goals(np.asarray(goal, np.float32)[None])
    qpos, qvel = start_states(env, goal, key, num_episodes)
    n = num_episodes if first is None else min(first, num_episodes)
    episode = ReferenceEpisode(NumpyComponents.from_components(components, env), env, config)
    g = np.asarray(goal, np.float32)
    t0 = time.perf_counter()
    out = [episode.run(qpos[i], qvel[i], g) for i in range(n)]
    return out, time.perf_counter() - t0


@dataclasses.dataclass(frozen=True)
class ReferenceConfig:
    """The paper-style stack (MuJoCo C, numpy leaves, py_trees) executing the Fig. 3 tree."""

    # episodes executed
    episodes: int = 2
    # steps per episode
    episode_length: int = 500
    # comma-separated network widths of the executed components
    hidden: str = "300,300"
    # where the results file goes (None: benchmarks/results)
    results_dir: str | None = None


def main(argv=None) -> dict:
    from benchmarks.ebt import components_for
    from ebt_jax.envs import PointMaze

    args = tyro.cli(ReferenceConfig, args=argv, description=__doc__.split("\n\n")[0])
    if args.episodes < 1 or args.episode_length < 1:
        raise SystemExit("--episodes and --episode-length must be >= 1")
    env = PointMaze(backend="kinematic", sensors=True, episode_length=args.episode_length)
    comp = components_for(env, tuple(int(h) for h in args.hidden.split(",")))
    res, secs = run_reference(comp, env, (0.0, 8.0), jax.random.PRNGKey(1), args.episodes)
    steps = sum(r["steps"] for r in res)
    rows = [
        {
            "name": "reference_agent_steps_per_s",
            "batch": 1,
            "value": steps / secs,
            "unit": "agent steps/s",
        },
        {
            "name": "reference_success",
            "batch": args.episodes,
            "value": np.mean([r["success"] for r in res]),
            "unit": "fraction",
        },
    ]
    write_results(
        "reference_pytrees",
        rows,
        {},
        extra_versions=("mujoco", "py_trees"),
        results_dir=args.results_dir,
    )
    return {"rows": rows}


if __name__ == "__main__":
    main()
