"""The pre-registered experiment behind Table I and Fig. 5: fixed before any of its runs.

A :class:`Protocol` names everything a result depends on: the agents that are trained and the
rows they give (the EBT row executes the HIGL Safe runs through the Fig. 3 tree: the training
EBT computes what HIGL Safe computes), the seed ids ``0..S-1`` shared by every agent (one run
directory per agent, ``num_seeds = S`` from base seed ``base_seed``), the preset and its physics,
the budget, the scored checkpoint (the final one; the best evaluation's only as a labelled
secondary table), episodes per goal, the goals, the evaluation key and the statistics.

``ebt-jax table1 --protocol NAME`` and ``ebt-jax figure5 --protocol NAME`` read exactly the
protocol's runs: :func:`check_run` refuses a run whose config is not the protocol's, or that has
not reached the budget, in one line; a missing run is an error, not a smaller table. Training the
runs: ``python experiments/protocol.py train --protocol NAME`` (resumable, time-budgeted).
"""

from __future__ import annotations

import dataclasses
import json
import os
from typing import Any

from ebt_jax.agents.registry import AGENTS, agent_names
from ebt_jax.train import read_history
from ebt_jax.train.config import PRESETS, TrainConfig, config_json, preset

PAPER_GOALS = ((-1.0, 7.0), (0.0, 8.0), (3.0, 6.5), (9.5, 9.5), (8.0, 4.0))


@dataclasses.dataclass(frozen=True)
class Protocol:
    """One pre-registered Table I / Fig. 5 experiment (see the module docstring)."""

    # name (the runs live in <runs_root>/<agent>, the results are <name>-labelled)
    name: str
    # training preset (its physics, nets and schedule)
    preset: str
    # seeds per agent: seed ids 0..S-1 (fold_in(PRNGKey(base_seed), i)), the same for every agent
    seeds: int
    # environment steps per seed (the budget; the final checkpoint at this step is scored)
    total_steps: int
    # agents trained, one run directory (one compiled sweep of all seeds) each: the registered
    # agents whose rows have no run of their own to fall back on
    trained: tuple[str, ...] = tuple(a for a in agent_names() if AGENTS[a].row_from is None)
    # Table I rows -> the trained agent whose runs the row executes (the EBT row: HIGL Safe's
    # runs through the Fig. 3 tree, its registry entry's row_from)
    rows: tuple[tuple[str, str], ...] = tuple((a, AGENTS[a].row_from or a) for a in agent_names())
    # base seed of every run
    base_seed: int = 0
    # scored checkpoint: "latest" (= the final one, at total_steps); "best" only as secondary
    checkpoint: str = "latest"
    # deterministic episodes per goal and seed (paper: 500)
    episodes_per_goal: int = 500
    # execution goals (paper Fig. 4)
    goals: tuple[tuple[float, float], ...] = PAPER_GOALS
    # key of the evaluation episodes' start jitter
    eval_seed: int = 1234
    # bootstrap resamples of the per-seed means (95% interval)
    bootstrap: int = 10_000
    # where the runs are trained
    runs_root: str = "runs/protocol"
    # env fields changed from the preset's (an amendment registered before its runs), and why
    env_changes: tuple[tuple[str, Any], ...] = ()
    amendment: str = ""

    def run_dir(self, agent: str) -> str:
        """The run directory of a trained agent."""
        return os.path.join(self.runs_root, self.name, agent)

    def config(self, agent: str) -> TrainConfig:
        """The exact TrainConfig of an agent's run."""
        cfg = preset(
            self.preset,
            agent,
            num_seeds=self.seeds,
            seed=self.base_seed,
            total_steps=self.total_steps,
        )
        return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, **dict(self.env_changes)))

    def row_agent(self, row: str) -> str:
        """The trained agent whose runs Table I row ``row`` executes."""
        return dict(self.rows)[row]

    def validate(self) -> None:
        """Fail on a protocol that cannot run."""
        if self.preset not in PRESETS:
            raise ValueError(f"protocol {self.name}: unknown preset {self.preset!r}")
        if self.seeds < 2:
            raise ValueError(f"protocol {self.name}: statistics over runs need >= 2 seeds")
        if self.checkpoint not in ("latest", "best"):
            raise ValueError(f"protocol {self.name}: checkpoint must be 'latest' or 'best'")
        if self.env_changes and not self.amendment:
            raise ValueError(f"protocol {self.name}: env_changes without an amendment saying why")
        for row, agent in self.rows:
            if agent not in self.trained:
                raise ValueError(f"protocol {self.name}: row {row} executes untrained {agent!r}")
        cfg = self.config(self.trained[0])
        if self.total_steps % cfg.eval_every_steps:
            raise ValueError(
                f"protocol {self.name}: total_steps {self.total_steps} is not a whole number of "
                f"{cfg.eval_every_steps}-step chunks"
            )


