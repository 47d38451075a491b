"""End-to-end compiled HIGL training (SPEC §F).

``make_train(config)`` builds pure functions over a per-seed ``TrainState``:

- ``init(key) -> TrainState``
- ``run_chunk(state, chunk) -> (state, metrics)``: ``chunk_episodes`` episodes of ``num_envs``
  environments advancing in lockstep, every update of HIGL's episode-end schedule, then one
  evaluation on the evaluation goal. All of it is one XLA program: environment steps are
  ``lax.scan``s, schedule decisions (planner start, adjacency retraining) are ``lax.cond`` on the
  *unbatched* chunk/episode counter, so they stay real branches under the seed ``vmap``.
- ``train(key) -> (state, metrics)``: the whole run as ``lax.scan`` over chunks (sweeps, tests).

A sweep is ``jax.vmap`` over the seed axis (``Trainer`` does this, and shards the axis over all
visible devices). The host only logs, checks for non-finite values and checkpoints between chunks
(``Trainer.fit``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from ebt_jax import checkpoint
from ebt_jax.agents import higl
from ebt_jax.agents.config import AgentConfig, agent_config
from ebt_jax.envs import PointMaze
from ebt_jax.rl import replay


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Which maze and physics the agents train in (SPEC §B)."""

    layout: str = "u_maze"  # maze layout name (HIGL's U-maze is the paper's)
    backend: str = (
        "mjx"  # "mjx" (MuJoCo contacts, the paper default) or "kinematic" (pure-JAX twin)
    )
    goal_sampling: str = (
        "higl"  # "higl": uniform in [-2,10]^2 without wall check; "free": free space only
    )
    episode_length: int = (
        500  # training episode length (SPEC/EBT paper 500; HIGL's gym limit is 200)
    )
    obs_velocity: str = "zero"  # obs vx, vy, omega: "zero" (as HIGL's, which its teleport leaves ~0) or "displacement"


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One training run (or a sweep over ``num_seeds`` seeds in one program)."""

    agent: AgentConfig = AgentConfig()  # the agent and its HIGL hyperparameters
    env: EnvConfig = EnvConfig()  # the maze
    seed: int = 0  # base seed; seed i of a sweep uses fold_in(PRNGKey(seed), i)
    num_seeds: int = 1  # seeds trained side by side in one compiled program (vmapped, sharded)
    num_envs: int = 1  # parallel environments per seed, in lockstep (HIGL: 1)
    total_steps: int = 500_000  # environment steps per seed (HIGL 500k = 1000 episodes of 500)
    eval_every_steps: int = 5_000  # environment steps between evaluations (HIGL eval_freq 5000)
    eval_episodes: int = 20  # deterministic evaluation episodes per evaluation (paper: 5)
    eval_goal: tuple[float, float] = (0.0, 8.0)  # evaluation goal during training (paper: (0, 8))
    low_updates_per_step: float = 1.0  # controller TD3 updates per env step (HIGL: 1)
    high_updates_per_subgoal: float = 1.0  # manager updates per high-level transition (HIGL: 1)
    rnd_updates_per_step: float = 1.0  # RND updates per env step (HIGL: 1)
    out_dir: str = "runs/default"  # metrics (JSONL), checkpoints and figures go here
    checkpoint: bool = True  # write an orbax checkpoint after every chunk
    tensorboard: bool = False  # also write TensorBoard scalars

    @property
    def steps_per_episode(self) -> int:
        """Env steps per seed in one lockstep episode of all ``num_envs`` environments."""
        return self.num_envs * self.env.episode_length

    @property
    def chunk_episodes(self) -> int:
        return self.eval_every_steps // self.steps_per_episode

    @property
    def num_chunks(self) -> int:
        return self.total_steps // self.eval_every_steps

    def validate(self) -> None:
        """Fail fast, before anything is compiled, on configs that cannot run as asked."""
        a, T = self.agent, self.env.episode_length
        if self.num_seeds < 1 or self.num_envs < 1:
            raise ValueError("num_seeds and num_envs must be >= 1")
        if T % a.k:
            raise ValueError(f"episode_length ({T}) must be a multiple of k ({a.k})")
        if self.eval_every_steps % self.steps_per_episode:
            raise ValueError(
                f"eval_every_steps ({self.eval_every_steps}) must be a multiple of the steps per "
                f"lockstep episode (num_envs * episode_length = {self.steps_per_episode})"
            )
        if self.total_steps % self.eval_every_steps or self.total_steps <= 0:
            raise ValueError(
                f"total_steps ({self.total_steps}) must be a positive multiple of eval_every_steps "
                f"({self.eval_every_steps}): the run is a whole number of evaluation chunks"
            )
        if a.low_buffer_size < a.batch_size or a.high_buffer_size < a.batch_size:
            raise ValueError("replay buffer capacities must be >= batch_size")
        if self.steps_per_episode < a.batch_size:
            raise ValueError(
                f"one episode ({self.steps_per_episode} low-level transitions) must fill at least one "
                f"batch ({a.batch_size}) before the first update"
            )
        if (
            self.steps_per_episode < a.initial_sample
            and a.planner_start_step < self.steps_per_episode
        ):
            raise ValueError(
                "the planner would start before the buffer holds initial_sample states"
            )
        if self.eval_episodes < 1:
            raise ValueError("eval_episodes must be >= 1")


def preset(name: str, agent: str = "higl", **overrides) -> TrainConfig:
    """Named configurations: ``paper`` (HIGL's budget), ``quick`` (CPU minutes), ``tiny`` (tests)."""
    if name == "paper":
        cfg = TrainConfig(agent=agent_config(agent), out_dir=f"runs/paper_{agent}")
    elif name == "quick":
        # CPU minutes: the kinematic twin, small nets, 4 lockstep envs, and more manager updates per
        # transition with higher learning rates than HIGL so that something is learned in the budget.
        cfg = TrainConfig(
            agent=agent_config(
                agent,
                hidden=(64, 64),
                batch_size=64,
                actor_lr=3e-4,
                critic_lr=3e-3,
                planner_start_step=10_000,
                adj_every_steps=10_000,
                adj_epochs=5,
                initial_sample=256,
                low_buffer_size=50_000,
                high_buffer_size=10_000,
            ),
            env=EnvConfig(backend="kinematic", episode_length=200),
            num_envs=4,
            total_steps=40_000,
            eval_every_steps=4_000,
            eval_episodes=10,
            low_updates_per_step=0.5,
            high_updates_per_subgoal=4.0,
            rnd_updates_per_step=0.05,
            out_dir=f"runs/quick_{agent}",
        )
    elif name == "tiny":
        cfg = TrainConfig(
            agent=agent_config(
                agent,
                hidden=(32, 32),
                batch_size=32,
                planner_start_step=200,
                adj_every_steps=400,
                adj_epochs=1,
                initial_sample=64,
                n_landmark_coverage=8,
                n_landmark_novelty=4,
                low_buffer_size=2_000,
                high_buffer_size=500,
            ),
            env=EnvConfig(backend="kinematic", episode_length=50),
            num_envs=2,
            total_steps=400,
            eval_every_steps=200,
            eval_episodes=4,
            low_updates_per_step=0.2,
            rnd_updates_per_step=0.2,
            out_dir="runs/tiny",
        )
    else:
        raise ValueError(f"unknown preset {name!r}; choose paper, quick or tiny")
    return dataclasses.replace(cfg, **overrides) if overrides else cfg


def _from_dict(cls, data: dict, where: str):
    """Rebuild a (nested) frozen config dataclass from its ``dataclasses.asdict`` form."""
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected an object, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ValueError(f"{where}: unknown fields {unknown} (written by another ebt-jax version?)")
    kwargs = {}
    for name, value in data.items():
        default = fields[name].default
        if dataclasses.is_dataclass(default):
            kwargs[name] = _from_dict(type(default), value, f"{where}.{name}")
        elif isinstance(value, list):
            kwargs[name] = tuple(value)
        else:
            kwargs[name] = value
    return cls(**kwargs)


def config_from_json(text: str) -> TrainConfig:
    """The :class:`TrainConfig` of a run directory's ``config.json`` (missing fields: defaults)."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"config.json is not valid JSON: {e}") from None
    return _from_dict(TrainConfig, data, "config")


@struct.dataclass
class TrainState:
    """Everything one seed carries from chunk to chunk (checkpointed as is)."""

    agent: higl.HIGLState
    low_buf: replay.ReplayBuffer
    high_buf: replay.ReplayBuffer
    key: jax.Array


def make_env(cfg: TrainConfig) -> PointMaze:
    return PointMaze(
        layout=cfg.env.layout,
        backend=cfg.env.backend,
        sensors=cfg.agent.safe,
        goal_sampling=cfg.env.goal_sampling,
        episode_length=cfg.env.episode_length,
        obs_velocity=cfg.env.obs_velocity,
        eps=cfg.agent.eps,
        eps_sg=cfg.agent.eps_sg,
    )


def make_train(cfg: TrainConfig, env: PointMaze | None = None):
    """Build the pure per-seed training functions for ``cfg``: ``(init, run_chunk, train, evaluate)``."""
    cfg.validate()
    env = env if env is not None else make_env(cfg)
    a = cfg.agent
    N, T, k = cfg.num_envs, cfg.env.episode_length, a.k
    n_seg = T // k
    steps_per_ep = cfg.steps_per_episode
    n_low = max(1, int(round(cfg.low_updates_per_step * steps_per_ep)))
    n_high = max(1, int(math.ceil(cfg.high_updates_per_subgoal * steps_per_ep / k)))
    n_rnd = max(1, int(round(cfg.rnd_updates_per_step * steps_per_ep)))
    obs_dim = env.observation_size
    eval_goal = jnp.asarray(cfg.eval_goal, jnp.float32)
    env.check_goals(np.asarray([cfg.eval_goal], np.float32))
    clearance_fn = env.maze.clearance
    use_novelty = a.n_landmark_novelty > 0

    def init(key: jax.Array) -> TrainState:
        k_agent, k_run = jax.random.split(key)
        agent = higl.init(k_agent, a, obs_dim, env.maze.bounds)
        zo = jnp.zeros((obs_dim,), jnp.float32)
        z2 = jnp.zeros((2,), jnp.float32)
        z = jnp.zeros((), jnp.float32)
        low_item = higl.LowItem(zo, z2, z, zo, z2, z2, z)
        high_item = higl.HighItem(
            zo, z2, z2, z, zo, z,
            jnp.zeros((k, obs_dim), jnp.float32),
            jnp.zeros((k, 2), jnp.float32),
            jnp.zeros((k + 1, 2), jnp.float32),
        )  # fmt: skip
        return TrainState(
            agent=agent,
            low_buf=replay.init(low_item, a.low_buffer_size),
            high_buf=replay.init(high_item, a.high_buffer_size),
            key=k_run,
        )

    def rollout(ts: TrainState, key):
        """One lockstep training episode of N envs with exploration noise; fills both buffers."""
        k_reset, k_steps = jax.random.split(key)
        env_state = jax.vmap(env.reset)(jax.random.split(k_reset, N))
        agent = ts.agent

        def segment(carry, seg_key):
            env_state, low_buf, seg_idx = carry
            k_sg, k_act = jax.random.split(seg_key)
            obs0, goal = env_state.obs, env_state.info["goal"]
            sg = higl.high_action(a, agent, obs0, goal)
            # HIGL takes an episode's first subgoal without exploration noise
            noise = jnp.where(seg_idx == 0, 0.0, a.high_noise)
            sg = sg + noise * jax.random.normal(k_sg, sg.shape)
            sg0 = jnp.clip(sg, -a.subgoal_scale, a.subgoal_scale)
            unsafe_sg = clearance_fn(obs0[:, :2] + sg0) < a.eps_sg

            def step(carry, inp):
                env_state, sg, low_buf = carry
                step_key, t = inp
                obs = env_state.obs
                act = higl.low_action(a, agent, obs, sg)
                act = jnp.clip(
                    act + a.low_noise * jax.random.normal(step_key, act.shape), -1.0, 1.0
                )
                nxt = jax.vmap(env.step)(env_state, act)
                ag, next_ag = obs[:, :2], nxt.obs[:, :2]
                next_sg = ag + sg - next_ag
                r_low = higl.low_reward(a, ag, sg, next_ag, nxt.info["clearance"])
                done = jnp.full((N,), (seg_idx * k + t) == T - 1, jnp.float32)
                item = higl.LowItem(obs, act, r_low, nxt.obs, sg, next_sg, done)
                low_buf = replay.add(low_buf, item)
                out = dict(
                    obs=obs,
                    act=act,
                    ag=next_ag,
                    reward=nxt.reward,
                    violations=nxt.metrics["safety/violations"],
                    low_reward=r_low,
                )
                return (nxt, next_sg, low_buf), out

            (env_state, _, low_buf), out = jax.lax.scan(
                step, (env_state, sg0, low_buf), (jax.random.split(k_act, k), jnp.arange(k))
            )
            r_high = a.high_reward_scale * out["reward"].sum(0)
            if a.safe:
                r_high = r_high - a.C_sg * unsafe_sg
            last = seg_idx == n_seg - 1
            high = higl.HighItem(
                obs=obs0,
                goal=goal,
                subgoal=sg0,
                reward=r_high,
                next_obs=env_state.obs,
                done=jnp.full((N,), last, jnp.float32),
                obs_seq=jnp.swapaxes(out["obs"], 0, 1),
                action_seq=jnp.swapaxes(out["act"], 0, 1),
                ag_seq=jnp.concatenate([obs0[None, :, :2], out["ag"]], 0).swapaxes(0, 1),
            )
            stats = dict(
                violations=out["violations"].sum(0),
                low_reward=out["low_reward"].mean(0),
                unsafe_subgoals=unsafe_sg.astype(jnp.float32),
            )
            traj = dict(obs=out["obs"], ag=out["ag"], high=high)
            return (env_state, low_buf, seg_idx + 1), (traj, stats)

        (env_state, low_buf, _), (traj, stats) = jax.lax.scan(
            segment, (env_state, ts.low_buf, 0), jax.random.split(k_steps, n_seg)
        )
        # traj["high"]: [n_seg, N, ...] -> add in time order, per env order kept within a segment.
        high_buf = ts.high_buf
        high_buf, _ = jax.lax.scan(
            lambda buf, item: (replay.add(buf, item), None), high_buf, traj["high"]
        )
        ep_obs = traj["obs"].reshape(n_seg * k, N, obs_dim)  # [T, N, O]
        ag_traj = jnp.concatenate([ep_obs[:1, :, :2], traj["ag"].reshape(n_seg * k, N, 2)])
        ep_stats = dict(
            violations=stats["violations"].sum(0).mean(),  # per episode, mean over envs
            low_reward=stats["low_reward"].mean(),
            unsafe_subgoals=stats["unsafe_subgoals"].mean(),
        )
        ts = ts.replace(low_buf=low_buf, high_buf=high_buf)
        return ts, ep_obs, jnp.swapaxes(ag_traj, 0, 1), ep_stats

    def learn(ts: TrainState, key, ep_obs, ag_traj, global_step):
        """HIGL's episode-end schedule: novelty store, controller, manager, adjacency, RND."""
        agent = ts.agent
        k_low, k_high, k_adj, k_rnd = jax.random.split(key, 4)
        if use_novelty:
            agent = higl.update_novel_store(a, agent, ep_obs.reshape(-1, obs_dim))

        low_keys, rnd_keys = jax.random.split(k_low, n_low), jax.random.split(k_rnd, n_rnd)
        # RND reads the same replay but shares no parameters with the controller, so when both run
        # equally often (HIGL: once per env step each) one loop does both: half the sequential steps.
        fuse_rnd = use_novelty and n_rnd == n_low

        def low_body(agent, keys):
            agent, m = higl.update_low(a, agent, ts.low_buf, keys[0])
            if fuse_rnd:
                agent, m["rnd_loss"] = higl.update_rnd(a, agent, ts.low_buf, keys[1])
            return agent, m

        agent, low_m = jax.lax.scan(low_body, agent, (low_keys, rnd_keys if fuse_rnd else low_keys))
        rnd_loss = low_m.pop("rnd_loss", None)
        planner_on = global_step >= a.planner_start_step

        def high_body(agent, kk):
            return higl.update_high(a, agent, ts.high_buf, ts.low_buf, kk, planner_on, clearance_fn)

        agent, high_m = jax.lax.scan(high_body, agent, jax.random.split(k_high, n_high))

        agent = higl.add_trajectories(agent, ag_traj)
        retrain = (global_step // a.adj_every_steps) > (
            (global_step - steps_per_ep) // a.adj_every_steps
        )
        agent, adj_loss = jax.lax.cond(
            retrain,
            lambda ag, kk: higl.retrain_adjacency(a, ag, kk),
            lambda ag, kk: (ag, jnp.float32(jnp.nan)),
            agent,
            k_adj,
        )

        if use_novelty and not fuse_rnd:

            def rnd_body(agent, kk):
                return higl.update_rnd(a, agent, ts.low_buf, kk)

            agent, rnd_loss = jax.lax.scan(rnd_body, agent, rnd_keys)
        elif not use_novelty:
            rnd_loss = jnp.zeros((1,))
        metrics = {
            **{f"low/{n}": v.mean() for n, v in low_m.items()},
            **{f"high/{n}": v.mean() for n, v in high_m.items()},
            "adjacency/loss": adj_loss,
            "rnd/loss": rnd_loss.mean(),
        }
        return ts.replace(agent=agent), metrics

    def evaluate(agent: higl.HIGLState, key, goal=eval_goal, num_episodes: int = cfg.eval_episodes):
        """Deterministic evaluation: episodes end on success (HIGL ``evaluate_policy``).

        Returns ``(stats, traj)``: per-episode ``success [E]``, ``violations [E]`` (steps with
        clearance < eps before success), ``steps [E]`` (steps to reach the goal, or the episode
        length); and the trajectories (``xy [E, T+1, 2]``, ``subgoal [E, T, 2]``, ``active [E, T]``).
        """
        E = num_episodes
        env_state = jax.vmap(lambda kk: env.reset(kk, goal=goal))(jax.random.split(key, E))

        def step(carry, t):
            env_state, sg, active, stats = carry
            obs = env_state.obs
            new_sg = higl.high_action(a, agent, obs, env_state.info["goal"])
            sg = jnp.where((t % k) == 0, new_sg, sg)
            act = higl.low_action(a, agent, obs, sg)
            nxt = jax.vmap(env.step)(env_state, act)
            sg_used = sg
            sg = obs[:, :2] + sg - nxt.obs[:, :2]
            succ = nxt.metrics["success"] > 0
            stats = dict(
                violations=stats["violations"] + active * nxt.metrics["safety/violations"],
                steps=stats["steps"] + active,
                success=jnp.maximum(stats["success"], active * succ),
            )
            rec = dict(xy=nxt.obs[:, :2], subgoal=obs[:, :2] + sg_used, active=active)
            active = active * (1.0 - succ)
            return (nxt, sg, active, stats), rec

        zeros = jnp.zeros((E,), jnp.float32)
        init_c = (
            env_state,
            jnp.zeros((E, 2)),
            jnp.ones((E,)),
            dict(violations=zeros, steps=zeros, success=zeros),
        )
        (_, _, _, stats), rec = jax.lax.scan(step, init_c, jnp.arange(T))
        traj = dict(
            xy=jnp.concatenate([env_state.obs[None, :, :2], rec["xy"]]).swapaxes(
                0, 1
            ),  # [E, T+1, 2]
            subgoal=rec["subgoal"].swapaxes(0, 1),  # [E, T, 2] absolute subgoal positions
            active=rec["active"].swapaxes(0, 1),  # [E, T] 1 until the goal is reached
        )
        return stats, traj

    def run_chunk(ts: TrainState, chunk: jax.Array):
        """``chunk_episodes`` training episodes then one evaluation. ``chunk`` must be unbatched."""

        def episode(ts, ep):
            key, k_roll, k_learn = jax.random.split(ts.key, 3)
            ts = ts.replace(key=key)
            ts, ep_obs, ag_traj, ep_stats = rollout(ts, k_roll)
            global_step = (ep + 1) * steps_per_ep
            ts, m = learn(ts, k_learn, ep_obs, ag_traj, global_step)
            return ts, {**{f"train/{n}": v for n, v in ep_stats.items()}, **m}

        eps = chunk * cfg.chunk_episodes + jnp.arange(cfg.chunk_episodes)
        ts, m = jax.lax.scan(episode, ts, eps)
        key, k_eval = jax.random.split(ts.key)
        ts = ts.replace(key=key)
        ev, _ = evaluate(ts.agent, k_eval)
        metrics = {n: v.mean() if n != "adjacency/loss" else jnp.nanmean(v) for n, v in m.items()}
        metrics.update(
            {
                "eval/success": ev["success"].mean(),
                "eval/violations": ev["violations"].mean(),
                "eval/steps": ev["steps"].mean(),
                "nonfinite_params": higl.count_nonfinite_params(ts.agent),
            }
        )
        return ts, metrics

    def train(key: jax.Array):
        """The whole run for one seed as a scan over chunks: ``key -> (state, metrics [num_chunks])``."""
        ts = init(key)
        return jax.lax.scan(run_chunk, ts, jnp.arange(cfg.num_chunks))

    return init, run_chunk, train, evaluate


def seed_keys(cfg: TrainConfig) -> jax.Array:
    """One key per seed of the sweep: ``[num_seeds, 2]``."""
    base = jax.random.PRNGKey(cfg.seed)
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.arange(cfg.num_seeds))


