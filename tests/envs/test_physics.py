"""The physics variants of HIGL's wall model (envs.maze.PHYSICS) and the shared-contact RK4 step."""

import json
import pathlib

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from ebt_jax.envs import PointMaze
from ebt_jax.envs.maze import PHYSICS
from ebt_jax.envs.point_physics import SharedContactRK4, broadphase_pairs, check_matches_model

RESULTS = pathlib.Path(__file__).resolve().parents[2] / "benchmarks" / "results"


@pytest.fixture(scope="module")
def shared_env():
    return PointMaze(backend="mjx", walls="higl", physics="rk4_shared_contacts")


@pytest.fixture(scope="module")
def pushes(shared_env):
    """200 wall-pressing pre-states (qpos, qvel) and actions: forward moves from near walls."""
    rng = np.random.default_rng(0)
    (x0, y0), (x1, y1) = shared_env.maze.bounds
    qpos, qvel, act = [], [], []
    while len(qpos) < 200:
        p = rng.uniform((x0, y0), (x1, y1))
        c = float(shared_env.clearance(jnp.asarray(p, jnp.float32)))
        if 0.3 < c < 0.9:
            qpos.append([*p, rng.uniform(-np.pi, np.pi)])
            qvel.append(rng.normal(0.0, 2.0, 3))
            act.append([1.0, rng.normal(0.0, 0.3)])
    return [jnp.asarray(np.array(x), jnp.float32) for x in (qpos, qvel, act)]


def _targets(q, a):
    th = q[:, 2] + a[:, 1]
    return jnp.stack(
        [q[:, 0] + 0.2 * a[:, 0] * jnp.cos(th), q[:, 1] + 0.2 * a[:, 0] * jnp.sin(th), th], 1
    )


def _full_model(env, iterations=None):
    """The env's own MJCF without the broad phase (every wall pair collided): (MjModel, its MJX
    model, MJX data of it)."""
    m = mujoco.MjModel.from_xml_string(
        env.maze.to_mjcf(walls="higl", physics=env.config.physics, iterations=iterations)
    )
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_SENSOR
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, mjx.put_model(m, impl="jax"), mjx.put_data(m, d, impl="jax")


def _mjx_step(env, iterations=10):
    """mjx.step on the env's own MJCF with a converging solver (up to ``iterations``), every
    wall pair collided (no broad phase)."""
    _, mm, tmpl = _full_model(env, iterations)

    def one(q, v):
        d = mjx.step(mm, tmpl.replace(qpos=q, qvel=v))
        return d.qpos, d.qvel

    return jax.jit(jax.vmap(one))


def test_closed_form_mass_matrix_and_bias_are_mujocos(shared_env):
    check_matches_model(shared_env.mj_model, shared_env._agent_body)


def test_rows_and_solver_reproduce_mjx_rk4_when_every_stage_collides(shared_env, pushes):
    """With contacts found again at every stage, the step is MuJoCo's RK4: the pyramidal rows,
    impedance and the dense Newton solve give MJX's converged accelerations."""
    q, v, a = pushes
    exact = SharedContactRK4(
        shared_env.mj_model, shared_env.mjx_model, shared_env._agent_body, 8, True
    )
    tmpl = shared_env._mjx_template
    ours = jax.jit(jax.vmap(lambda q, v: exact.step(tmpl, q, v)[1:]))(_targets(q, a), v)
    ref = _mjx_step(shared_env)(_targets(q, a), v)
    err = np.linalg.norm(np.asarray(ours[0] - ref[0])[:, :2], axis=1)
    assert np.percentile(err, 90) < 1e-5, np.percentile(err, [50, 90, 99])
    # the pushes do press on walls: the contact forces change the velocity
    assert float(jnp.max(jnp.abs(ref[1] - v))) > 1.0


