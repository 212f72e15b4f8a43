"""The package's argument validators, in one place: each raises :class:`~myometrium.errors.ParameterError`.

Every check returns the value converted to the plain Python type it validated (``float`` or
``int``), so a caller can write ``x = finite_real("x", x, lo=0)``. Booleans are refused wherever a
number is expected (``True`` is an ``int`` to Python, but never a meaningful gain or count).
The ``allowed`` text of each error states the rule; callers that have always worded it their own
way pass ``allowed=`` (the CLI prints it as ``name must be <allowed>; got <value>``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import ParameterError

__all__ = ["finite", "finite_real", "in_range", "int_at_least", "integer", "is_real"]


def is_real(value: Any) -> bool:
    """Whether ``value`` is a real scalar (Python or NumPy int or float), not a bool."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def finite(name: str, value: Any) -> float:
    """A finite real number: refused with "a real number" if not a number, "finite" if inf/NaN."""
    if not is_real(value):
        raise ParameterError(name, "a real number", value)
    if not math.isfinite(float(value)):
        raise ParameterError(name, "finite", value)
    return float(value)


def in_range(
    name: str,
    value: Any,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    """A finite real in the interval [lo, hi] (ends open where asked; None: unbounded); the error
    names the interval, e.g. ``in (0, inf]``."""
    v = finite(name, value)
    bad = (lo is not None and (v < lo or (lo_open and v == lo))) or (
        hi is not None and (v > hi or (hi_open and v == hi))
    )
    if bad:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        raise ParameterError(name, f"in {left}{lo_s}, {hi_s}{right}", value)
    return v


def finite_real(
    name: str,
    value: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    strict: bool = False,
    allowed: str | None = None,
) -> float:
    """A finite real, at least ``lo`` (above it if ``strict``) and at most ``hi``.

    Every failure gives the same message, ``allowed`` (default: "a finite real", "a finite real
    >= lo" or "a finite real > lo").
    """
    if allowed is None:
        allowed = "a finite real" if lo is None else f"a finite real {'>' if strict else '>='} {lo:g}"
    if not is_real(value) or not math.isfinite(float(value)):
        raise ParameterError(name, allowed, value)
    v = float(value)
    if (lo is not None and (v < lo or (strict and v == lo))) or (hi is not None and v > hi):
        raise ParameterError(name, allowed, value)
    return v


def integer(name: str, value: Any, lo: int | None = None, hi: int | None = None) -> int:
    """An integer (not a bool) in [lo, hi]: refused with "an integer" or "an integer in [lo, hi]"."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ParameterError(name, "an integer", value)
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        lo_s = "-inf" if lo is None else str(lo)
        hi_s = "inf" if hi is None else str(hi)
        raise ParameterError(name, f"an integer in [{lo_s}, {hi_s}]", value)
    return int(value)


def int_at_least(name: str, value: Any, lo: int = 1, *, allowed: str | None = None) -> int:
    """An integer (not a bool) >= ``lo``; every failure reads "an integer >= lo" (or ``allowed``)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ParameterError(name, allowed or f"an integer >= {lo}", value)
    return int(value)
