"""One MuJoCo step of HIGL's point, RK4 with the step's contacts shared by its four stages.

MuJoCo's RK4 (``mj_RungeKutta``, ``mjx.step``) runs the whole forward pipeline at each of its
four stages: kinematics, collision detection, constraint rows, the constraint solver. For HIGL's
point (slide x, slide y, hinge z; a sphere and a heading-arrow box against static wall boxes)
the stages differ by a displacement of ``dt·v`` (a few hundredths), so this step finds the
contacts once, at the stage-0 pose, with MJX's own collision functions, and at every stage:

- moves each contact's depth by the stage's displacement along its normal (``J_n · Δq``);
- builds MuJoCo's pyramidal soft-constraint rows (condim 3: four edges ``J_n ± μ J_t``), with
  MuJoCo's impedance, stiffness and damping (``mjx`` ``constraint._kbi``, the same formula)
  and regulariser ``R = invweight·(1 − imp)/imp``;
- computes the mass matrix and the velocity-product force of the three-DOF body in closed form
  (body mass, centre of mass and inertia read from the compiled model);
- solves MuJoCo's primal problem ``min_a ½‖a − a_smooth‖²_M + Σ_rows ½ D (J a − aref)²₋`` with
  dense Newton iterations (3 × 3 systems) to convergence, instead of MuJoCo's capped iterative
  solver.

Contacts inactive at stage 0 stay inactive (their rows are zero), as in a step whose stages do
not re-run collision detection. ``benchmarks/physics_fidelity.py`` scores the result against
MuJoCo C on HIGL's exact model (variant ``"rk4_shared_contacts"`` of ``envs.maze.PHYSICS``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco.mjx._src import collision_driver, constraint, smooth

# RK4 tableau as MuJoCo's: stage weights of the previous stage's derivative, final weights
_RK4_A = (0.5, 0.5, 1.0)
_RK4_B = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)


class SharedContactRK4:
    """The step of one compiled point-maze model (built once per env; jit/vmap-able call)."""

    def __init__(
        self,
        mj_model: mujoco.MjModel,
        mjx_model,
        body: int,
        newton_iterations: int = 4,
        collide_every_stage: bool = False,
    ):
        """``collide_every_stage``: find the contacts again at every stage, as MuJoCo's own RK4
        (the exact step, for checking the rows and the solver; four times the collision cost)."""
        m = mj_model
        if m.nv != 3 or m.opt.cone != mujoco.mjtCone.mjCONE_PYRAMIDAL:
            raise ValueError("SharedContactRK4: a 3-DOF point with pyramidal contacts only")
        self.m, self.mx, self.body = m, mjx_model, int(body)
        self.dt = float(m.opt.timestep)
        self.iterations = int(newton_iterations)
        self.collide_every_stage = bool(collide_every_stage)
        # body constants: mass, centre of mass (body frame, xy), inertia about it (z, world)
        self.mass = float(m.body_mass[body])
        self.com = np.asarray(m.body_ipos[body][:2], np.float64)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, m.body_iquat[body])
        rot = rot.reshape(3, 3)
        self.izz = float((rot @ np.diag(m.body_inertia[body]) @ rot.T)[2, 2])
        self.invweight = np.asarray(m.body_invweight0[:, 0], np.float32)
        self.geom_body = np.asarray(m.geom_bodyid, np.int32)
        self.impratio = float(m.opt.impratio)

    # ----- closed-form dynamics of the point --------------------------------------------------
    def mass_matrix(self, theta: jax.Array) -> jax.Array:
        """M [3, 3] at heading θ (slides x, y and the hinge at the body origin)."""
        c = self._com_world(theta)
        m = self.mass
        return jnp.array(
            [
                [m, 0.0, -m * c[1]],
                [0.0, m, m * c[0]],
                [-m * c[1], m * c[0], self.izz + m * (c[0] ** 2 + c[1] ** 2)],
            ]
        )

    def bias(self, theta: jax.Array, omega: jax.Array) -> jax.Array:
        """Velocity-product force [3] (MuJoCo's ``qfrc_bias``; gravity has no DOF here)."""
        c = self._com_world(theta)
        return -self.mass * omega**2 * jnp.stack([c[0], c[1], jnp.zeros(())])

    def _com_world(self, theta: jax.Array) -> jax.Array:
        cos, sin = jnp.cos(theta), jnp.sin(theta)
        cx, cy = self.com
        return jnp.stack([cos * cx - sin * cy, sin * cx + cos * cy])

    # ----- contacts and rows ------------------------------------------------------------------
    def contacts(self, data, qpos: jax.Array):
        """MJX's contacts at pose ``qpos`` [3]: (data after kinematics, Contact with [C] rows)."""
        d = smooth.kinematics(self.mx, data.replace(qpos=qpos))
        d = collision_driver.collision(self.mx, d)
        return d, d._impl.contact

    def rows(self, con, qpos: jax.Array):
        """Per contact [C]: edge Jacobians [C, 4, 3], normal Jacobian [C, 3], depth [C] (0 when
        inactive), invweight [C], solref [C, 2], solimp [C, 5]; agent body is geom 1 or 2."""
        body1 = jnp.asarray(self.geom_body)[con.geom[:, 0]]
        body2 = jnp.asarray(self.geom_body)[con.geom[:, 1]]
        sign = jnp.where(body2 == self.body, 1.0, 0.0) - jnp.where(body1 == self.body, 1.0, 0.0)
        rel = con.pos[:, :2] - qpos[:2]
        # translational Jacobian of the contact point on the body: columns x, y, θ
        jac = jnp.zeros((con.pos.shape[0], 3, 3))
        jac = jac.at[:, 0, 0].set(1.0).at[:, 1, 1].set(1.0)
        jac = jac.at[:, 0, 2].set(-rel[:, 1]).at[:, 1, 2].set(rel[:, 0])
        frame = con.frame.reshape(-1, 3, 3)
        diff = sign[:, None, None] * jnp.einsum("cij,cjk->cik", frame, jac)
        mu = con.friction[:, 0]
        active = (con.dist - con.includemargin) < 0
        fri = jnp.stack([mu, -mu, mu, -mu], axis=1)
        tang = jnp.stack([diff[:, 1], diff[:, 1], diff[:, 2], diff[:, 2]], axis=1)
        edges = (diff[:, 0][:, None, :] + tang * fri[:, :, None]) * active[:, None, None]
        iw = jnp.asarray(self.invweight)[body1] + jnp.asarray(self.invweight)[body2]
        iw = iw * (1.0 + mu * mu) * 2.0 * mu * mu / self.impratio
        depth = (con.dist - con.includemargin) * active
        normal = diff[:, 0] * active[:, None]
        return edges, normal, depth, iw, con.solref, con.solimp

    def _constraint(self, rows, dq, qvel):
        """Rows at a stage displaced by dq [3] from stage 0, velocity qvel [3]: J [R, 3], D [R],
        aref [R] (R = 4 per contact)."""
        edges, normal, depth, iw, solref, solimp = rows
        # the stage's depth: stage 0's moved along the normal (rows inactive at stage 0 are 0)
        pos = depth + _dot3(normal, dq)
        pos = jnp.where(depth < 0, pos, 0.0)
        k, b, imp = jax.vmap(lambda sr, si, p: constraint._kbi(self.mx, sr, si, p))(
            solref, solimp, pos
        )
        r = jnp.maximum(iw * (1.0 - imp) / imp, mujoco.mjMINVAL)
        jrow = edges.reshape(-1, 3)
        rep = lambda x: jnp.repeat(x, 4)  # noqa: E731 (one value per edge of a contact)
        aref = -rep(b) * _dot3(jrow, qvel) - rep(k * imp * pos)
        return jrow, 1.0 / rep(r), aref

    def _solve(self, jrow, dd, aref, mass, qacc_smooth):
        """MuJoCo's primal constraint problem by dense Newton steps from the smooth acceleration.

        A step is one reduction over the rows (the gradient's ``Jᵀ (w · (J a − aref))`` and the
        Hessian's ``Jᵀ diag(w) J``, its six distinct entries, summed together) and closed-form
        3 × 3 algebra; the sums over the three DOFs are written out, so the rest can fuse into
        that reduction instead of a reduction per sum (benchmarks/README.md, "profile_chunk.py")."""
        # each row's J_rᵀ J_r (upper triangle: xx, xy, xθ, yy, yθ, θθ), the same at every step
        j = (jrow[:, 0], jrow[:, 1], jrow[:, 2])
        outer = jnp.stack([j[0] * j[0], j[0] * j[1], j[0] * j[2],
                           j[1] * j[1], j[1] * j[2], j[2] * j[2]], axis=1)  # fmt: skip

        def newton(a, _):
            jar = _dot3(jrow, a) - aref
            w = jnp.where(jar < 0, dd, 0.0)
            sums = jnp.sum(jnp.concatenate([jrow * (w * jar)[:, None], outer * w[:, None]], 1), 0)
            grad = _dot3(mass, a - qacc_smooth) + sums[:3]
            h = sums[3:]
            hess = mass + jnp.stack(
                [jnp.stack([h[0], h[1], h[2]]), jnp.stack([h[1], h[3], h[4]]),
                 jnp.stack([h[2], h[4], h[5]])]
            )  # fmt: skip
            return a - _solve3(hess, grad), None

        return jax.lax.scan(newton, qacc_smooth, None, length=self.iterations, unroll=True)[0]

    def _qacc(self, rows, dq, qpos, qvel):
        mass = self.mass_matrix(qpos[2])
        qacc_smooth = _solve3(mass, -self.bias(qpos[2], qvel[2]))
        jrow, dd, aref = self._constraint(rows, dq, qvel)
        return self._solve(jrow, dd, aref, mass, qacc_smooth)

    # ----- the step ---------------------------------------------------------------------------
    def step(self, data, qpos: jax.Array, qvel: jax.Array):
        """One RK4 step from qpos [3], qvel [3]: (data at the stage-0 pose, qpos', qvel')."""
        d, con = self.contacts(data, qpos)
        rows = self.rows(con, qpos)
        dt = self.dt
        acc = self._qacc(rows, jnp.zeros(3), qpos, qvel)
        kv = qvel
        sum_v, sum_a = _RK4_B[0] * kv, _RK4_B[0] * acc
        for a_j, b_j in zip(_RK4_A, _RK4_B[1:], strict=True):
            dq = dt * a_j * kv
            kv = qvel + dt * a_j * acc
            if self.collide_every_stage:
                acc = self._qacc(self.rows(self.contacts(data, qpos + dq)[1], qpos + dq),
                                 jnp.zeros(3), qpos + dq, kv)  # fmt: skip
            else:
                acc = self._qacc(rows, dq, qpos + dq, kv)
            sum_v, sum_a = sum_v + b_j * kv, sum_a + b_j * acc
        return d, qpos + dt * sum_v, qvel + dt * sum_a


def _solve3(a: jax.Array, b: jax.Array) -> jax.Array:
    """x with a x = b for a symmetric positive definite a [3, 3] (Cramer's rule)."""
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    c11 = a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]
    c12 = a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]
    c22 = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
    c10 = a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]
    c20 = a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]
    c21 = a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    adj = jnp.stack(
        [jnp.stack([c00, c10, c20]), jnp.stack([c01, c11, c21]), jnp.stack([c02, c12, c22])]
    )
    return _dot3(adj, b) / det


