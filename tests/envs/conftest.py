"""Shared, compile-once fixtures for the env tests (MJX compiles slowly on CPU).

``kin_*`` / ``mjx_*`` are the ``walls="contact"`` envs (body slides along walls);
``kin_higl_*`` / ``mjx_higl_*`` the default ``walls="higl"`` envs (HIGL's teleport + revert).
"""

import jax
import pytest
from _env_helpers import make_rollout

from ebt_jax.envs import PointMaze

_PREFIX = {
    ("kinematic", "contact"): "kin",
    ("mjx", "contact"): "mjx",
    ("kinematic", "higl"): "kin_higl",
    ("mjx", "higl"): "mjx_higl",
}


@pytest.fixture(scope="session")
def kin_env():
    return PointMaze(backend="kinematic", walls="contact", sensors=True)


@pytest.fixture(scope="session")
def mjx_env():
    return PointMaze(backend="mjx", walls="contact", sensors=True)


@pytest.fixture(scope="session")
def kin_higl_env():
    return PointMaze(backend="kinematic", walls="higl", sensors=True)


@pytest.fixture(scope="session")
def mjx_higl_env():
    # a pure-MJX variant: MuJoCo C steps the same MJCF the same way (the cross-checks)
    return PointMaze(backend="mjx", walls="higl", sensors=True, physics="merged")


@pytest.fixture(scope="session")
def kin_rollout(kin_env):
    return make_rollout(kin_env)


@pytest.fixture(scope="session")
def kin_step(kin_env):
    return jax.jit(kin_env.step)


@pytest.fixture(scope="session")
def kin_reset_to(kin_env):
    return jax.jit(kin_env.reset_to)


@pytest.fixture(scope="session")
def mjx_rollout(mjx_env):
    return make_rollout(mjx_env)


@pytest.fixture(scope="session")
def mjx_step(mjx_env):
    return jax.jit(mjx_env.step)


@pytest.fixture(scope="session")
def mjx_reset_to(mjx_env):
    return jax.jit(mjx_env.reset_to)


@pytest.fixture(scope="session")
def kin_higl_rollout(kin_higl_env):
    return make_rollout(kin_higl_env)


@pytest.fixture(scope="session")
def kin_higl_step(kin_higl_env):
    return jax.jit(kin_higl_env.step)


@pytest.fixture(scope="session")
def kin_higl_reset_to(kin_higl_env):
    return jax.jit(kin_higl_env.reset_to)


@pytest.fixture(scope="session")
def mjx_higl_rollout(mjx_higl_env):
    return make_rollout(mjx_higl_env)


@pytest.fixture(scope="session")
def mjx_higl_step(mjx_higl_env):
    return jax.jit(mjx_higl_env.step)


@pytest.fixture(scope="session")
def mjx_higl_reset_to(mjx_higl_env):
    return jax.jit(mjx_higl_env.reset_to)


@pytest.fixture(
    scope="session",
    params=list(_PREFIX),
    ids=[f"{b}-{w}" for b, w in _PREFIX],
)
def backend_env(request):
    """(env, jit(step), jit(reset_to)) for each backend × wall model; compiled once per session."""
    pre = _PREFIX[request.param]
    return tuple(request.getfixturevalue(f"{pre}_{n}") for n in ("env", "step", "reset_to"))
