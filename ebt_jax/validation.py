"""Fail-fast checks of config values: one error type naming the field, the value and what is allowed.

Every config's ``validate()`` raises :class:`ConfigError` through these helpers, before anything is
compiled; the ``ebt-jax`` command line prints its message as one line and exits with status 2.
This module imports nothing of the package, so every layer may use it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from numbers import Integral, Real


class ConfigError(ValueError):
    """A config or argument value that cannot run: the message names the field, the value and
    what is allowed."""


def _is_int(value) -> bool:
    return isinstance(value, Integral) and not isinstance(value, bool)


def _is_real(value) -> bool:
    return isinstance(value, Real) and not isinstance(value, bool)


def fail(field: str, value, allowed: str) -> None:
    """Raise ``ConfigError("<field>=<value>: must be <allowed>")``."""
    raise ConfigError(f"{field}={value!r}: must be {allowed}")


def check_int(field: str, value, low: int | None = None, high: int | None = None) -> None:
    """``value`` is an integer (not a bool) in ``[low, high]`` (either bound optional)."""
    allowed = "an integer" + _bounds(low, high, "[", "]")
    if not _is_int(value):
        fail(field, value, allowed)
    if (low is not None and value < low) or (high is not None and value > high):
        fail(field, value, allowed)


def check_real(
    field: str,
    value,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> None:
    """``value`` is a finite real number (not a bool) between ``low`` and ``high`` (each bound
    optional, closed unless ``low_open`` / ``high_open``)."""
    allowed = "a finite number" + _bounds(
        low, high, "(" if low_open else "[", ")" if high_open else "]"
    )
    if not _is_real(value) or not math.isfinite(value):
        fail(field, value, allowed)
    if low is not None and (value <= low if low_open else value < low):
        fail(field, value, allowed)
    if high is not None and (value >= high if high_open else value > high):
        fail(field, value, allowed)


def check_choice(field: str, value, choices: Iterable) -> None:
    """``value`` is one of ``choices``."""
    choices = tuple(choices)
    if value not in choices:
        fail(field, value, "one of " + ", ".join(repr(c) for c in choices))


def _bounds(low, high, left: str, right: str) -> str:
    if low is None and high is None:
        return ""
    if high is None:
        return (" > " if left == "(" else " >= ") + f"{low}"
    if low is None:
        return (" < " if right == ")" else " <= ") + f"{high}"
    return f" in {left}{low}, {high}{right}"
