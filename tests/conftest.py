"""Shared test setup: CPU, float32, and a fixed hypothesis profile."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
from hypothesis import settings  # noqa: E402

jax.config.update("jax_enable_x64", False)

settings.register_profile("ci", deadline=None, print_blob=True)
settings.load_profile("ci")
