"""Genetic operators over pre-order tree encodings, in pure JAX (jit/vmap-able, on device).

A genome is one tree over a fixed leaf table and node budget N, as `bt.assemble` reads it:
int32 arrays kind, param, leaf, arity [N] in pre-order, NOP-padded. A population is the same
arrays [P, N]. Every operator returns valid genomes by construction (never a repair after the
fact): random trees grow a prefix code that is closed before the budget runs out; crossover and
subtree mutation splice a subtree into a parent only when the child fits the budget (else the
child is the parent unchanged); point mutation swaps a node for a primitive of the same arity
class. `bt.check_structure` accepts every genome they make (tested).

The alphabet: the leaves of the table, and `Primitives`, a table of (kind, param) non-leaf
primitives (composites take 2..max_children children, decorators one).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from ebt_jax import bt
from ebt_jax.bt.compiler import COMPOSITE_KINDS, DECORATOR_KINDS, Kind

K = bt.Kind


@struct.dataclass
class Genome:
    """Pre-order encoding(s) of trees: kind, param, leaf, arity int32 [..., N] (see module doc)."""

    kind: jax.Array
    param: jax.Array
    leaf: jax.Array
    arity: jax.Array

    def fields(self) -> dict[str, jax.Array]:
        return dict(kind=self.kind, param=self.param, leaf=self.leaf, arity=self.arity)


# Default non-leaf primitives: every bt composite and decorator, counted ones with a few counts.
DEFAULT_PRIMITIVES: tuple[tuple[str, int], ...] = (
    ("SEQUENCE", 0),
    ("SEQUENCE", 1),
    ("SELECTOR", 0),
    ("SELECTOR", 1),
    ("PARALLEL", 0),  # SuccessOnOne
    ("PARALLEL", 2),  # SuccessOnAll(synchronise=True)
    ("INVERTER", 0),
    ("SUCCESS_IS_RUNNING", 0),
    ("SUCCESS_IS_FAILURE", 0),
    ("FAILURE_IS_SUCCESS", 0),
    ("FAILURE_IS_RUNNING", 0),
    ("RUNNING_IS_FAILURE", 0),
    ("RUNNING_IS_SUCCESS", 0),
    ("REPEAT", 2),
    ("RETRY", 2),
    ("REPEAT_UNTIL_N", 2),
    ("TIMEOUT", 10),
    ("ONESHOT", 1),
)


@dataclasses.dataclass(frozen=True)
class Alphabet:
    """What random trees and mutations draw from: a leaf table's kinds and non-leaf primitives.

    Static (hashable) numpy tables: leaf_kind [L] (CONDITION / ACTION of each table entry);
    prim_kind, prim_param [M]; max_children: a composite's most children.
    """

    leaf_kind: tuple[int, ...]
    prim_kind: tuple[int, ...]
    prim_param: tuple[int, ...]
    max_children: int = 4

    @classmethod
    def of(
        cls,
        leaves: bt.LeafTable,
        primitives: tuple[tuple[str, int], ...] = DEFAULT_PRIMITIVES,
        max_children: int = 4,
    ) -> Alphabet:
        """The alphabet of a leaf table; primitives by Kind name and parameter (validated)."""
        if max_children < 2:
            raise ValueError(f"max_children must be >= 2, got {max_children}")
        if not primitives:
            raise ValueError("primitives: need at least one composite")
        kinds, params = [], []
        for name, param in primitives:
            if name not in K.__members__:
                raise ValueError(f"primitives: unknown kind {name!r}; one of {list(K.__members__)}")
            kind = K[name]
            if kind not in COMPOSITE_KINDS and kind not in DECORATOR_KINDS:
                raise ValueError(f"primitives: {name} is not a composite or decorator")
            # the parameter is checked as a node of that kind would be
            bt.check_structure(
                [kind, K.CONDITION],
                [param, 0],
                [-1, 0],
                [1, 0],
                bt.LeafTable([bt.Condition("c", lambda b: b)]),
            )
            kinds.append(int(kind))
            params.append(int(param))
        if not any(k in COMPOSITE_KINDS for k in kinds):
            raise ValueError("primitives: need at least one composite (Sequence/Fallback/Parallel)")
        leaf_kind = tuple(
            int(K.CONDITION if isinstance(x, bt.Condition) else K.ACTION) for x in leaves.leaves
        )
        return cls(leaf_kind, tuple(kinds), tuple(params), max_children)

    def arrays(self) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
        kinds = np.asarray(self.prim_kind, np.int32)
        composite = np.isin(kinds, [int(k) for k in COMPOSITE_KINDS])
        return (
            jnp.asarray(self.leaf_kind, jnp.int32),
            jnp.asarray(kinds),
            jnp.asarray(self.prim_param, jnp.int32),
            jnp.asarray(composite),
        )


def random_tree(key: jax.Array, alphabet: Alphabet, size: int, p_inner: float) -> Genome:
    """One random tree of at most `size` nodes ("grow" in pre-order).

    At each position with open child slots: a non-leaf with probability p_inner (decaying with
    the position, so trees stay small) where the budget still closes every slot, else a leaf;
    every tree has at least one non-leaf when the budget allows (a lone leaf is no structure).
    """
    leaf_kind, prim_kind, prim_param, _ = alphabet.arrays()
    comp_np = np.flatnonzero(composite_np(alphabet))
    n_comp = int(comp_np.size)
    comp_idx = jnp.asarray(comp_np, jnp.int32)
    dec_idx_np = np.flatnonzero(~composite_np(alphabet))
    dec_idx = jnp.asarray(dec_idx_np if dec_idx_np.size else np.zeros(1, np.int64), jnp.int32)
    has_dec = dec_idx_np.size > 0
    num_leaves = len(alphabet.leaf_kind)

    def body(k, carry):
        g, open_slots, key = carry
        key, k_inner, k_dec, k_prim, k_arity, k_leaf = jax.random.split(key, 6)
        room = size - k - open_slots  # nodes beyond one per open slot
        p = p_inner * (1.0 - k / size)
        inner = (jax.random.uniform(k_inner) < p) | ((k == 0) & (room >= 1))
        inner = inner & (open_slots > 0) & (room >= 1)
        use_dec = (room < 2) | (jax.random.uniform(k_dec) < 0.3) if has_dec else False
        use_dec = jnp.asarray(use_dec) & has_dec
        inner = inner & (use_dec | (room >= 2))
        c = comp_idx[jax.random.randint(k_prim, (), 0, n_comp)]
        d = dec_idx[jax.random.randint(k_prim, (), 0, dec_idx.shape[0])]
        prim = jnp.where(use_dec, d, c)
        hi = jnp.minimum(alphabet.max_children, room) + 1
        arity = jnp.where(use_dec, 1, jax.random.randint(k_arity, (), 2, jnp.maximum(hi, 3)))
        j = jax.random.randint(k_leaf, (), 0, num_leaves)
        real = open_slots > 0
        kind = jnp.where(inner, prim_kind[prim], jnp.where(real, leaf_kind[j], K.NOP))
        g = Genome(
            kind=g.kind.at[k].set(kind),
            param=g.param.at[k].set(jnp.where(inner, prim_param[prim], 0)),
            leaf=g.leaf.at[k].set(jnp.where(real & ~inner, j, -1)),
            arity=g.arity.at[k].set(jnp.where(inner, arity, 0)),
        )
        open_slots = jnp.where(real, open_slots - 1 + jnp.where(inner, arity, 0), 0)
        return g, open_slots, key

    empty = empty_genome(size)
    g, _, _ = jax.lax.fori_loop(0, size, body, (empty, jnp.int32(1), key))
    return g


def composite_np(alphabet: Alphabet) -> np.ndarray:
    """bool [M]: which primitives are composites."""
    return np.isin(np.asarray(alphabet.prim_kind), [int(k) for k in COMPOSITE_KINDS])


def empty_genome(size: int) -> Genome:
    """An all-NOP genome of budget `size` (not a tree: a buffer to fill)."""
    z = jnp.zeros(size, jnp.int32)
    return Genome(kind=z, param=z, leaf=jnp.full(size, -1, jnp.int32), arity=z)


def num_nodes(g: Genome) -> jax.Array:
    """Real (non-NOP) nodes of a genome, int32 [...]."""
    return jnp.sum(g.kind != K.NOP, axis=-1).astype(jnp.int32)


def depth(g: Genome) -> jax.Array:
    """Nodes on the longest root-to-leaf path of one genome (as `bt.complexity`), int32 []."""
    arrays = bt.structure_arrays(g.kind, g.param, g.leaf, g.arity)
    parent = arrays["parent"]
    size = g.kind.shape[-1]

    def body(i, d):
        return d.at[i].set(jnp.where(parent[i] < 0, 1, d[jnp.maximum(parent[i], 0)] + 1))

    d = jax.lax.fori_loop(0, size, body, jnp.zeros(size, jnp.int32))
    return jnp.max(jnp.where(g.kind != K.NOP, d, 0))


def subtree_end(g: Genome) -> jax.Array:
    """int32 [N]: the subtree of node i is [i, end[i])."""
    return bt.structure_arrays(g.kind, g.param, g.leaf, g.arity)["end"]


def splice(a: Genome, i: jax.Array, b: Genome, j: jax.Array) -> tuple[Genome, jax.Array]:
    """`a` with its subtree at i replaced by `b`'s subtree at j, and whether it fits the budget
    (when it does not, `a` itself is returned)."""
    size = a.kind.shape[-1]
    end_a, end_b = subtree_end(a)[i], subtree_end(b)[j]
    len_b = end_b - j
    count = num_nodes(a) - (end_a - i) + len_b
    fits = count <= size
    k = jnp.arange(size)
    src_b = j + k - i
    src_a = jnp.where(k < i, k, end_a + (k - i - len_b))
    from_b = (k >= i) & (k < i + len_b)
    real = k < count

    def pick(x, y, fill):
        out = jnp.where(from_b, y[jnp.clip(src_b, 0, size - 1)], x[jnp.clip(src_a, 0, size - 1)])
        return jnp.where(real, out, fill)

    child = Genome(
        kind=pick(a.kind, b.kind, K.NOP),
        param=pick(a.param, b.param, 0),
        leaf=pick(a.leaf, b.leaf, -1),
        arity=pick(a.arity, b.arity, 0),
    )
    return jax.tree.map(lambda c, x: jnp.where(fits, c, x), child, a), fits


def _random_node(key: jax.Array, g: Genome) -> jax.Array:
    return jax.random.randint(key, (), 0, jnp.maximum(num_nodes(g), 1))


def crossover(key: jax.Array, a: Genome, b: Genome, tries: int = 4) -> Genome:
    """Subtree crossover: a random subtree of `a` replaced by a random subtree of `b`; the
    first of `tries` random pairs whose child fits the budget (none: `a` unchanged)."""
    keys = jax.random.split(key, 2 * tries).reshape(tries, 2, -1)

    def attempt(carry, ks):
        done, child = carry
        new, fits = splice(a, _random_node(ks[0], a), b, _random_node(ks[1], b))
        take = fits & ~done
        child = jax.tree.map(lambda n, o: jnp.where(take, n, o), new, child)
        return (done | fits, child), None

    (_, child), _ = jax.lax.scan(attempt, (jnp.bool_(False), a), keys)
    return child


def subtree_mutation(
    key: jax.Array, g: Genome, alphabet: Alphabet, subtree_size: int, p_inner: float
) -> Genome:
    """A random subtree of `g` replaced by a fresh random tree of at most `subtree_size` nodes."""
    k_tree, k_cross = jax.random.split(key)
    size = g.kind.shape[-1]
    fresh = random_tree(k_tree, alphabet, min(subtree_size, size), p_inner)
    pad = size - fresh.kind.shape[-1]
    if pad:
        fill = empty_genome(size)
        fresh = jax.tree.map(lambda x, f: jnp.concatenate([x, f[x.shape[-1] :]]), fresh, fill)
    return crossover(k_cross, g, fresh)


def point_mutation(key: jax.Array, g: Genome, alphabet: Alphabet) -> Genome:
    """One random node swapped for another element of its arity class: a leaf for a random leaf,
    a decorator for a random decorator, a composite for a random composite (its children kept)."""
    leaf_kind, prim_kind, prim_param, _ = alphabet.arrays()
    comp = composite_np(alphabet)
    comp_idx = jnp.asarray(np.flatnonzero(comp), jnp.int32)
    dec_np = np.flatnonzero(~comp)
    k_node, k_pick = jax.random.split(key)
    i = _random_node(k_node, g)
    kind_i = g.kind[i]
    is_leaf = (kind_i == K.CONDITION) | (kind_i == K.ACTION)
    is_dec = g.arity[i] == 1
    if dec_np.size:
        dec_idx = jnp.asarray(dec_np, jnp.int32)
        d = dec_idx[jax.random.randint(k_pick, (), 0, dec_idx.shape[0])]
    # without decorators in the alphabet a one-child node becomes a one-child composite
    c = comp_idx[jax.random.randint(k_pick, (), 0, comp_idx.shape[0])]
    prim = jnp.where(is_dec, d, c) if dec_np.size else c
    j = jax.random.randint(k_pick, (), 0, leaf_kind.shape[0])
    return Genome(
        kind=g.kind.at[i].set(jnp.where(is_leaf, leaf_kind[j], prim_kind[prim])),
        param=g.param.at[i].set(jnp.where(is_leaf, 0, prim_param[prim])),
        leaf=g.leaf.at[i].set(jnp.where(is_leaf, j, -1)),
        arity=g.arity,
    )


def tournament(key: jax.Array, fitness: jax.Array, size: int) -> jax.Array:
    """Index of the fittest of `size` individuals drawn uniformly with replacement."""
    pick = jax.random.randint(key, (size,), 0, fitness.shape[0])
    return pick[jnp.argmax(fitness[pick])]


@dataclasses.dataclass(frozen=True)
class Breeding:
    """How one generation breeds the next (static; all rates in [0, 1])."""

    # individuals copied unchanged, the fittest first
    elites: int = 8
    # individuals per tournament
    tournament: int = 5
    # probability that a child is a crossover of two tournament winners (else a mutant of one)
    p_crossover: float = 0.5
    # probability that a mutant gets a new random subtree (else one point mutation)
    p_subtree: float = 0.6
    # most nodes of a subtree grown by subtree mutation
    subtree_size: int = 6
    # probability of a non-leaf at the root of a random tree (decays along the tree)
    p_inner: float = 0.5

    def __post_init__(self):
        for name in ("p_crossover", "p_subtree", "p_inner"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {v}")
        if self.elites < 0 or self.tournament < 1 or self.subtree_size < 1:
            raise ValueError(
                "elites must be >= 0, tournament >= 1 and subtree_size >= 1, got "
                f"{self.elites}, {self.tournament}, {self.subtree_size}"
            )


def initial_population(key: jax.Array, alphabet: Alphabet, size: int, num: int, p_inner: float):
    """`num` random trees of at most `size` nodes, Genome [num, size]."""
    keys = jax.random.split(key, num)
    return jax.vmap(lambda k: random_tree(k, alphabet, size, p_inner))(keys)


def next_generation(
    key: jax.Array, population: Genome, fitness: jax.Array, alphabet: Alphabet, breeding: Breeding
) -> Genome:
    """The next population: `elites` fittest unchanged, the rest bred from tournament winners
    (crossover, subtree or point mutation). Genome [P, N] -> Genome [P, N]."""
    num = population.kind.shape[0]
    elites = min(breeding.elites, num)
    order = jnp.argsort(-fitness, stable=True)
    keep = jax.tree.map(lambda x: x[order[:elites]], population)

    def child(k):
        k_a, k_b, k_op, k_sub, k_x, k_m, k_p = jax.random.split(k, 7)
        a = jax.tree.map(lambda x: x[tournament(k_a, fitness, breeding.tournament)], population)
        b = jax.tree.map(lambda x: x[tournament(k_b, fitness, breeding.tournament)], population)
        crossed = crossover(k_x, a, b)
        sub = subtree_mutation(k_m, a, alphabet, breeding.subtree_size, breeding.p_inner)
        point = point_mutation(k_p, a, alphabet)
        mutant = jax.tree.map(
            lambda s, p: jnp.where(jax.random.uniform(k_sub) < breeding.p_subtree, s, p),
            sub,
            point,
        )
        is_cross = jax.random.uniform(k_op) < breeding.p_crossover
        return jax.tree.map(lambda c, m: jnp.where(is_cross, c, m), crossed, mutant)

    children = jax.vmap(child)(jax.random.split(key, num - elites))
    return jax.tree.map(lambda e, c: jnp.concatenate([e, c]), keep, children)


def to_program(g: Genome, leaves: bt.LeafTable) -> bt.Program:
    """`bt.assemble` of a genome (traced: device; numpy: checked, with node names)."""
    return bt.assemble(g.kind, g.param, g.leaf, g.arity, leaves)


def from_program(program: bt.Program) -> Genome:
    """The genome of a compiled or assembled program (`bt.encoding`)."""
    return Genome(**{k: jnp.asarray(v) for k, v in bt.encoding(program).items()})


def host(g: Any) -> Genome:
    """A genome's arrays on the host (numpy), e.g. to `to_program` one with names."""
    return Genome(**{k: np.asarray(v) for k, v in g.fields().items()})


__all__ = [
    "Alphabet",
    "Breeding",
    "DEFAULT_PRIMITIVES",
    "Genome",
    "Kind",
    "crossover",
    "depth",
    "from_program",
    "host",
    "initial_population",
    "next_generation",
    "num_nodes",
    "point_mutation",
    "random_tree",
    "splice",
    "subtree_mutation",
    "to_program",
    "tournament",
]
