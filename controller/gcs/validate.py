"""Checks of the numbers a ground station sends, before anything uses them.

Every field of a command is checked here first: NaN, ±inf, a fraction where an integer
is meant, a value out of its range: :class:`FieldError` with a reason that names the field,
which the caller answers (COMMAND_ACK DENIED, a STATUSTEXT) and counts.
"""

from __future__ import annotations

import math

__all__ = ["FieldError", "finite", "integer", "one_of"]


class FieldError(ValueError):
    """A field of a received message cannot be used (the text says which and why)."""


def finite(v: float, name: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    """``v`` as a finite float within [lo, hi], or :class:`FieldError`."""
    x = float(v)
    if not math.isfinite(x):
        raise FieldError(f"{name} is {x}")
    if not lo <= x <= hi:
        raise FieldError(f"{name} {x:g} outside [{lo:g}, {hi:g}]")
    return x


def integer(v: float, name: str, lo: int, hi: int) -> int:
    """``v`` as an integer within [lo, hi] (a float holding an integer), or :class:`FieldError`."""
    x = finite(v, name)
    if x != math.floor(x):
        raise FieldError(f"{name} {x:g} is not an integer")
    if not lo <= x <= hi:
        raise FieldError(f"{name} {x:g} outside [{lo}, {hi}]")
    return int(x)


def one_of(v: float, name: str, allowed: tuple[float, ...]) -> float:
    """``v`` if it is exactly one of ``allowed``, or :class:`FieldError`."""
    x = float(v)
    if not math.isfinite(x) or x not in allowed:
        ok = ", ".join(f"{a:g}" for a in allowed)
        raise FieldError(f"{name} must be one of {ok}, got {x:g}")
    return x
