"""HIGL's Point Maze as a batched, functional JAX environment (MuJoCo MJX or a pure-JAX twin).

A real brax environment: :class:`PointMaze` subclasses ``brax.envs.Env`` (not ``PipelineEnv``,
whose pipelines step a brax ``System`` a fixed number of frames, while this control law sets
the point's pose before MuJoCo steps and reverts it after), returns ``brax.envs.base.State``
and is registered as ``"ebt_point_maze"``, so brax's wrappers (``VmapWrapper``,
``EpisodeWrapper``, ``AutoResetWrapper``, ``EvalWrapper``) and trainers run on it.

Control law (one control step, dt = 0.02, as HIGL's ``PointEnv.step``): heading
``θ ← θ + rot_scale·a1``, target ``xy + 0.2·a0·(cos θ, sin θ)`` along the new heading. Two wall
models (``walls=``, docs/design.md#envs):

- ``"higl"`` (default): HIGL's PointMaze-v1 step. qpos is set to the target *keeping qvel*, one
  physics step runs (``mjx.step`` on HIGL's MJCF: RK4, soft contacts, floor friction; the
  kinematic twin keeps qvel ≡ 0 and takes no step), then if the centre point lies inside a wall
  cell (bounds inclusive) xy is put back to the old xy; the heading change stays. The body
  (radius 0.5, plus the heading arrow in MJX) may overlap walls. Reset: start + U(±0.1) on
  x, y, θ; qvel N(0, 1)·0.1 (MJX; the twin starts at rest).
- ``"contact"``: the point is teleported to the target and one MuJoCo step resolves frictionless
  agent–wall contacts with direct ``solref`` (1/h², 1/h) and impedance 0.9999, pushing a
  penetrating body out to the wall surface: the body slides along walls and never penetrates.
  The twin projects the target out of every wall box. qvel = realised displacement / dt.

Observation ``[x, y, θ, vx, vy, ω, 0.001·t]`` (+ 8 proximity readings when ``sensors``); the
velocities follow ``obs_velocity``. Heading is not wrapped (as HIGL) unless ``wrap_heading``.
Readings: rays from the centre at ±π/8 … ±7π/8, range 12, ``(12 − d)/12``; ``mjx.ray`` in MJX,
analytic in the twin.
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
from brax import envs as brax_envs
from brax.envs.base import State
from flax import struct
from mujoco import mjx

from ebt_jax.envs.maze import (
    AGENT_RADIUS,
    PHYSICS,
    RAY_Z,
    SENSOR_ANGLES,
    WALL_MODES,
    Maze,
    _np_sdf,
    readings_from_distance,
)
from ebt_jax.envs.point_physics import SharedContactRK4, broadphase_pairs
from ebt_jax.validation import check_choice, check_int, check_real, fail

BACKENDS = ("mjx", "kinematic")
GOAL_SAMPLINGS = ("higl", "free")
OBS_VELOCITIES = ("qvel", "displacement", "zero")
# Size of a goal and of the achieved goal (the agent's x, y).
GOAL_DIM = 2
# Name of the env in brax's registry (``brax.envs.get_environment(BRAX_NAME, **config)``).
BRAX_NAME = "ebt_point_maze"
# HIGL's reset: qvel = N(0, 1) · this on each DOF (``PointEnv.reset_model``).
HIGL_QVEL_NOISE = 0.1

__all__ = ["GOAL_DIM", "BRAX_NAME", "PointMaze", "PointMazeConfig", "PointState", "State"]


@struct.dataclass
class PointState:
    """``State.pipeline_state`` of both backends (unbatched shapes; vmapped states add a batch axis).

    qpos float32 [3] = (x, y, θ); qvel float32 [3] = (vx, vy, ω), the physics velocity the next
    step starts from; t int32 [] control steps since reset (HIGL's ``MazeEnv.t``); data: the
    ``mjx.Data`` the MJX backend steps (its qpos/qvel kept equal to the fields above), None for
    the kinematic twin. Everything brax's AutoResetWrapper must restore lives here.
    """

    qpos: jax.Array
    qvel: jax.Array
    t: jax.Array
    data: Any = None


@dataclasses.dataclass(frozen=True)
class PointMazeConfig:
    """Point Maze settings; defaults are HIGL's PointMaze-v1 / the paper's (docs/design.md#envs)."""

    # layout name in maze.LAYOUTS or grid rows; paper: U-maze
    layout: str | tuple[str, ...] = "u_maze"
    # "mjx" (MuJoCo physics + rays) or "kinematic" (pure-JAX twin)
    backend: str = "mjx"
    # wall model: "higl" (HIGL's teleport + centre revert; paper) or "contact" (body slides)
    walls: str = "higl"
    # append the 8 proximity readings to obs (HIGL Safe / EBT: True)
    sensors: bool = False
    # "higl": uniform in the bounds, no wall check; "free": clearance ≥ delta
    goal_sampling: str = "higl"
    # control steps per episode; HIGL: 500
    episode_length: int = 500
    # safety violation when the agent's clearance < eps (centre; body in "contact"); paper: 0.02
    eps: float = 0.02
    # a subgoal is unsafe when its point clearance < eps_sg; paper: 0.03
    eps_sg: float = 0.03
    # clearance kept by landmarks and "free" goals; paper: 0.5
    delta: float = 0.5
    # success when ‖xy − goal‖ < this; HIGL: 2.5
    success_radius: float = 2.5
    # done also on success (evaluation episodes, e.g. under brax's EvalWrapper); HIGL train: no
    terminate_on_success: bool = False
    # heading change per unit a1, rad; HIGL effectively 1
    rot_scale: float = 1.0
    # distance moved per unit a0 per step; HIGL: 0.2
    move_scale: float = 0.2
    # start x, y, θ each + U(−j, j); HIGL: 0.1
    start_jitter: float = 0.1
    # evaluation goal during training; paper: (0, 8)
    eval_goal: tuple[float, float] = (0.0, 8.0)
    # maze cell size; HIGL PointMaze: 4
    scale: float = 4.0
    # start (x, y); None: the layout's 'r' cell (origin)
    start: tuple[float, float] | None = None
    # control step = one MuJoCo step, s; HIGL: 0.02
    dt: float = 0.02
    # wrap θ to (−π, π]; HIGL: False (θ accumulates)
    wrap_heading: bool = False
    # obs vx, vy, ω: "qvel" (physics velocity, HIGL's obs; 0 in the higl twin),
    # "displacement" (realised move / dt) or "zero"
    obs_velocity: str = "displacement"
    # walls="higl" physics on MJX: a variant of HIGL's model in envs.maze.PHYSICS, scored
    # against MuJoCo C on "exact" (HIGL's model as it is) by benchmarks/physics_fidelity.py
    physics: str = "rk4_shared_contacts"
    # walls="higl" physics: overrides of the variant's Newton caps (iterations, line-search
    # iterations); None: the variant's own
    solver_iterations: int | None = None
    solver_ls_iterations: int | None = None

    def validate(self, prefix: str = "") -> None:
        """Fail fast, before any model is built: every field in its allowed range, the layout
        known, start and eval_goal in the maze's free space (``prefix`` names the fields in the
        message, e.g. ``env.eps``); raises ``ConfigError``."""
        _validate_config(self, prefix)


class PointMaze(brax_envs.Env):
    """Batched-by-vmap Point Maze (a ``brax.envs.Env``); ``reset``/``step`` are pure, jit/vmap-able.

    ``obs = [x, y, θ, vx, vy, ω, 0.001·t]`` (+ 8 readings when ``sensors``); goal size
    ``GOAL_DIM`` = 2; action [2] in [-1, 1] (clipped; NaN → 0). ``done`` = 1 once
    ``t ≥ episode_length`` (or on success with ``terminate_on_success``).
    ``info``: ``goal`` [2], ``sensors`` [8], ``clearance`` [] (point clearance of the centre);
    ``metrics``: ``safety/violations`` (= :meth:`violation`), ``success``, ``clearance``.
    """

    def __init__(
        self,
        layout: str | Sequence[str] = "u_maze",
        backend: str = "mjx",
        walls: str = "higl",
        sensors: bool = False,
        goal_sampling: str = "higl",
        episode_length: int = 500,
        **more: Any,
    ):
        """Build the maze, its MuJoCo model and (mjx) the MJX model; ``more``: the other
        :class:`PointMazeConfig` fields (eps, eps_sg, delta, rot_scale, start_jitter, ...)."""
        if not isinstance(layout, str):
            layout = tuple(layout)
        fields = {f.name for f in dataclasses.fields(PointMazeConfig)}
        unknown = set(more) - fields
        if unknown:
            raise TypeError(f"PointMaze got unknown arguments {sorted(unknown)}")
        if "eval_goal" in more:
            more["eval_goal"] = tuple(more["eval_goal"])
        cfg = PointMazeConfig(
            layout=layout,
            backend=backend,
            walls=walls,
            sensors=sensors,
            goal_sampling=goal_sampling,
            episode_length=episode_length,
            **more,
        )
        cfg.validate()
        self.config = cfg
        self.maze = Maze.from_layout(layout, scale=cfg.scale)
        self.start = _start_of(cfg, self.maze)
        self.eval_goal = np.asarray(cfg.eval_goal, np.float32)
        xml = self.maze.to_mjcf(
            timestep=cfg.dt,
            walls=cfg.walls,
            iterations=cfg.solver_iterations,
            ls_iterations=cfg.solver_ls_iterations,
            physics=cfg.physics,
        )
        self.mj_model = mujoco.MjModel.from_xml_string(xml)
        self._agent_body = self.mj_model.body("agent").id
        self._ray_z = RAY_Z[cfg.walls]
        if cfg.backend == "mjx":
            # The rangefinder sensors stay in mj_model (MuJoCo C reads them); MJX's step would
            # evaluate them at the pre-step pose, so the MJX copy disables them and the
            # readings come from mjx.ray at the post-step pose instead.
            # MJX's broad phase keeps, per agent geom, the wall pairs nearest by bounding
            # sphere: as many as can overlap at once (point_physics.broadphase_pairs), so the
            # pairs it drops could not touch and the step is the same as without it
            spec = mujoco.MjSpec.from_string(xml)
            pairs = spec.add_numeric()
            pairs.name = "max_geom_pairs"
            pairs.data = [broadphase_pairs(self.mj_model, self._agent_body)]
            m = spec.compile()
            m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_SENSOR
            d = mujoco.MjData(m)
            mujoco.mj_forward(m, d)
            # The JAX implementation explicitly (MJX may pick Warp on CUDA when asked to by env).
            self.mjx_model = mjx.put_model(m, impl="jax")
            self._mjx_template = mjx.put_data(m, d, impl="jax")
            self._shared_rk4 = None
            ph = PHYSICS[cfg.physics]
            if cfg.walls == "higl" and ph.solver == "shared_contacts":
                iters = cfg.solver_iterations or ph.iterations
                self._shared_rk4 = SharedContactRK4(
                    self.mj_model, self.mjx_model, self._agent_body, iters
                )
        self._sensor_angles = jnp.asarray(SENSOR_ANGLES, jnp.float32)

    @classmethod
    def from_config(cls, config: PointMazeConfig) -> PointMaze:
        """The env of a PointMazeConfig."""
        return cls(**dataclasses.asdict(config))

    @classmethod
    def default_config(cls) -> PointMazeConfig:
        """The config of this env class when nothing is overridden."""
        return PointMazeConfig()

    # ----- sizes and metadata ----------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return 15 if self.config.sensors else 7

    @property
    def action_size(self) -> int:
        return 2

    @property
    def goal_size(self) -> int:
        return GOAL_DIM

    @property
    def backend(self) -> str:
        return self.config.backend

    @property
    def walls(self) -> str:
        return self.config.walls

    @property
    def dt(self) -> float:
        return self.config.dt

    @property
    def episode_length(self) -> int:
        return self.config.episode_length

    # ----- geometry and safety (jit/vmap-able; the one definition of each, docs/design.md#envs) ------------
    def clearance(self, xy: jax.Array) -> jax.Array:
        """The point's distance to the nearest obstacle boundary, xy [..., 2] → [...] ≥ 0.

        Exact (wall boxes); 0 inside a wall or outside the maze.
        """
        return self.maze.clearance(xy)

    def violation(self, state: State) -> jax.Array:
        """Safety violation of (possibly batched) states → float32 [...]: the agent's clearance
        < eps; the centre's in ``walls="higl"``, the body's (point clearance − radius) in
        ``"contact"``."""
        return self._violation_at(state.pipeline_state.qpos[..., :2])

    def subgoal_unsafe(self, xy: jax.Array) -> jax.Array:
        """Absolute subgoals xy [..., 2] with point clearance < eps_sg → bool [...]; inside a wall
        or out of bounds counts as unsafe (HIGL Safe's subgoal penalty)."""
        return self.maze.clearance(xy) < self.config.eps_sg

    def keeps_delta(self, xy: jax.Array) -> jax.Array:
        """Points xy [..., 2] in bounds with point clearance ≥ delta → bool [...] (landmarks,
        "free" goals)."""
        return self.maze.is_free(xy, self.config.delta)

    def achieved_goal(self, obs: jax.Array) -> jax.Array:
        """The achieved goal (x, y) of observations [..., obs] → [..., GOAL_DIM]."""
        return obs[..., :GOAL_DIM]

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
        """Start an episode: start + U(±jitter) on x, y, θ; goal sampled unless given [2].

        ``walls="higl"`` on MJX also draws HIGL's initial qvel N(0, 1)·0.1; otherwise at rest.
        """
        cfg = self.config
        k_start, k_goal = jax.random.split(rng)
        qvel = jnp.zeros(3)
        if cfg.walls == "higl":
            k_start, k_vel = jax.random.split(k_start)
            if cfg.backend == "mjx":
                qvel = HIGL_QVEL_NOISE * jax.random.normal(k_vel, (3,))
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
        return self.reset_to(qpos, goal, qvel=qvel)

    def reset_to(
        self,
        qpos: jax.Array,
        goal: jax.Array,
        steps: int | jax.Array = 0,
        qvel: jax.Array | None = None,
    ) -> State:
        """State with the agent at qpos [3] = (x, y, θ), velocity qvel [3] (default at rest),
        goal [2], step counter ``steps``.

        No wall check (traced inputs allowed): tests and tools place the agent where they like.
        """
        qpos = jnp.asarray(qpos, jnp.float32)
        goal = jnp.asarray(goal, jnp.float32)
        qvel = jnp.zeros(3) if qvel is None else jnp.asarray(qvel, jnp.float32)
        if qpos.shape != (3,) or goal.shape != (2,) or qvel.shape != (3,):
            raise ValueError(
                f"reset_to needs qpos (3,), goal (2,), qvel (3,), got {qpos.shape}, "
                f"{goal.shape}, {qvel.shape}"
            )
        data = None
        if self.config.backend == "mjx":
            data = self._mjx_template.replace(qpos=qpos, qvel=qvel)
        t = jnp.asarray(steps, jnp.int32)
        ps = PointState(qpos=qpos, qvel=qvel.astype(jnp.float32), t=t, data=data)
        return self._make_state(ps, jnp.zeros(3), goal, jnp.zeros(()), {}, {})

    def step(self, state: State, action: jax.Array) -> State:
        """One control step: turn by rot_scale·a1, move 0.2·a0 along the new heading, walls."""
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
        pose = jnp.concatenate([target, theta[None]])
        data = ps.data
        if cfg.walls == "higl":
            if cfg.backend == "mjx" and self._shared_rk4 is not None:
                data, pose, qvel = self._shared_rk4.step(data, pose, ps.qvel)
            elif cfg.backend == "mjx":
                data = mjx.step(self.mjx_model, data.replace(qpos=pose, qvel=ps.qvel))
                pose, qvel = data.qpos, data.qvel
            else:
                qvel = jnp.zeros(3)
            # HIGL's MazeEnv.step: a move whose centre lands in a wall cell is undone (xy only).
            back = self.maze.in_wall(pose[:2])
            qpos = pose.at[:2].set(jnp.where(back, q0[:2], pose[:2]))
        else:
            if cfg.backend == "mjx":
                data = mjx.step(self.mjx_model, data.replace(qpos=pose, qvel=jnp.zeros(3)))
                qpos = data.qpos
            else:
                qpos = jnp.concatenate([self.maze.push_out(target), theta[None]])
        dq = qpos - q0
        # Turn rate from the wrapped heading change (exact while |rot_scale| ≤ π).
        dq = dq.at[2].set(jnp.arctan2(jnp.sin(dq[2]), jnp.cos(dq[2])))
        displacement = dq / cfg.dt
        if cfg.walls == "contact":
            qvel = displacement
        if data is not None:
            data = data.replace(qpos=qpos, qvel=qvel)
        ps = PointState(qpos=qpos, qvel=qvel, t=ps.t + 1, data=data)
        goal = state.info["goal"]
        reward = -jnp.linalg.norm(qpos[:2] - goal)
        return self._make_state(ps, displacement, goal, reward, state.info, state.metrics)

    # ----- internals ---------------------------------------------------------------------------
    def sensor_readings(self, pipeline_state: PointState) -> jax.Array:
        """The 8 proximity readings [8] at a pipeline state (mjx.ray or analytic rays)."""
        qpos = pipeline_state.qpos
        if self.config.backend == "kinematic":
            return self.maze.sensor_readings(qpos[:2], qpos[2])
        ang = qpos[2] + self._sensor_angles
        vec = jnp.stack([jnp.cos(ang), jnp.sin(ang), jnp.zeros_like(ang)], axis=-1)
        pnt = jnp.stack([qpos[0], qpos[1], jnp.full((), self._ray_z)])
        data = pipeline_state.data

        def one(v):
            return mjx.ray(self.mjx_model, data, pnt, v, bodyexclude=self._agent_body)[0]

        return readings_from_distance(jax.vmap(one)(vec), self.maze.sensor_range)

    def _violation_at(self, xy: jax.Array) -> jax.Array:
        clearance = self.maze.clearance(xy)
        if self.config.walls == "contact":
            clearance = clearance - self.maze.radius
        return (clearance < self.config.eps).astype(jnp.float32)

    def _make_state(self, ps: PointState, displacement, goal, reward, info, metrics) -> State:
        """The State at ps; info and metrics keep the keys wrappers added (brax's convention)."""
        cfg = self.config
        xy = ps.qpos[:2]
        sensors = self.sensor_readings(ps)
        clearance = self.maze.clearance(xy)
        t = 0.001 * ps.t.astype(jnp.float32)
        vel = {"qvel": ps.qvel, "displacement": displacement, "zero": jnp.zeros(3)}
        parts = [ps.qpos, vel[cfg.obs_velocity], t[None]] + ([sensors] if cfg.sensors else [])
        obs = jnp.concatenate(parts).astype(jnp.float32)
        success = (jnp.linalg.norm(xy - goal) < cfg.success_radius).astype(jnp.float32)
        metrics = dict(metrics)
        metrics.update(
            {
                "safety/violations": self._violation_at(xy),
                "success": success,
                "clearance": clearance.astype(jnp.float32),
            }
        )
        info = dict(info)
        info.update(goal=goal, sensors=sensors, clearance=clearance)
        done = (ps.t >= cfg.episode_length).astype(jnp.float32)
        if cfg.terminate_on_success:
            done = jnp.maximum(done, success)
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


def _host_body_clearance(maze: Maze, xy) -> np.ndarray:
    return _np_sdf(maze, np.asarray(xy, np.float64).reshape(-1, 2)) - maze.radius


def _start_of(cfg: PointMazeConfig, maze: Maze) -> np.ndarray:
    """The start (x, y) of ``cfg``: its ``start``, else the layout's 'r' cell."""
    return np.asarray(maze.start if cfg.start is None else cfg.start, np.float32)


def _validate_config(cfg: PointMazeConfig, prefix: str = "") -> None:
    p = prefix
    check_choice(f"{p}backend", cfg.backend, BACKENDS)
    check_choice(f"{p}goal_sampling", cfg.goal_sampling, GOAL_SAMPLINGS)
    check_choice(f"{p}walls", cfg.walls, WALL_MODES)
    check_choice(f"{p}obs_velocity", cfg.obs_velocity, OBS_VELOCITIES)
    for name in ("sensors", "terminate_on_success", "wrap_heading"):
        check_choice(f"{p}{name}", getattr(cfg, name), (False, True))
    check_int(f"{p}episode_length", cfg.episode_length, low=1)
    for name in (
        "eps",
        "eps_sg",
        "delta",
        "success_radius",
        "rot_scale",
        "move_scale",
        "start_jitter",
    ):
        check_real(f"{p}{name}", getattr(cfg, name), low=0)
    check_real(f"{p}dt", cfg.dt, low=0, low_open=True)
    # a cell must be wider than the agent's body
    check_real(f"{p}scale", cfg.scale, low=2 * AGENT_RADIUS, low_open=True)
    check_choice(f"{p}physics", cfg.physics, tuple(PHYSICS))
    for name in ("solver_iterations", "solver_ls_iterations"):
        if getattr(cfg, name) is not None:
            check_int(f"{p}{name}", getattr(cfg, name), low=1)
    if cfg.walls == "contact" and cfg.move_scale >= 0.5:
        # The one-step contact resolution needs the body centre to stay outside wall boxes.
        fail(f"{p}move_scale", cfg.move_scale, "< the agent radius 0.5 with walls='contact'")
    try:
        maze = Maze.from_layout(cfg.layout, scale=cfg.scale)
    except (TypeError, ValueError) as e:
        fail(f"{p}layout", cfg.layout, f"a known layout or valid grid rows ({e})")
    for name in ("start", "eval_goal"):
        value = getattr(cfg, name)
        if value is None and name == "start":
            continue
        try:
            maze.check_points(np.asarray(value, np.float32), name)
        except (TypeError, ValueError) as e:
            fail(f"{p}{name}", value, f"an (x, y) point in the free space of the maze ({e})")
    start = _start_of(cfg, maze)
    corner = cfg.start_jitter * math.sqrt(2.0)
    if float(np.min(_host_body_clearance(maze, start))) < corner:
        fail(
            f"{p}start_jitter",
            cfg.start_jitter,
            f"small enough that the agent body at start {start.tolist()} stays clear of the "
            f"walls of maze {maze.name!r} (corner offset start_jitter * sqrt(2))",
        )
