"""ebt-jax: Evolving Behavior Trees trained with HIGL, end to end in JAX.

Subpackages, one concern each (dependencies point one way):
  bt      behavior-tree interpreter (imports nothing else of the package)
  envs    batched MJX point maze (knows no tree, no learner)
  rl      TD3, networks, replay (knows no environment)
  hrl     HIGL pieces: landmarks, novelty, planner, adjacency, relabelling (builds on rl)
  agents  the paper's three agents, composed of the above
  train / evaluate / explain / cli drive agents
"""

__version__ = "0.1.0"
