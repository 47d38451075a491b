"""Explanations of an executed episode: `ebt_jax.agents.ebt.explain`, beside the executors it
explains (re-exported here for `ebt-jax explain` and existing imports)."""

from ebt_jax.agents.ebt.explain import Segment, explain, segments, summarize

__all__ = ["Segment", "explain", "segments", "summarize"]
