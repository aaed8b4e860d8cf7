"""Sat, eq. 19: the constraining function Sat(u) = s1·u + s2.

The case conditions printed in the paper are garbled; what they evaluate to is a hard
clip: u inside [u_min, u_max], u_max above it, u_min below it, with s1 = 1/(|u|+1)
outside the limits and s2 making up the rest.
"""

from __future__ import annotations


def sat(u: float, u_min: float, u_max: float) -> float:
    """Sat(u), eq. 19, as the clip it evaluates to."""
    if u > u_max:
        return u_max
    if u < u_min:
        return u_min
    return u


def sat_coefficients(u: float, u_min: float, u_max: float) -> tuple[float, float]:
    """(s1, s2) of eq. 19 such that s1·u + s2 == sat(u). For analysis, not the hot path."""
    if u_min <= u <= u_max:
        return 1.0, 0.0
    s1 = 1.0 / (abs(u) + 1.0)
    bound = u_max if u > u_max else u_min
    return s1, bound - s1 * u
