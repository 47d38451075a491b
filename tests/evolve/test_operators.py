"""Genetic operators over tree encodings: every child is a valid tree, splices are exact."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ebt_jax import bt
from ebt_jax.agents.ebt import execute
from ebt_jax.evolve import operators as op
from ebt_jax.evolve import search

SIZE, NUM = 16, 64


@pytest.fixture(scope="module")
def table():
    return execute.structure_table()


@pytest.fixture(scope="module")
def alphabet(table):
    return op.Alphabet.of(table)


@pytest.fixture(scope="module")
def population(alphabet):
    return jax.jit(lambda k: op.initial_population(k, alphabet, SIZE, NUM, 0.5))(
        jax.random.PRNGKey(3)
    )


def _rows(g):
    h = op.host(g)
    return [op.Genome(**{k: v[i] for k, v in h.fields().items()}) for i in range(h.kind.shape[0])]


def _check_all(g, table):
    """Every genome passes bt.check_structure; returns their node counts."""
    return [bt.check_structure(*r.fields().values(), table) for r in _rows(g)]


def test_random_trees_are_valid_and_varied(population, table):
    counts = _check_all(population, table)
    assert max(counts) <= SIZE and min(counts) >= 2  # a structure, never a lone leaf
    assert len(set(counts)) >= 8
    kinds = set(np.asarray(population.kind).ravel().tolist()) - {0}
    assert len(kinds) >= 12  # leaves, composites and decorators all occur


def _host_splice(a, i, b, j):
    """Reference: list splice of pre-order encodings (None when over budget)."""
    end_a = int(np.asarray(op.subtree_end(a))[i])
    end_b = int(np.asarray(op.subtree_end(b))[j])
    na = int(op.num_nodes(a))
    cols = []
    for f in ("kind", "param", "leaf", "arity"):
        x, y = np.asarray(getattr(a, f)), np.asarray(getattr(b, f))
        cols.append(list(x[:i]) + list(y[j:end_b]) + list(x[end_a:na]))
    return None if len(cols[0]) > SIZE else cols


def test_splice_matches_a_list_splice(population, table):
    rows = _rows(population)
    rng = np.random.default_rng(0)
    splice = jax.jit(op.splice)
    fitted = 0
    for _ in range(40):
        a, b = (jax.tree.map(jnp.asarray, rows[k]) for k in rng.integers(NUM, size=2))
        i = int(rng.integers(int(op.num_nodes(a))))
        j = int(rng.integers(int(op.num_nodes(b))))
        child, fits = splice(a, i, b, j)
        ref = _host_splice(a, i, b, j)
        assert bool(fits) == (ref is not None)
        if ref is None:
            for x, y in zip(child.fields().values(), a.fields().values(), strict=True):
                np.testing.assert_array_equal(x, y)
            continue
        fitted += 1
        n = len(ref[0])
        for f, col in zip(("kind", "param", "leaf", "arity"), ref, strict=True):
            np.testing.assert_array_equal(np.asarray(getattr(child, f))[:n], col)
        assert (np.asarray(child.kind)[n:] == 0).all() and (np.asarray(child.leaf)[n:] == -1).all()
        bt.check_structure(*op.host(child).fields().values(), table)
    assert fitted >= 20


def test_breeding_keeps_elites_and_makes_valid_children(population, alphabet, table):
    fitness = jax.random.uniform(jax.random.PRNGKey(1), (NUM,))
    breeding = op.Breeding(elites=4)
    step = jax.jit(lambda k, p, f: op.next_generation(k, p, f, alphabet, breeding))
    pop = population
    for gen in range(4):
        nxt = step(jax.random.PRNGKey(gen), pop, fitness)
        best = np.argsort(-np.asarray(fitness), kind="stable")[:4]
        for f in ("kind", "param", "leaf", "arity"):
            np.testing.assert_array_equal(np.asarray(getattr(nxt, f))[:4], getattr(pop, f)[best])
        _check_all(nxt, table)
        pop = nxt
    changed = np.any(np.asarray(pop.kind) != np.asarray(population.kind), axis=1)
    assert changed.mean() > 0.5


def test_mutations_are_valid(population, alphabet, table):
    keys = jax.random.split(jax.random.PRNGKey(7), NUM)
    sub = jax.jit(jax.vmap(lambda k, g: op.subtree_mutation(k, g, alphabet, 6, 0.5)))
    point = jax.jit(jax.vmap(lambda k, g: op.point_mutation(k, g, alphabet)))
    for out in (sub(keys, population), point(keys, population)):
        _check_all(out, table)
    pointed = point(keys, population)
    diff = (np.asarray(pointed.kind) != np.asarray(population.kind)) | (
        np.asarray(pointed.leaf) != np.asarray(population.leaf)
    )
    assert diff.sum(axis=1).max() <= 1  # one node at most
    np.testing.assert_array_equal(pointed.arity, population.arity)  # the shape is kept


def test_device_programs_equal_host_assembly(population, table):
    on_device = jax.jit(lambda g: op.to_program(g, table))(population)
    depths = jax.jit(jax.vmap(op.depth))(population)
    for k, row in enumerate(_rows(population)):
        host = op.to_program(row, table)
        np.testing.assert_array_equal(on_device.step_branch[k], host.step_branch)
        np.testing.assert_array_equal(on_device.parent[k], host.parent)
        assert int(depths[k]) == bt.complexity(host)["depth"]


def test_fig3_genome_round_trips(table):
    g = search.fig3_genome(20)
    doc = search.genome_json(g)
    assert doc["nodes"] == 17 and doc["depth"] == 6  # root to NotReadyForSG?
    back = search.genome_from_json(doc, 20)
    for x, y in zip(back.fields().values(), g.fields().values(), strict=True):
        np.testing.assert_array_equal(x, y)
    program, fig3 = search.genome_program(g), execute.fig3_structure(20)
    for f in ("kind", "parent", "param", "leaf", "step_branch"):
        np.testing.assert_array_equal(getattr(program, f), getattr(fig3, f))
    # assembled programs name nodes by kind and leaf (numbered when repeated)
    assert program.node_names[:4] == ("Sequence", "Fallback", "LkGraph?", "CompLkGraph")


def test_bad_configs_and_alphabets_raise():
    with pytest.raises(ValueError, match="max_nodes must be >= 17"):
        search.EvolveConfig(max_nodes=10)
    with pytest.raises(ValueError, match="elites"):
        search.EvolveConfig(population=4, breeding=op.Breeding(elites=4))
    with pytest.raises(ValueError, match="p_crossover"):
        op.Breeding(p_crossover=1.5)
    table = execute.structure_table()
    with pytest.raises(ValueError, match="unknown kind 'SEQ'"):
        op.Alphabet.of(table, (("SEQ", 0),))
    with pytest.raises(ValueError, match="needs a parameter >= 1"):
        op.Alphabet.of(table, (("SEQUENCE", 0), ("REPEAT", 0)))
    with pytest.raises(ValueError, match="at least one composite"):
        op.Alphabet.of(table, (("INVERTER", 0),))
