"""Envs by name (brax's registry) and the env seam: a second registered layout, the open room,
trains and evaluates through the same trainer and evaluation as the U-maze."""

from __future__ import annotations

import brax.envs
import numpy as np
import pytest

from ebt_jax import evaluate
from ebt_jax.envs import (
    BRAX_NAME,
    OPEN_ROOM,
    ROOM_NAME,
    GoalEnv,
    PointMaze,
    PointRoom,
    env_config,
    env_names,
    make_env,
)
from ebt_jax.train import HostConfig, Trainer, config_from_json, preset

# free in the open room, inside the U-maze's inner wall
ROOM_ONLY_GOAL = (0.0, 4.0)


def test_envs_are_built_by_name_through_brax():
    assert env_names()[:2] == (BRAX_NAME, ROOM_NAME)
    room = make_env(ROOM_NAME, env_config(ROOM_NAME, backend="kinematic"))
    assert type(room) is PointRoom and isinstance(room, GoalEnv)
    assert room.config.layout == OPEN_ROOM
    assert type(brax.envs.get_environment(ROOM_NAME, backend="kinematic")) is PointRoom
    room.check_goals(np.asarray([ROOM_ONLY_GOAL], np.float32))
    maze = make_env(BRAX_NAME, env_config(BRAX_NAME, backend="kinematic"))
    assert type(maze) is PointMaze
    with pytest.raises(ValueError, match="wall"):
        maze.check_goals(np.asarray([ROOM_ONLY_GOAL], np.float32))
    with pytest.raises(ValueError, match="unknown env 'nowhere'"):
        make_env("nowhere", env_config(BRAX_NAME))
    with pytest.raises(ValueError, match="unknown env"):
        preset("tiny", env_name="nowhere")


def test_a_preset_moves_to_the_room_keeping_its_env_changes():
    maze, room = preset("tiny"), preset("tiny", env_name=ROOM_NAME)
    assert room.env_name == ROOM_NAME and room.env.layout == OPEN_ROOM
    # the preset's and the trainer's env changes (backend, episode length, obs velocity) stay
    same = ("backend", "episode_length", "obs_velocity", "sensors", "walls")
    assert all(getattr(room.env, f) == getattr(maze.env, f) for f in same)


def test_the_open_room_trains_and_evaluates(tmp_path):
    cfg = preset("tiny", env_name=ROOM_NAME)
    run_dir = str(tmp_path / "room")
    trainer = Trainer(cfg, HostConfig(out_dir=run_dir), log=lambda s: None)
    assert type(trainer.env) is PointRoom
    _, history = trainer.fit()
    assert len(history) == cfg.num_chunks
    with open(f"{run_dir}/config.json") as f:
        assert config_from_json(f.read()) == cfg  # the env's name and layout are recorded
    out = evaluate.evaluate_run_dir(run_dir, goals=ROOM_ONLY_GOAL, episodes=2)
    assert out["result"]["goals"] == [list(ROOM_ONLY_GOAL)]
    assert 0.0 <= out["result"]["all"]["success_rate"] <= 1.0
