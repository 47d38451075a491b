"""Shared, compile-once fixtures for the env tests (MJX compiles slowly on CPU)."""

import jax
import pytest
from _env_helpers import make_rollout

from ebt_jax.envs import PointMaze


@pytest.fixture(scope="session")
def kin_env():
    return PointMaze(backend="kinematic", sensors=True)


@pytest.fixture(scope="session")
def mjx_env():
    return PointMaze(backend="mjx", sensors=True)


@pytest.fixture(scope="session")
def kin_rollout(kin_env):
    return make_rollout(kin_env)


@pytest.fixture(scope="session")
def mjx_rollout(mjx_env):
    return make_rollout(mjx_env)


@pytest.fixture(scope="session")
def mjx_step(mjx_env):
    return jax.jit(mjx_env.step)


@pytest.fixture(scope="session")
def kin_step(kin_env):
    return jax.jit(kin_env.step)


@pytest.fixture(scope="session")
def mjx_reset_to(mjx_env):
    return jax.jit(mjx_env.reset_to)


@pytest.fixture(scope="session")
def kin_reset_to(kin_env):
    return jax.jit(kin_env.reset_to)


@pytest.fixture(scope="session", params=["kinematic", "mjx"])
def backend_env(request):
    """(env, jit(step), jit(reset_to)) for each backend; compiled once per session."""
    pre = "kin" if request.param == "kinematic" else "mjx"
    return tuple(request.getfixturevalue(f"{pre}_{n}") for n in ("env", "step", "reset_to"))
