"""HIGL's Point Maze as a batched, functional JAX environment (MuJoCo MJX or a pure-JAX twin).

API: brax.envs conventions (``reset(rng) -> State``, ``step(state, action) -> State``, ``State``
with ``pipeline_state, obs, reward, done, metrics, info``, wrappers that compose). We follow
brax 0.14's ``Env`` interface rather than subclassing its ``PipelineEnv``: that class (not
deprecated in the installed brax 0.14.2) needs a brax ``System`` from ``brax.io.mjcf`` and steps
physics for a fixed number of frames, while this env's control law has to set the point's pose
before MuJoCo resolves contacts and cast MuJoCo rays after it. ``State`` is our own
``flax.struct`` dataclass with brax's field names, so brax-style code works on it unchanged
without importing brax (a 3 s import whose pipelines we do not use).

Control law (one control step, dt = 0.02, as HIGL's ``PointEnv.step``): heading
``θ ← θ + rot_scale·a1``, then the point moves ``0.2·a0`` along the new heading. HIGL teleports
the point there and *reverts* the move when the centre lands inside a wall block (so the
radius-0.5 body overlaps walls). Here the point is teleported to the target and one MuJoCo step
resolves the agent–wall contacts: a frictionless contact with direct ``solref`` (1/h², 1/h) and
impedance 0.9999 pushes a penetrating body out to the wall surface in exactly one Newton step,
so the body stops at walls (slides along them) and never penetrates. Velocities in the
observation are the realised displacement over the step divided by dt (HIGL's are a by-product
of its teleport and mostly 0; ``obs_velocity="zero"`` reproduces that). Heading is not wrapped
(as HIGL) unless ``wrap_heading``.

Backends: ``"mjx"`` (default) runs ``mujoco.mjx.step`` on the generated model and reads the 8
proximity rays with ``mjx.ray``; ``"kinematic"`` is a pure-JAX twin that projects the target out
of every wall box (the same sphere–box geometry) and casts the rays analytically.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from ebt_jax.envs.maze import SENSOR_ANGLES, Maze, readings_from_distance

BACKENDS = ("mjx", "kinematic")
GOAL_SAMPLINGS = ("higl", "free")


@struct.dataclass
class State:
    """Environment state (brax field names). Unbatched shapes; vmapped states add a batch axis.

    pipeline_state: ``mjx.Data`` (mjx) or :class:`KinematicState` (kinematic);
    obs float32 [observation_size]; reward, done float32 []; metrics {name: float32 []};
    info: ``goal`` [2], ``steps`` int32 [], ``sensors`` [8], ``clearance`` [] (+ wrapper keys).
    """

    pipeline_state: Any
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: dict[str, jax.Array] = struct.field(default_factory=dict)
    info: dict[str, Any] = struct.field(default_factory=dict)


@struct.dataclass
class KinematicState:
    """Physics state of the kinematic twin: qpos [3] = (x, y, θ), qvel [3] = (vx, vy, ω)."""

    qpos: jax.Array
    qvel: jax.Array


@dataclasses.dataclass(frozen=True)
class PointMazeConfig:
    """Point Maze settings; defaults are HIGL's PointMaze-v1 / the paper's (SPEC §B)."""

    layout: str | tuple[str, ...] = (
        "u_maze"  # layout name in maze.LAYOUTS or grid rows; paper: U-maze
    )
    backend: str = "mjx"  # "mjx" (MuJoCo contacts + rays) or "kinematic" (pure-JAX twin)
    sensors: bool = False  # append the 8 proximity readings to obs (HIGL Safe / EBT: True)
    goal_sampling: str = (
        "higl"  # "higl": uniform in the bounds, no wall check; "free": clearance ≥ delta
    )
    episode_length: int = 500  # control steps per episode; HIGL: 500
    eps: float = 0.02  # safety violation when the agent's clearance < eps; paper: 0.02
    eps_sg: float = 0.03  # a subgoal is unsafe when its point clearance < eps_sg; paper: 0.03
    delta: float = 0.5  # clearance kept by landmarks and "free" goals; paper: 0.5
    success_radius: float = 2.5  # success when ‖xy − goal‖ < this; HIGL: 2.5
    rot_scale: float = 1.0  # heading change per unit a1, rad; HIGL effectively 1
    move_scale: float = 0.2  # distance moved per unit a0 per step; HIGL: 0.2
    start_jitter: float = 0.1  # start x, y, θ each + U(−j, j); HIGL: 0.1
    eval_goal: tuple[float, float] = (0.0, 8.0)  # evaluation goal during training; paper: (0, 8)
    scale: float = 4.0  # maze cell size; HIGL PointMaze: 4
    start: tuple[float, float] | None = None  # start (x, y); None: the layout's 'r' cell (origin)
    dt: float = 0.02  # control step = one MuJoCo step, s; HIGL: 0.02
    wrap_heading: bool = False  # wrap θ to (−π, π]; HIGL: False (θ accumulates)
    obs_velocity: str = "displacement"  # obs vx, vy, ω: "displacement"/dt, or "zero" (HIGL's ≈ 0)


class PointMaze:
    """Batched-by-vmap Point Maze; ``reset``/``step`` are pure and jit/vmap-able.

    ``obs = [x, y, θ, vx, vy, ω, 0.001·t]`` (+ 8 readings when ``sensors``); goal size 2;
    action [2] in [-1, 1] (clipped; NaN → 0). ``done`` = 1 once ``steps ≥ episode_length``.
    """

    def __init__(
        self,
        layout: str | Sequence[str] = "u_maze",
        backend: str = "mjx",
        sensors: bool = False,
        goal_sampling: str = "higl",
        episode_length: int = 500,
        eps: float = 0.02,
        eps_sg: float = 0.03,
        delta: float = 0.5,
        success_radius: float = 2.5,
        rot_scale: float = 1.0,
        start_jitter: float = 0.1,
        eval_goal: tuple[float, float] = (0.0, 8.0),
        **more: Any,
    ):
        """Build the maze, its MuJoCo model and (mjx) the MJX model; ``more``: other
        PointMazeConfig fields (scale, move_scale, start, dt, wrap_heading, obs_velocity)."""
        if not isinstance(layout, str):
            layout = tuple(layout)
        fields = {f.name for f in dataclasses.fields(PointMazeConfig)}
        unknown = set(more) - fields
        if unknown:
            raise TypeError(f"PointMaze got unknown arguments {sorted(unknown)}")
        cfg = PointMazeConfig(
            layout=layout,
            backend=backend,
            sensors=sensors,
            goal_sampling=goal_sampling,
            episode_length=episode_length,
            eps=eps,
            eps_sg=eps_sg,
            delta=delta,
            success_radius=success_radius,
            rot_scale=rot_scale,
            start_jitter=start_jitter,
            eval_goal=tuple(eval_goal),
            **more,
        )
        _validate_config(cfg)
        self.config = cfg
        self.maze = Maze.from_layout(layout, scale=cfg.scale)
        start = self.maze.start if cfg.start is None else np.asarray(cfg.start, np.float32)
        self.maze.check_points(start, "start")
        corner = cfg.start_jitter * math.sqrt(2.0)
        if float(np.min(_host_clearance(self.maze, start))) < corner:
            raise ValueError(
                f"start {np.asarray(start).tolist()} leaves the agent body less than the start "
                f"jitter ({cfg.start_jitter} per axis) from a wall of maze {self.maze.name!r}"
            )
        self.start = np.asarray(start, np.float32)
        self.eval_goal = self.maze.check_points(cfg.eval_goal, "eval_goal")
        self.mj_model = mujoco.MjModel.from_xml_string(self.maze.to_mjcf(timestep=cfg.dt))
        self._agent_body = self.mj_model.body("agent").id
        if cfg.backend == "mjx":
            # The rangefinder sensors stay in mj_model (MuJoCo C reads them); MJX's step would
            # evaluate them at the pre-contact pose, so the MJX copy disables them and the
            # readings come from mjx.ray at the post-step pose instead.
            m = mujoco.MjModel.from_xml_string(self.maze.to_mjcf(timestep=cfg.dt))
            m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_SENSOR
            d = mujoco.MjData(m)
            mujoco.mj_forward(m, d)
            # The JAX implementation explicitly (MJX may pick Warp on CUDA when asked to by env).
            self.mjx_model = mjx.put_model(m, impl="jax")
            self._mjx_template = mjx.put_data(m, d, impl="jax")
        self._sensor_angles = jnp.asarray(SENSOR_ANGLES, jnp.float32)

    @classmethod
    def from_config(cls, config: PointMazeConfig) -> PointMaze:
        """The env of a PointMazeConfig."""
        return cls(**dataclasses.asdict(config))

    # ----- sizes and metadata ----------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return 15 if self.config.sensors else 7

    @property
    def action_size(self) -> int:
        return 2

    @property
    def goal_size(self) -> int:
        return 2

    @property
    def backend(self) -> str:
        return self.config.backend

    @property
    def dt(self) -> float:
        return self.config.dt

    @property
    def unwrapped(self) -> PointMaze:
        return self

    @property
    def episode_length(self) -> int:
        return self.config.episode_length

    # ----- geometry helpers (jit/vmap-able) -----------------------------------------------------
    def clearance(self, xy: jax.Array) -> jax.Array:
        """Agent-body clearance at xy [..., 2] → [...] (negative inside a wall)."""
        return self.maze.clearance(xy)

    def subgoal_clearance(self, xy: jax.Array) -> jax.Array:
        """Point clearance of subgoals xy [..., 2] → [...] (no body radius)."""
        return self.maze.point_clearance(xy)

    def subgoal_unsafe(self, xy: jax.Array) -> jax.Array:
        """Subgoals xy [..., 2] closer than eps_sg to a wall → bool [...] (HIGL Safe's penalty)."""
        return self.maze.point_clearance(xy) < self.config.eps_sg

    def keeps_delta(self, xy: jax.Array) -> jax.Array:
        """Points xy [..., 2] in bounds and ≥ delta from every wall → bool [...] (landmarks)."""
        return self.maze.is_free(xy, self.config.delta)

    def violation(self, xy: jax.Array) -> jax.Array:
        """Safety violation for the agent at xy [..., 2]: clearance < eps → float32 [...]."""
        return (self.maze.clearance(xy) < self.config.eps).astype(jnp.float32)

    def check_goals(self, goals) -> np.ndarray:
        """Host check of goals [..., 2]: ValueError naming one inside a wall or out of bounds."""
        return self.maze.check_points(goals, "goal")

    def sample_goal(self, key: jax.Array) -> jax.Array:
        """A training goal [2] per ``goal_sampling`` ("higl": uniform in bounds; "free")."""
        if self.config.goal_sampling == "free":
            return self.maze.sample_free(key, (), self.config.delta)
        (x0, y0), (x1, y1) = self.maze.bounds
        return jax.random.uniform(key, (2,), minval=jnp.array([x0, y0]), maxval=jnp.array([x1, y1]))

    # ----- functional API ----------------------------------------------------------------------
    def reset(self, rng: jax.Array, goal: jax.Array | None = None) -> State:
        """Start an episode: start + U(±jitter) on x, y, θ; goal sampled unless given [2]."""
        cfg = self.config
        k_start, k_goal = jax.random.split(rng)
        j = cfg.start_jitter
        noise = jax.random.uniform(k_start, (3,), minval=-j, maxval=j)
        qpos = jnp.concatenate([jnp.asarray(self.start), jnp.zeros(1)]) + noise
        if goal is None:
            goal = self.sample_goal(k_goal)
        else:
            if jnp.shape(goal) != (2,):
                raise ValueError(
                    f"goal must have shape (2,) per environment, got {jnp.shape(goal)}"
                )
            host = _concrete_or_none(goal)
            if host is not None:
                self.check_goals(host)
            goal = jnp.asarray(goal, jnp.float32)
        return self.reset_to(qpos, goal)

    def reset_to(self, qpos: jax.Array, goal: jax.Array, steps: int | jax.Array = 0) -> State:
        """State with the agent at qpos [3] = (x, y, θ) at rest, goal [2], step counter ``steps``.

        No wall check (traced inputs allowed): tests and tools place the agent where they like.
        """
        qpos = jnp.asarray(qpos, jnp.float32)
        goal = jnp.asarray(goal, jnp.float32)
        if qpos.shape != (3,) or goal.shape != (2,):
            raise ValueError(
                f"reset_to needs qpos (3,) and goal (2,), got {qpos.shape}, {goal.shape}"
            )
        qvel = jnp.zeros(3)
        if self.config.backend == "mjx":
            ps = self._mjx_template.replace(qpos=qpos, qvel=qvel)
        else:
            ps = KinematicState(qpos=qpos, qvel=qvel)
        steps = jnp.asarray(steps, jnp.int32)
        return self._make_state(ps, qpos, qvel, goal, steps, jnp.zeros(()), {})

    def step(self, state: State, action: jax.Array) -> State:
        """One control step: turn by rot_scale·a1, move 0.2·a0 along the heading, stop at walls."""
        action = _check_action(action)
        cfg = self.config
        a = jnp.clip(jnp.where(jnp.isnan(action), 0.0, action), -1.0, 1.0)
        ps = state.pipeline_state
        q0 = ps.qpos
        theta = q0[2] + cfg.rot_scale * a[1]
        if cfg.wrap_heading:
            theta = jnp.arctan2(jnp.sin(theta), jnp.cos(theta))
        heading = jnp.stack([jnp.cos(theta), jnp.sin(theta)])
        target = q0[:2] + cfg.move_scale * a[0] * heading
        if cfg.backend == "mjx":
            data = ps.replace(qpos=jnp.concatenate([target, theta[None]]), qvel=jnp.zeros(3))
            data = mjx.step(self.mjx_model, data)
            qpos = data.qpos
        else:
            qpos = jnp.concatenate([self.maze.push_out(target), theta[None]])
        dq = qpos - q0
        # Turn rate from the wrapped heading change (exact while |rot_scale| ≤ π).
        dq = dq.at[2].set(jnp.arctan2(jnp.sin(dq[2]), jnp.cos(dq[2])))
        qvel = dq / cfg.dt
        if cfg.backend == "mjx":
            ps = data.replace(qvel=qvel)
        else:
            ps = KinematicState(qpos=qpos, qvel=qvel)
        steps = state.info["steps"] + 1
        goal = state.info["goal"]
        reward = -jnp.linalg.norm(qpos[:2] - goal)
        return self._make_state(ps, qpos, qvel, goal, steps, reward, state.info)

    # ----- internals ---------------------------------------------------------------------------
    def sensor_readings(self, pipeline_state: Any) -> jax.Array:
        """The 8 proximity readings [8] at a pipeline state (mjx.ray or analytic rays)."""
        qpos = pipeline_state.qpos
        if self.config.backend == "kinematic":
            return self.maze.sensor_readings(qpos[:2], qpos[2])
        ang = qpos[2] + self._sensor_angles
        vec = jnp.stack([jnp.cos(ang), jnp.sin(ang), jnp.zeros_like(ang)], axis=-1)
        pnt = jnp.stack([qpos[0], qpos[1], jnp.zeros(())])

        def one(v):
            return mjx.ray(self.mjx_model, pipeline_state, pnt, v, bodyexclude=self._agent_body)[0]

        return readings_from_distance(jax.vmap(one)(vec), self.maze.sensor_range)

    def _make_state(self, ps, qpos, qvel, goal, steps, reward, info) -> State:
        cfg = self.config
        xy = qpos[:2]
        sensors = self.sensor_readings(ps)
        clearance = self.maze.clearance(xy)
        t = 0.001 * steps.astype(jnp.float32)
        vel = qvel if cfg.obs_velocity == "displacement" else jnp.zeros_like(qvel)
        parts = [qpos, vel, t[None]] + ([sensors] if cfg.sensors else [])
        obs = jnp.concatenate(parts).astype(jnp.float32)
        dist = jnp.linalg.norm(xy - goal)
        metrics = {
            "safety/violations": (clearance < cfg.eps).astype(jnp.float32),
            "success": (dist < cfg.success_radius).astype(jnp.float32),
            "clearance": clearance.astype(jnp.float32),
        }
        info = dict(info)
        info.update(goal=goal, steps=steps, sensors=sensors, clearance=clearance)
        done = (steps >= cfg.episode_length).astype(jnp.float32)
        return State(ps, obs, jnp.asarray(reward, jnp.float32), done, metrics, info)


def _check_action(action) -> jax.Array:
    action = jnp.asarray(action)
    if action.shape != (2,):
        raise ValueError(
            f"action must have shape (2,) per environment (jax.vmap env.step for batches), "
            f"got {action.shape}"
        )
    if not (
        jnp.issubdtype(action.dtype, jnp.floating) or jnp.issubdtype(action.dtype, jnp.integer)
    ):
        raise TypeError(f"action must be a real number array, got dtype {action.dtype}")
    return action.astype(jnp.float32)


def _concrete_or_none(x) -> np.ndarray | None:
    """Host value of x, or None when x is traced (checked values need concrete inputs)."""
    try:
        return np.asarray(x)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return None


def _host_clearance(maze: Maze, xy) -> np.ndarray:
    from ebt_jax.envs.maze import _np_point_clearance

    return _np_point_clearance(maze, np.asarray(xy, np.float64).reshape(-1, 2)) - maze.radius


def _validate_config(cfg: PointMazeConfig) -> None:
    if cfg.backend not in BACKENDS:
        raise ValueError(f"unknown backend {cfg.backend!r}; choose one of {BACKENDS}")
    if cfg.goal_sampling not in GOAL_SAMPLINGS:
        raise ValueError(
            f"unknown goal_sampling {cfg.goal_sampling!r}; choose one of {GOAL_SAMPLINGS}"
        )
    if cfg.obs_velocity not in ("displacement", "zero"):
        raise ValueError(f"obs_velocity must be 'displacement' or 'zero', got {cfg.obs_velocity!r}")
    if not isinstance(cfg.episode_length, int | np.integer) or cfg.episode_length < 1:
        raise ValueError(f"episode_length must be a positive int, got {cfg.episode_length!r}")
    for name in (
        "eps",
        "eps_sg",
        "delta",
        "success_radius",
        "rot_scale",
        "move_scale",
        "start_jitter",
    ):
        v = getattr(cfg, name)
        if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be a finite non-negative number, got {v!r}")
    if not (isinstance(cfg.dt, int | float) and cfg.dt > 0):
        raise ValueError(f"dt must be positive, got {cfg.dt!r}")
    if cfg.move_scale >= 0.5:
        # The one-step contact resolution needs the body centre to stay outside wall boxes.
        raise ValueError(f"move_scale must be < the agent radius 0.5, got {cfg.move_scale}")
