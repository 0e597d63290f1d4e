"""Checks on what a client asks for. Each failure says what is wrong and what is valid."""
from __future__ import annotations

import math


class InvalidRequest(ValueError):
    """A request the service cannot serve; ``str()`` is a message a person can act on."""


def fmt_speed(x: float) -> str:
    """A speed as a person reads it: 0.4, 2.0, nan, inf (six significant digits)."""
    s = f"{float(x):.6g}"
    return s + ".0" if s.lstrip("-").isdigit() else s


def _valid_range(min_speed: float, max_speed: float) -> str:
    return f"valid speeds are {fmt_speed(min_speed)} to {fmt_speed(max_speed)} m/s"


def check_speed(speed: float, min_speed: float, max_speed: float) -> float:
    """Return ``speed`` as a float if it lies in [min_speed, max_speed], else raise.

    Raises :class:`InvalidRequest` for a speed that is not a number, not finite, zero
    or negative, below ``min_speed`` or above ``max_speed``; the message names the
    problem and the valid range.
    """
    valid = _valid_range(min_speed, max_speed)
    try:
        v = float(speed)
    except (TypeError, ValueError):
        raise InvalidRequest(f"speed {speed!r} is not a number; {valid}") from None
    if not math.isfinite(v):
        raise InvalidRequest(f"speed {fmt_speed(v)} m/s is not a finite number; {valid}")
    if v <= 0.0:
        raise InvalidRequest(
            f"speed {fmt_speed(v)} m/s is not positive; {valid}")
    if v < min_speed:
        raise InvalidRequest(f"speed {fmt_speed(v)} m/s is below the minimum speed; {valid}")
    if v > max_speed:
        raise InvalidRequest(f"speed {fmt_speed(v)} m/s is above the maximum speed; {valid}")
    return v
