"""benchmarks/evolve_ops.py: MLP passes are counted from the compiled program's second-layer
matmuls, weighted by the loops they sit in (the full count runs in the benchmark itself)."""

from __future__ import annotations

import os
import sys

import flax.linen as nn
import jax
import jax.numpy as jnp
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from benchmarks import evolve_ops, train_ops  # noqa: E402


class _MLP(nn.Module):
    @nn.compact
    def __call__(self, x):
        return nn.Dense(1)(nn.relu(nn.Dense(8)(x)))


def test_network_passes_are_the_second_layers_matmuls_times_their_loops():
    mlp = _MLP()
    params = mlp.init(jax.random.PRNGKey(0), jnp.zeros((4, 3)))

    def f(x):
        def body(_, c):  # two passes of one network and one of another, 5 times
            a = mlp.apply(params, c)
            b = mlp.apply(params, c * 2.0)
            return c + a + b + mlp.apply(params, c + 1.0)

        return jax.lax.fori_loop(0, 5, body, x)

    text = jax.jit(f).lower(jnp.ones((4, 3))).compile().as_text()
    counter = train_ops.Counter(text)
    assert evolve_ops.network_passes(counter.detailed()) == 15


def test_a_population_of_one_is_refused():
    with pytest.raises(ValueError, match="population must be >= 2"):
        evolve_ops.EvolveOpsConfig(population=1).validate()