# Amendment 1 (2026-12-24, before any of its runs): on MJX the observation carries qvel, as HIGL's
# PointMaze-v1 observation does ([x, y, theta, vx, vy, omega, 0.001 t]; higl_facts 1.5). The
# presets' zero velocities are HIGL's values only where qvel is 0 (the kinematic twin); on MJX a
# wall contact builds qvel (vy = -2.28 pushed into the inner wall's face) that a zero-velocity
# policy cannot see, and HIGL's evaluation violations all sit at that face (README, "The HIGL
# baseline"). The registered protocols stay as they were; their runs keep their names.
QVEL = (("obs_velocity", "qvel"),)
QVEL_WHY = "observe qvel on MJX, as HIGL's PointMaze-v1 observation does (amendment 1)"

CPU = Protocol(name="cpu", preset="cpu", seeds=4, total_steps=300_000)
PAPER = Protocol(name="paper", preset="paper", seeds=8, total_steps=500_000)


def amended(p: Protocol, suffix: str, env_changes: tuple, why: str) -> Protocol:
    """``p`` with an amendment: named ``<name>_<suffix>`` (its own runs), its env changed."""
    return dataclasses.replace(p, name=f"{p.name}_{suffix}", env_changes=env_changes, amendment=why)


PROTOCOLS: dict[str, Protocol] = {
    # the CPU run: the cpu preset, 4 seeds per agent, its own budget
    "cpu": CPU,
    # paper scale (a GPU run): HIGL's budget, 8 seeds per agent
    "paper": PAPER,
    # the same two with amendment 1
    "cpu_qvel": amended(CPU, "qvel", QVEL, QVEL_WHY),
    "paper_qvel": amended(PAPER, "qvel", QVEL, QVEL_WHY),
    # the tests' and dry runs' protocol: the tiny preset, seconds of training
    "tiny": Protocol(
        name="tiny", preset="tiny", seeds=2, total_steps=400, episodes_per_goal=4, bootstrap=200
    ),
}


def get(name: str, runs_root: str | None = None) -> Protocol:
    """The protocol named ``name`` (runs under ``runs_root`` when given)."""
    if name not in PROTOCOLS:
        raise ValueError(f"unknown protocol {name!r}; choose one of {tuple(PROTOCOLS)}")
    p = PROTOCOLS[name]
    if runs_root is not None:
        p = dataclasses.replace(p, runs_root=runs_root)
    p.validate()
    return p


def _diff(expected: Any, found: Any, path: str = "") -> str | None:
    """The first field (dotted path) where two JSON values differ, with both values."""
    if isinstance(expected, dict) and isinstance(found, dict):
        for k in sorted(set(expected) | set(found)):
            d = _diff(expected.get(k), found.get(k), f"{path}.{k}" if path else k)
            if d:
                return d
        return None
    return None if expected == found else f"{path}: {found!r} (protocol: {expected!r})"


def check_run(protocol: Protocol, agent: str, final: bool = True) -> str:
    """The run directory of ``agent``, checked against the protocol (ValueError in one line
    otherwise): its config.json is the protocol's config exactly and, with ``final``, its
    newest metrics reach the budget."""
    run_dir = protocol.run_dir(agent)
    path = os.path.join(run_dir, "config.json")
    if not os.path.exists(path):
        raise FileNotFoundError(
            f"protocol {protocol.name}: run {run_dir} is missing (train it with "
            f"`python experiments/protocol.py train --protocol {protocol.name}`)"
        )
    with open(path) as f:
        found = json.load(f)
    expected = json.loads(config_json(protocol.config(agent)))
    diff = _diff(expected, found)
    if diff:
        raise ValueError(f"protocol {protocol.name}: run {run_dir} does not match it in {diff}")
    if final:
        steps = steps_done(run_dir)
        if steps < protocol.total_steps:
            raise ValueError(
                f"protocol {protocol.name}: run {run_dir} has reached {steps} of its "
                f"{protocol.total_steps} steps (resume its training)"
            )
    return run_dir


def steps_done(run_dir: str) -> int:
    """Environment steps per seed in the run's metrics (0 without any)."""
    history = read_history(run_dir, 1)
    return int(history[-1]["steps"]) if history else 0
