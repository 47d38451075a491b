"""Shared test setup: CPU, float32, and a fixed hypothesis profile."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# tests compile fresh: no persistent compilation cache from the CLI (ebt_jax.cli)
os.environ["EBT_JAX_CACHE_DIR"] = "off"

import jax  # noqa: E402
from hypothesis import settings  # noqa: E402

jax.config.update("jax_enable_x64", False)

settings.register_profile("ci", deadline=None, print_blob=True)
settings.load_profile("ci")