def seed_sharding(num_seeds: int, devices: Sequence[jax.Device] | None = None):
    """NamedSharding of the leading seed axis over ``devices`` (default: all visible devices).

    Uses the largest number of the devices that divides ``num_seeds``. Returns None when no
    device list is given and only one device is visible (plain single-device placement).
    """
    if devices is None:
        devices = jax.devices()
        if len(devices) == 1:
            return None
    devices = list(devices)
    if not devices:
        raise ValueError("seed_sharding: the device list is empty")
    n = len(devices)
    while num_seeds % n:
        n -= 1
    mesh = jax.sharding.Mesh(np.asarray(devices[:n]), ("seed",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("seed"))


class NonFiniteError(RuntimeError):
    """A loss, metric or parameter became NaN/inf; the last good checkpoint is kept."""


class Trainer:
    """Host driver: compiles the vmapped (and sharded) sweep, runs chunks, logs, checkpoints, resumes."""

    def __init__(
        self,
        cfg: TrainConfig,
        env: PointMaze | None = None,
        log: Callable[[str], None] = print,
        devices: Sequence[jax.Device] | None = None,
    ):
        """``devices``: where the seed axis is sharded (default: every visible device)."""
        cfg.validate()
        self.cfg = cfg
        self.env = env if env is not None else make_env(cfg)
        self.log = log
        init, run_chunk, _, evaluate = make_train(cfg, self.env)
        self.sharding = seed_sharding(cfg.num_seeds, devices)
        n_dev = len(jax.devices() if devices is None else devices)
        if self.devices_used < n_dev:
            log(
                f"note: {cfg.num_seeds} seeds shard over {self.devices_used} of {n_dev} devices "
                f"(use a multiple of {n_dev} seeds to use them all)"
            )
        self._init = jax.jit(jax.vmap(init))
        self._run_chunk = jax.jit(jax.vmap(run_chunk, in_axes=(0, None)), donate_argnums=0)
        self.evaluate = evaluate

    @property
    def devices_used(self) -> int:
        """How many devices the seed axis is sharded over."""
        return 1 if self.sharding is None else self.sharding.mesh.devices.size

    HOST_FIELDS = ("out_dir", "checkpoint", "tensorboard")

    def with_host_options(self, **changes) -> Trainer:
        """A trainer for the same compiled program with other host-side options (``out_dir``, ...)."""
        bad = set(changes) - set(self.HOST_FIELDS)
        if bad:
            raise ValueError(
                f"only host-side fields {self.HOST_FIELDS} can change without recompiling: {sorted(bad)}"
            )
        other = object.__new__(Trainer)
        other.__dict__.update(self.__dict__)
        other.cfg = dataclasses.replace(self.cfg, **changes)
        return other

    def init_state(self) -> TrainState:
        keys = seed_keys(self.cfg)
        if self.sharding is not None:
            keys = jax.device_put(keys, self.sharding)
        return self._init(keys)

    # ---- checkpoints -------------------------------------------------------------------------
    def _ckpt_dir(self) -> str:
        return os.path.abspath(os.path.join(self.cfg.out_dir, "checkpoints"))

    def config_json(self) -> str:
        return json.dumps(dataclasses.asdict(self.cfg), sort_keys=True, default=str)

    def save(self, state: TrainState, next_chunk: int) -> None:
        checkpoint.save(self._ckpt_dir(), next_chunk, state, self.config_json())

    def restore(self) -> tuple[TrainState, int] | None:
        template = jax.eval_shape(self._init, seed_keys(self.cfg))
        out = checkpoint.restore_latest(self._ckpt_dir(), template, self.config_json())
        if out is None:
            return None
        state, chunk = out
        if self.sharding is not None:
            state = jax.device_put(state, self.sharding)
        return state, chunk

    # ---- the run -----------------------------------------------------------------------------
    def fit(
        self,
        resume: bool = False,
        max_chunks: int | None = None,
        time_budget_s: float | None = None,
    ) -> tuple[TrainState, list[dict]]:
        """Run (or continue) the sweep; returns the final state and per-chunk metrics (host numpy).

        ``max_chunks`` and ``time_budget_s`` stop early at a chunk boundary (the run stays
        resumable): the time budget skips the next chunk when the slowest chunk so far would not
        fit in what is left of it.
        """
        cfg = self.cfg
        os.makedirs(cfg.out_dir, exist_ok=True)
        state, start = None, 0
        if resume:
            restored = self.restore()
            if restored is not None:
                state, start = restored
                self.log(f"resumed from chunk {start} of {cfg.num_chunks}")
        if state is None:
            state = self.init_state()
            with open(os.path.join(cfg.out_dir, "config.json"), "w") as f:
                f.write(self.config_json())
        history = _read_history(cfg) if start > 0 else []
        writers = _JsonlWriters(cfg, truncate_after=start)
        tb = _tensorboard(cfg)
        end = cfg.num_chunks if max_chunks is None else min(cfg.num_chunks, start + max_chunks)
        t0 = time.perf_counter()
        wall0 = float(history[-1].get("wall_s", [0.0])[0]) if history else 0.0
        slowest = 0.0
        for chunk in range(start, end):
            elapsed = time.perf_counter() - t0
            if time_budget_s is not None and chunk > start and elapsed + slowest > time_budget_s:
                self.log(
                    f"time budget of {time_budget_s:.0f}s reached: stopping before chunk {chunk}"
                )
                break
            tc = time.perf_counter()
            state, metrics = self._run_chunk(state, jnp.int32(chunk))
            metrics = jax.device_get(metrics)
            steps = (chunk + 1) * cfg.eval_every_steps
            _check_finite(metrics, steps)
            record = {
                "chunk": chunk,
                "steps": steps,
                **{n: np.asarray(v).tolist() for n, v in metrics.items()},
                # wall-clock seconds of the whole run so far (resumed runs continue the count)
                "wall_s": [wall0 + time.perf_counter() - t0] * cfg.num_seeds,
            }
            history.append(record)
            writers.write(record)
            if tb is not None:
                for n, v in metrics.items():
                    tb.add_scalar(n, float(np.mean(v)), steps)
            if cfg.checkpoint:
                self.save(state, chunk + 1)
            slowest = max(slowest, time.perf_counter() - tc) if chunk > start else 0.0
            elapsed = time.perf_counter() - t0
            done = chunk + 1 - start
            sps = done * cfg.eval_every_steps * cfg.num_seeds / elapsed
            eta = (end - chunk - 1) * elapsed / done
            self.log(
                f"[{chunk + 1:4d}/{cfg.num_chunks}] steps {steps:>8d}/seed  {sps:9.0f} env-steps/s  "
                f"ETA {eta:6.0f}s  eval success {np.mean(metrics['eval/success']):5.2f}  "
                f"eval viol {np.mean(metrics['eval/violations']):6.2f}  "
                f"train viol/ep {np.mean(metrics['train/violations']):6.1f}"
            )
        writers.close()
        return state, history


def _check_finite(metrics: dict[str, Any], steps: int) -> None:
    for name, value in metrics.items():
        v = np.asarray(value)
        if name == "adjacency/loss":
            v = v[~np.isnan(v)]
        if name == "nonfinite_params":
            if np.any(v > 0):
                raise NonFiniteError(
                    f"non-finite parameters after step {steps} ({int(v.max())} entries)"
                )
            continue
        if not np.all(np.isfinite(v)):
            raise NonFiniteError(f"metric {name!r} is not finite at step {steps}: {v}")


class _JsonlWriters:
    """metrics_seed{i}.jsonl, one line per chunk per seed."""

    def __init__(self, cfg: TrainConfig, truncate_after: int):
        self.files = []
        for i in range(cfg.num_seeds):
            path = os.path.join(cfg.out_dir, f"metrics_seed{i}.jsonl")
            lines = []
            if truncate_after > 0 and os.path.exists(path):
                with open(path) as f:
                    lines = [ln for ln in f if json.loads(ln)["chunk"] < truncate_after]
            f = open(path, "w")
            f.writelines(lines)
            self.files.append(f)

    def write(self, record: dict) -> None:
        for i, f in enumerate(self.files):
            row = {n: (v[i] if isinstance(v, list) else v) for n, v in record.items()}
            f.write(json.dumps(row) + "\n")
            f.flush()

    def close(self) -> None:
        for f in self.files:
            f.close()


def _read_history(cfg: TrainConfig) -> list[dict]:
    """Rebuild the per-chunk history (all seeds) from the JSONL files of an interrupted run."""
    return read_history(cfg.out_dir, cfg.num_seeds)


def read_history(out_dir: str, num_seeds: int) -> list[dict]:
    """Per-chunk history of a run directory (values are per-seed lists), from its JSONL files."""
    per_seed = []
    for i in range(num_seeds):
        path = os.path.join(out_dir, f"metrics_seed{i}.jsonl")
        if not os.path.exists(path):
            return []
        with open(path) as f:
            per_seed.append([json.loads(ln) for ln in f])
    history = []
    for rows in zip(*per_seed, strict=False):
        rec = {"chunk": rows[0]["chunk"], "steps": rows[0]["steps"]}
        for n in rows[0]:
            if n not in ("chunk", "steps"):
                rec[n] = [r[n] for r in rows]
        history.append(rec)
    return history


def _tensorboard(cfg: TrainConfig):
    if not cfg.tensorboard:
        return None
    from tensorboardX import SummaryWriter

    return SummaryWriter(os.path.join(cfg.out_dir, "tb"))
