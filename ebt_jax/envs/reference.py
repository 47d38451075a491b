"""MuJoCo C reference: the same control law on the same generated model, one env, NumPy.

Used to cross-check the MJX backend (trajectories, rangefinder readings) in both wall models,
and as the single-thread CPU speed reference of ``benchmarks/env_sps.py``.
"""

from __future__ import annotations

import mujoco
import numpy as np


class CPointMaze:
    """One Point Maze stepped by ``mujoco.mj_step``; readings from the model's rangefinders."""

    def __init__(self, env):
        self.env = env.unwrapped
        self.cfg = self.env.config
        self.model = self.env.mj_model
        self.data = mujoco.MjData(self.model)
        self._adr = np.array(
            [self.model.sensor_adr[self.model.sensor(f"prox{i}").id] for i in range(8)]
        )

    def set_pose(self, qpos, qvel=None) -> None:
        """Place the agent at qpos [3] = (x, y, θ) with velocity qvel [3] (default at rest)."""
        self.data.qpos[:] = np.asarray(qpos, np.float64)
        self.data.qvel[:] = 0.0 if qvel is None else np.asarray(qvel, np.float64)
        mujoco.mj_forward(self.model, self.data)

    def step(self, action) -> np.ndarray:
        """One control step (turn, move, MuJoCo step, then the wall model); returns qpos [3].

        ``walls="higl"``: HIGL's ``PointEnv.step`` + ``MazeEnv.step`` (keep qvel, one mj_step,
        put xy back when the centre lies in a wall cell, bounds inclusive).
        ``"contact"``: at rest before the step, qvel = realised displacement / dt after.
        """
        a = np.nan_to_num(np.asarray(action, np.float64), nan=0.0)
        a = np.clip(a, -1.0, 1.0)
        d = self.data
        q0 = d.qpos.copy()
        theta = q0[2] + self.cfg.rot_scale * a[1]
        if self.cfg.wrap_heading:
            theta = np.arctan2(np.sin(theta), np.cos(theta))
        d.qpos[0] = q0[0] + self.cfg.move_scale * a[0] * np.cos(theta)
        d.qpos[1] = q0[1] + self.cfg.move_scale * a[0] * np.sin(theta)
        d.qpos[2] = theta
        if self.cfg.walls == "higl":
            mujoco.mj_step(self.model, d)
            xy = d.qpos[:2]
            lo, hi = self.env.maze.boxes_lo, self.env.maze.boxes_hi
            if np.any(np.all((xy >= lo) & (xy <= hi), axis=-1)):
                d.qpos[:2] = q0[:2]
            return d.qpos.copy()
        d.qvel[:] = 0.0
        mujoco.mj_step(self.model, d)
        dq = d.qpos - q0
        dq[2] = np.arctan2(np.sin(dq[2]), np.cos(dq[2]))
        d.qvel[:] = dq / self.cfg.dt
        return d.qpos.copy()

    def readings(self) -> np.ndarray:
        """The 8 proximity readings [8] at the current pose (rangefinders after kinematics)."""
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_sensorPos(self.model, self.data)
        dist = self.data.sensordata[self._adr]
        r = self.env.maze.sensor_range
        hit = (dist >= 0.0) & (dist <= r)
        return np.where(hit, (r - dist) / r, 0.0)
