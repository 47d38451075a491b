"""TD3, its networks and on-device replay buffers (knows no environment, tree or hierarchy).

Modules: ``networks`` (MLP, tanh-scaled Actor, TwinCritic), ``td3`` (functional TD3 learner),
``replay`` (circular buffers over any pytree item, HIRO ``Segment`` items).
"""

from ebt_jax.rl import networks, replay, td3
from ebt_jax.rl.replay import ReplayBuffer, Segment
from ebt_jax.rl.td3 import FlatTD3State, TD3Config, TD3State, Transition

__all__ = [
    "FlatTD3State",
    "ReplayBuffer",
    "Segment",
    "TD3Config",
    "TD3State",
    "Transition",
    "networks",
    "replay",
    "td3",
]
