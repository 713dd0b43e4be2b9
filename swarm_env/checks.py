"""Argument checks shared by every layer (a ValueError that names the argument and its range),
and the registration rule of the registries."""

from __future__ import annotations

import math
import numbers
from typing import Any

SHOWN_BITS = 100
"""An integer of more bits (about 30 digits) is named by its size in an error message, not
written out: Python refuses to turn one of over 4300 digits into text at all (a ValueError of
its own inside the message), and no option takes one."""


def shown(value: Any) -> str:
    """``repr(value)`` for an error message, but a huge integer as "an integer of N digits"."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        bits = int(value).bit_length()
        if bits > SHOWN_BITS:
            return f"an integer of about {int(bits * math.log10(2)) + 1} digits"
    return repr(value)


def _as_float(value: Any) -> float | None:
    """``float(value)`` of a real number (not a bool), or None (an integer beyond a float's
    range, 10**400, converts to none)."""
    if not isinstance(value, numbers.Real) or isinstance(value, bool):
        return None
    try:
        return float(value)
    except OverflowError:
        return None


def integer(name: str, value: Any, low: int, high: int | None = None) -> int:
    """``value`` as an int if it is an integer (not a bool) in ``[low, high]``."""
    ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if not ok or value < low or (high is not None and value > high):
        accepted = f"an integer >= {low}" if high is None else f"an integer in [{low}, {high}]"
        raise ValueError(f"{name} must be {accepted}, got {shown(value)}")
    return int(value)


def open_fraction(name: str, value: Any) -> float:
    """``value`` as a float if it is a real number in the open interval (0, 1)."""
    number = _as_float(value)
    if number is None or not 0.0 < number < 1.0:
        raise ValueError(f"{name} must be a number in (0, 1) (units of V), got {shown(value)}")
    return number


def nonnegative(name: str, value: Any) -> float:
    """``value`` as a float if it is a finite real number >= 0 (not a bool)."""
    number = _as_float(value)
    if number is None or not math.isfinite(number) or number < 0.0:
        raise ValueError(f"{name} must be a finite number >= 0, got {shown(value)}")
    return number


def bounded(name: str, value: Any, high: float, why: str, units: str = "") -> float:
    """``value`` as a float if it is a finite real number in ``[0, high]`` (not a bool); the
    ValueError above ``high`` says what the bound is and ``why`` it is there."""
    number = nonnegative(name, value)
    if number > high:
        raise ValueError(f"{name} must be at most {high:g}{units}, got {shown(value)}: {why}")
    return number


def register(registry: dict, name: str, entry: Any, kind: str) -> Any:
    """Add ``entry`` to ``registry`` under ``name``; ValueError if the name is taken. The one
    rule of every registry users extend (rewards, encodings, actions, topologies, policies)."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"a {kind} needs a non-empty string name, got {name!r}")
    if name in registry:
        raise ValueError(f"a {kind} named {name!r} is already registered")
    registry[name] = entry
    return entry