def _dot3(x: jax.Array, v: jax.Array) -> jax.Array:
    """``x @ v`` for a vector ``v`` [3], the three products summed explicitly (element-wise
    ops fuse with their neighbours where a reduction or a dot would be a kernel of its own)."""
    return x[..., 0] * v[0] + x[..., 1] * v[1] + x[..., 2] * v[2]


def check_matches_model(mj_model: mujoco.MjModel, body: int) -> None:
    """Host check that the closed-form mass matrix and bias are the model's (MuJoCo C)."""
    phys = SharedContactRK4(mj_model, None, body)
    data = mujoco.MjData(mj_model)
    for theta, omega in ((0.3, 2.0), (-2.0, -5.0)):
        data.qpos[:] = [1.0, 0.5, theta]
        data.qvel[:] = [0.1, -0.2, omega]
        mujoco.mj_forward(mj_model, data)
        full = np.zeros((3, 3))
        mujoco.mj_fullM(mj_model, data, full)
        if not np.allclose(full, np.asarray(phys.mass_matrix(theta)), atol=1e-4):
            raise AssertionError("closed-form mass matrix differs from MuJoCo's")
        if not np.allclose(data.qfrc_bias, np.asarray(phys.bias(theta, omega)), atol=1e-4):
            raise AssertionError("closed-form bias force differs from MuJoCo's")


