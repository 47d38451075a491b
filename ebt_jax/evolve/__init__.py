"""Evolving execution-tree structures by genetic programming (`ebt-jax evolve`).

- `operators`: genomes (pre-order encodings kind/param/leaf/arity over a fixed leaf table and
  node budget, `bt.assemble`'s input) and the genetic operators on them, pure JAX: random
  trees, subtree crossover, subtree and point mutation, tournament selection, elitism. They
  run on device inside the generation's compiled call, so a generation is one call with no
  host round-trip; every child is a valid tree by construction.
- `search`: the search itself: fitness from batched episodes of every individual on the goals
  with a trained agent's learned leaves (`execute_tree` over a stacked population, which ticks
  under the mixed-shape `bt.tick_batch`), Fig. 3 under the same evaluation, progress, files,
  resume.

Why not kozax or evosax: kozax (GP in JAX) evolves symbolic expressions: fixed-arity math
operators over variables and constants, evaluated as functions of data, with its own tree
layout and fitness interface; a behaviour tree's n-ary composites with memory and halting
have no expression semantics, and its CC BY-NC-ND licence allows neither adapting it nor use in
an MIT project. evosax's strategies (CMA-ES, OpenES, SimpleGA, ...) search fixed-length real
vectors; a tree's shape is discrete and variable, and a Gaussian step on an encoding is not a
tree. Neither fits the tree encoding, so the operators are written here (one module).
"""