def test_shared_contacts_step_stays_close_to_mjx_rk4(shared_env, pushes):
    """The env's step (contacts of stage 0 shared by the four stages) against MuJoCo's RK4 of
    the same model, on steps that all press on walls (benchmarks/physics_fidelity.py scores the
    variant against MuJoCo C on HIGL's exact model over whole workloads)."""
    q, v, a = pushes
    shared, tmpl = shared_env._shared_rk4, shared_env._mjx_template
    assert shared is not None and not shared.collide_every_stage
    ours, _ = jax.jit(jax.vmap(lambda q, v: shared.step(tmpl, q, v)[1:]))(_targets(q, a), v)
    ref, _ = _mjx_step(shared_env)(_targets(q, a), v)
    err = np.linalg.norm(np.asarray(ours - ref)[:, :2], axis=1)
    assert np.percentile(err, 50) < 2e-3 and np.percentile(err, 95) < 0.05, np.percentile(
        err, [50, 95, 100]
    )


def test_every_variant_builds_and_an_unknown_one_is_refused():
    for name in PHYSICS:
        PointMaze(backend="kinematic", physics=name)
    with pytest.raises(ValueError, match="physics"):
        PointMaze(backend="kinematic", physics="nope")


def test_the_paper_preset_uses_the_fidelity_reports_choice():
    from ebt_jax.train import preset

    report = json.loads((RESULTS / "physics_fidelity.json").read_text())
    chosen = report["chosen"]
    assert chosen in PHYSICS and report["variants"][chosen]["passes_all"]
    assert preset("paper", "higl").env.physics == chosen
    assert preset("cpu", "higl").env.physics == chosen


def test_broadphase_bound_holds_at_every_pose_and_culls(shared_env):
    """No pose in the maze has more wall pairs of one agent geom with overlapping bounding
    spheres (MJX's broad-phase distance) than the bound the MJX model keeps, and the bound is
    below the maze's 18 walls, so the broad phase drops pairs."""
    m, body = shared_env.mj_model, shared_env._agent_body
    bound = broadphase_pairs(m, body)
    assert shared_env.mjx_model.numeric_data.tolist() == [bound]
    walls = np.flatnonzero(m.geom_bodyid == 0)
    assert bound < walls.size
    rng = np.random.default_rng(1)
    (x0, y0), (x1, y1) = shared_env.maze.bounds
    data = mujoco.MjData(m)
    worst = 0
    for _ in range(3000):
        data.qpos[:] = [*rng.uniform((x0, y0), (x1, y1)), rng.uniform(-np.pi, np.pi)]
        mujoco.mj_kinematics(m, data)
        for g in np.flatnonzero(m.geom_bodyid == body):
            gap = np.linalg.norm(data.geom_xpos[walls] - data.geom_xpos[g], axis=1)
            overlap = gap - m.geom_rbound[walls] - m.geom_rbound[g] < 0
            worst = max(worst, int(overlap.sum()))
    assert 0 < worst <= bound


def test_broadphase_keeps_every_active_contact(shared_env, pushes):
    """The culled model's active contacts are the full model's, pair by pair, on wall-pressing
    poses (each agent geom's pairs nearest by bounding sphere are kept)."""
    q, v, a = pushes
    m, mx, d_full = _full_model(shared_env)
    assert m.nnumeric == 0
    full = SharedContactRK4(m, mx, shared_env._agent_body)
    culled = shared_env._shared_rk4
    tmpl = shared_env._mjx_template

    def active(phys, data, q):
        con = phys.contacts(data, q)[1]
        return con.geom, con.dist

    targets = _targets(q, a)
    gf, df = jax.jit(jax.vmap(lambda q: active(full, d_full, q)))(targets)
    gc, dc = jax.jit(jax.vmap(lambda q: active(culled, tmpl, q)))(targets)
    assert gc.shape[1] < gf.shape[1]
    pressing = 0

    def pairs(geoms, dists):  # the active contacts as sorted (geom pair, depth)
        return sorted(
            (tuple(g), round(float(d), 5)) for g, d in zip(geoms, dists, strict=True) if d < 0
        )

    for i in range(targets.shape[0]):
        want, got = pairs(gf[i], df[i]), pairs(gc[i], dc[i])
        assert got == want, (i, got, want)
        pressing += bool(want)
    assert pressing > 100
