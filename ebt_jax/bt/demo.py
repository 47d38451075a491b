"""Moved: the Fig. 3 demo lives in `ebt_jax.agents.ebt.demo` (the interpreter knows no paper).

Kept only so that `ebt-jax demo` (cli.py) and benchmarks/bt_tick.py keep working until they
import from the new place; delete this module then.
"""

from ebt_jax.agents.ebt.demo import *  # noqa: F403
from ebt_jax.agents.ebt.demo import __all__  # noqa: F401
