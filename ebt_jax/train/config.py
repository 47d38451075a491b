"""Run configuration (docs/design.md#training): the compiled ``TrainConfig``, the host-only ``HostConfig``, presets.

The environment config *is* the env's own :class:`~ebt_jax.envs.PointMazeConfig` (every env
field is a run field, recorded in ``config.json`` and checked on resume); the trainer only
changes its defaults (:data:`TRAIN_ENV`). Host-only options (where files go, whether to
checkpoint) live in :class:`HostConfig`, outside the compiled config, so a run directory can be
moved and still be evaluated or resumed.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from typing import Annotated, Union

import tyro

from ebt_jax.agents.config import AgentConfig
from ebt_jax.agents.registry import AGENTS, agent_config, check_agent, default_agent
from ebt_jax.envs import BRAX_NAME, PointMazeConfig, check_env_name, env_config
from ebt_jax.validation import check_int, check_real, fail

# The environment config of a run is the env's own config.
EnvConfig = PointMazeConfig

# Training defaults of the env: HIGL's observation velocities (its teleport leaves them ~0).
TRAIN_ENV = PointMazeConfig(obs_velocity="zero")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One training run (or a sweep over ``num_seeds`` seeds in one compiled program)."""

    # the agent and its HIGL hyperparameters
    agent: AgentConfig = agent_config(default_agent())
    # the env, by its name in brax's registry (ebt_jax.envs.registry)
    env_name: str = BRAX_NAME
    # the maze, physics, safety thresholds and evaluation goal (the env's own config)
    env: PointMazeConfig = TRAIN_ENV
    # base seed; seed i of a sweep uses fold_in(PRNGKey(seed), i)
    seed: int = 0
    # seeds trained side by side in one compiled program (vmapped, sharded)
    num_seeds: int = 1
    # parallel environments per seed, in lockstep (HIGL: 1)
    num_envs: int = 1
    # environment steps per seed (HIGL 500k = 1000 episodes of 500)
    total_steps: int = 500_000
    # environment steps between evaluations (HIGL eval_freq 5000)
    eval_every_steps: int = 5_000
    # deterministic evaluation episodes per evaluation on env.eval_goal (paper: 5)
    eval_episodes: int = 20
    # controller TD3 updates per env step (HIGL: 1)
    low_updates_per_step: float = 1.0
    # manager updates per high-level transition (HIGL: 1)
    high_updates_per_subgoal: float = 1.0
    # RND updates per env step (HIGL: 1)
    rnd_updates_per_step: float = 1.0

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
        """Fail fast, before anything is compiled, on configs that cannot run as asked: every
        field of the run, its agent and its env in range; raises ``ConfigError`` naming the
        field, the value and what is allowed."""
        self.agent.validate("agent.")
        self.env.validate("env.")
        a, T = self.agent, self.env.episode_length
        check_agent(a.name)
        check_env_name(self.env_name)
        check_int("seed", self.seed)
        for name in ("num_seeds", "num_envs", "total_steps", "eval_every_steps", "eval_episodes"):
            check_int(name, getattr(self, name), low=1)
        for name in ("low_updates_per_step", "high_updates_per_subgoal", "rnd_updates_per_step"):
            check_real(name, getattr(self, name), low=0)
        if T % a.k:
            fail("env.episode_length", T, f"a multiple of agent.k ({a.k})")
        if self.env.terminate_on_success:
            fail("env.terminate_on_success", True, "False: training episodes never end early")
        if self.env.sensors != a.safe:
            fail(
                "env.sensors",
                self.env.sensors,
                f"{a.safe} for agent {a.name!r} (safe={a.safe}): the safe agents observe the 8 "
                f"proximity readings, the others do not",
            )
        if self.eval_every_steps % self.steps_per_episode:
            fail(
                "eval_every_steps",
                self.eval_every_steps,
                f"a multiple of the steps per lockstep episode (num_envs * episode_length = "
                f"{self.steps_per_episode})",
            )
        if self.total_steps % self.eval_every_steps:
            fail(
                "total_steps",
                self.total_steps,
                f"a positive multiple of eval_every_steps ({self.eval_every_steps}): the run is "
                f"a whole number of evaluation chunks",
            )
        if a.low_buffer_size < max(a.batch_size, self.steps_per_episode):
            fail(
                "agent.low_buffer_size",
                a.low_buffer_size,
                f"large enough to hold a batch ({a.batch_size}) and one lockstep episode "
                f"({self.steps_per_episode} transitions)",
            )
        if a.high_buffer_size < max(a.batch_size, self.steps_per_episode // a.k):
            fail(
                "agent.high_buffer_size",
                a.high_buffer_size,
                f"large enough to hold a batch ({a.batch_size}) and one lockstep episode "
                f"({self.steps_per_episode // a.k} segments)",
            )
        if self.steps_per_episode < a.batch_size:
            fail(
                "agent.batch_size",
                a.batch_size,
                f"<= one episode's low-level transitions ({self.steps_per_episode}): the first "
                f"update needs a full batch",
            )
        if (
            self.steps_per_episode < a.initial_sample
            and a.planner_start_step < self.steps_per_episode
        ):
            fail(
                "agent.planner_start_step",
                a.planner_start_step,
                f">= one episode ({self.steps_per_episode} steps): the planner would start "
                f"before the buffer holds initial_sample ({a.initial_sample}) states",
            )


@dataclasses.dataclass(frozen=True)
class HostConfig:
    """Host-side options of a run: not compiled, not part of config.json (a run dir can move)."""

    # metrics (JSONL), config.json, checkpoints and figures go here
    out_dir: str = "runs/default"
    # write an orbax checkpoint after every chunk
    checkpoint: bool = True
    # newest checkpoints kept
    max_to_keep: int = 2
    # also keep the checkpoint of the best evaluation so far (mean eval success over the seeds,
    # the first chunk to reach it) in <out_dir>/checkpoints_best/: load it as RUN_DIR@best
    keep_best: bool = True
    # also write TensorBoard scalars
    tensorboard: bool = False


def _paper(agent: str) -> TrainConfig:
    """HIGL's budget and nets, MJX physics (a GPU run)."""
    return TrainConfig(agent=agent_config(agent))


def _cpu(agent: str) -> TrainConfig:
    """HIGL's schedule on a 2-core CPU: the paper's physics (MJX, the variant the fidelity
    report chose) with 128-128 nets instead of 300-300 and a 300k budget; every other value is
    the paper's."""
    return TrainConfig(agent=agent_config(agent, hidden=(128, 128)), total_steps=300_000)


def _kinematic(agent: str, episode_length: int, agent_fields: dict, **run) -> TrainConfig:
    """A CPU run on the kinematic twin with episodes of ``episode_length`` steps:
    ``agent_fields`` over the agent's defaults, ``run`` over TrainConfig's."""
    env = dataclasses.replace(TRAIN_ENV, backend="kinematic", episode_length=episode_length)
    return TrainConfig(agent=agent_config(agent, **agent_fields), env=env, **run)


def _quick(agent: str) -> TrainConfig:
    """CPU minutes: the kinematic twin, small nets, 4 lockstep envs, and more manager updates per
    transition with higher learning rates than HIGL so that something is learned in the budget."""
    nets = dict(hidden=(64, 64), batch_size=64, actor_lr=3e-4, critic_lr=3e-3)
    hierarchy = dict(planner_start_step=10_000, adj_every_steps=10_000, adj_epochs=5)
    memory = dict(initial_sample=256, low_buffer_size=50_000, high_buffer_size=10_000)
    schedule = dict(num_envs=4, total_steps=40_000, eval_every_steps=4_000, eval_episodes=10)
    updates = dict(
        low_updates_per_step=0.5, high_updates_per_subgoal=4.0, rnd_updates_per_step=0.05
    )
    return _kinematic(agent, 200, {**nets, **hierarchy, **memory}, **schedule, **updates)


def _tiny(agent: str) -> TrainConfig:
    """Seconds on a CPU: the tests' run."""
    nets = dict(hidden=(32, 32), batch_size=32)
    hierarchy = dict(planner_start_step=200, adj_every_steps=400, adj_epochs=1)
    landmarks = dict(n_landmark_coverage=8, n_landmark_novelty=4)
    memory = dict(initial_sample=64, low_buffer_size=2_000, high_buffer_size=500)
    schedule = dict(num_envs=2, total_steps=400, eval_every_steps=200, eval_episodes=4)
    updates = dict(low_updates_per_step=0.2, rnd_updates_per_step=0.2)
    return _kinematic(
        agent, 50, {**nets, **hierarchy, **landmarks, **memory}, **schedule, **updates
    )


# Named configurations: name -> (agent name -> TrainConfig).
PRESETS: dict[str, Callable[[str], TrainConfig]] = {
    "paper": _paper,
    "cpu": _cpu,
    "quick": _quick,
    "tiny": _tiny,
}


def preset(
    name: str, agent: str | None = None, env_name: str | None = None, **overrides
) -> TrainConfig:
    """Preset ``name`` for ``agent`` (None: the registry's default agent) in env ``env_name``
    (None: the presets' own), with TrainConfig field ``overrides``; the env's sensors follow the
    agent (the safe agents observe the proximity readings)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {tuple(PRESETS)}")
    cfg = PRESETS[name](default_agent() if agent is None else agent)
    if env_name is not None:
        cfg = with_env(cfg, env_name)
    cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, sensors=cfg.agent.safe))
    host = sorted(set(overrides) & {f.name for f in dataclasses.fields(HostConfig)})
    if host:
        raise TypeError(f"{host} are host options: pass them as HostConfig, not TrainConfig fields")
    return dataclasses.replace(cfg, **overrides) if overrides else cfg


def with_agent(cfg: TrainConfig, name: str) -> TrainConfig:
    """``cfg`` for agent ``name``: the hyperparameters stay, the fields any agent sets (e.g.
    ``safe``) take ``name``'s values, and the env's sensors follow the agent."""
    entry = check_agent(name)
    base = entry.config(name=name)
    agent_fields = {f for entry in AGENTS.values() for f in entry.defaults}
    changes = {f: getattr(base, f) for f in agent_fields}
    agent = dataclasses.replace(cfg.agent, name=name, **{**changes, **entry.defaults})
    env = dataclasses.replace(cfg.env, sensors=agent.safe)
    return dataclasses.replace(cfg, agent=agent, env=env)


def with_env(cfg: TrainConfig, name: str) -> TrainConfig:
    """``cfg`` in env ``name``: that env's default config, with every field ``cfg``'s env sets
    away from the env defaults (the trainer's :data:`TRAIN_ENV` and the preset's: backend,
    episode length, ...) set alike."""
    plain = PointMazeConfig()
    changed = {
        f.name: getattr(cfg.env, f.name)
        for f in dataclasses.fields(plain)
        if getattr(cfg.env, f.name) != getattr(plain, f.name)
    }
    return dataclasses.replace(cfg, env_name=name, env=env_config(name, **changed))


# A TrainConfig on the command line: every preset for every agent as a tyro subcommand named
# "<preset>-<agent>" (listed by --help), then any field as a flag (--num-seeds, --env.backend).
PresetConfig = Annotated[
    Union[  # noqa: UP007 (tyro needs a runtime Union of subcommands)
        tuple(
            Annotated[TrainConfig, tyro.conf.subcommand(f"{p}-{a}", default=preset(p, a))]
            for p in PRESETS
            for a in AGENTS
        )
    ],
    tyro.conf.OmitSubcommandPrefixes,
]


def config_json(cfg: TrainConfig) -> str:
    """The canonical JSON of a run config (config.json, and the config item of checkpoints)."""
    return json.dumps(dataclasses.asdict(cfg), sort_keys=True, default=str)


# Fields added after runs were written with them absent: the value those runs used (not the new
# default), so that an older run directory is evaluated and resumed with the physics it trained in.
LEGACY_VALUES: dict[str, object] = {
    # MuJoCo's own caps, before PointMazeConfig made them fields
    "config.env.solver_iterations": 100,
    "config.env.solver_ls_iterations": 50,
    # HIGL-wall physics before the variants of envs.maze.PHYSICS: merged walls, raised floor
    "config.env.physics": "merged",
    # the unsafe-subgoal penalty was fixed into the stored segment reward
    "config.agent.subgoal_penalty": "stored",
}


# Fields that moved into a nested config: old path -> the group they belong to now.
MOVED_FIELDS: dict[str, str] = {
    "config.agent.network_pass_rows": "perf",
    "config.agent.paired_passes": "perf",
}


def _moved_in(data: dict, where: str) -> dict:
    """``data`` (the fields at ``where``) with fields of :data:`MOVED_FIELDS` put in their group."""
    moved = {k: v for k, v in data.items() if MOVED_FIELDS.get(f"{where}.{k}")}
    if not moved:
        return data
    out = {k: v for k, v in data.items() if k not in moved}
    for name, value in moved.items():
        group = MOVED_FIELDS[f"{where}.{name}"]
        out[group] = {**out.get(group, {}), name: value}
    return out


def _from_dict(cls, data: dict, where: str):
    """Rebuild a (nested) frozen config dataclass from its ``dataclasses.asdict`` form; a field
    the data lacks takes its :data:`LEGACY_VALUES` entry, else its default."""
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected an object, got {type(data).__name__}")
    data = _moved_in(data, where)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ValueError(f"{where}: unknown fields {unknown} (written by another ebt-jax version?)")
    kwargs = {
        name: LEGACY_VALUES[f"{where}.{name}"]
        for name in fields
        if name not in data and f"{where}.{name}" in LEGACY_VALUES
    }
    for name, value in data.items():
        default = fields[name].default
        if dataclasses.is_dataclass(default):
            sub = type(default)
            if isinstance(default, AgentConfig) and isinstance(value, dict):
                # an agent's config is of its registered class
                sub = AGENTS[value["name"]].config if value.get("name") in AGENTS else sub
            kwargs[name] = _from_dict(sub, value, f"{where}.{name}")
        elif isinstance(value, list):
            kwargs[name] = tuple(value)
        else:
            kwargs[name] = value
    return cls(**kwargs)


def normalize_config(data: dict) -> dict:
    """A stored config (dict) in this version's form: missing fields filled as
    :func:`config_from_json` fills them."""
    return json.loads(config_json(_from_dict(TrainConfig, data, "config")))


def config_from_json(text: str) -> TrainConfig:
    """The :class:`TrainConfig` of a run directory's ``config.json`` (missing fields: their
    :data:`LEGACY_VALUES` entry, else defaults)."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"config.json is not valid JSON: {e}") from None
    return _from_dict(TrainConfig, data, "config")