def broadphase_pairs(mj_model: mujoco.MjModel, body: int, spacing: float = 0.05) -> int:
    """An upper bound on the geom pairs of one agent geom whose bounding spheres can overlap.

    MJX's optional broad phase (the model's numeric ``max_geom_pairs``) keeps, per group of geom
    pairs (one per agent geom here), the ``max_geom_pairs`` pairs whose bounding spheres
    (``geom_rbound``, margins added) are nearest. A pair it drops has disjoint bounding spheres,
    so no contact and no constraint row, as long as no more than that many pairs can overlap at
    once. This bound holds anywhere in the static geoms' bounding rectangle, whatever the
    heading: for each agent geom, the static geoms whose centres lie within ``rbound + rbound_g
    + margins + reach_g`` of the body's position (``reach_g``: the geom centre's largest
    distance from the body's position over headings), counted at every point of a grid of the
    given spacing with half its diagonal added to the radius, and the largest count taken.
    The 3-D distance MJX compares is at least the 2-D one counted here.

    The point's slides keep the body inside that rectangle when the maze's border is walls
    (``envs.maze.parse_grid``). Returns the number of static geoms when no bound is smaller, and
    at least 1 (MJX sizes its contact arrays by it)."""
    m = mj_model
    data = mujoco.MjData(m)
    static = np.flatnonzero((m.geom_bodyid == 0) & (m.geom_type != mujoco.mjtGeom.mjGEOM_PLANE))
    agent = np.flatnonzero(m.geom_bodyid == body)
    if static.size == 0 or agent.size == 0:
        raise ValueError("broadphase_pairs: the model needs static geoms and agent geoms")
    reach = np.zeros(agent.size)
    for theta in np.linspace(-np.pi, np.pi, 73):
        data.qpos[:] = 0.0
        data.qpos[2] = theta
        mujoco.mj_kinematics(m, data)
        rel = data.geom_xpos[agent, :2] - data.xpos[body, :2]
        reach = np.maximum(reach, np.linalg.norm(rel, axis=1))
    centre = data.geom_xpos[static, :2]
    lo = (centre - m.geom_rbound[static, None]).min(0)
    hi = (centre + m.geom_rbound[static, None]).max(0)
    xs, ys = (np.arange(lo[i], hi[i] + spacing, spacing) for i in range(2))
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 1, 2)
    dist = np.linalg.norm(grid - centre[None], axis=-1)  # [points, static]
    slack = spacing / np.sqrt(2.0) + 1e-6
    bound = 0
    for g, r in zip(agent, reach, strict=True):
        radius = m.geom_rbound[static] + m.geom_margin[static] + m.geom_rbound[g] + m.geom_margin[g]
        count = (dist < radius[None] + r + slack).sum(1).max()
        bound = max(bound, int(count))
    return max(1, min(bound, int(static.size)))


__all__ = ["SharedContactRK4", "broadphase_pairs", "check_matches_model"]
