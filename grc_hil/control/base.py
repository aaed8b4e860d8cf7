"""Controller interface: pure math, no I/O, no clocks.

A controller is built from a `ControlSpec` (the model-free part of a profile: states,
limits, gains, rate) and nothing else. Each `update` takes the measured state vector x
(controller units, see the profile's `states`) and the reference sample
(x_d, dx_d/dt, d²x_d/dt²) and returns the real inputs, each confined to its limits.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from grc_hil.control.spec import ControlSpec


class Controller(ABC):
    name: str = ""

    def __init__(self, spec: ControlSpec, tuning: dict | None = None):
        self.spec = spec
        self.dt = 1.0 / spec.rate_hz

    @abstractmethod
    def update(self, x: Sequence[float], ref: tuple[float, float, float]) -> list[float]:
        """One control step: states x[0..n-1], reference (x_d, ẋ_d, ẍ_d) → real inputs
        (one per `spec.commands`, in that order), each within its [u_min, u_max]."""

    @abstractmethod
    def reset(self) -> None:
        """Forget all internal state (integrators, adaptive gains, filters)."""

    #: the law's integral layers (README "Readings of the paper"), each (name, u_min, u_max),
    #: in the order of `snapshot()`'s fifth item; none (and a four-item snapshot) by default
    integral_layers: tuple[tuple[str, float, float], ...] = ()

    def diagnostics(self) -> dict:
        """Internal signals for telemetry (e.g. z, chi_hat, u before clipping)."""
        return {}

    def snapshot(self) -> tuple:
        """The internals as immutable tuples, in the order of SNAPSHOT (z, chi_hat, u,
        u_sat; empty where the law has none): what the loop's record of a cycle keeps.
        A law with `layers` appends a fifth item, (z_I, chi_hat_I, u_I, Sat(u_I)), each a
        tuple in the order of `integral_layers`.
        Cheap, since it runs in the cycle; this default goes through `diagnostics()`."""
        d = self.diagnostics()
        return tuple(_tuple(d.get(k)) for k in SNAPSHOT)


#: the order of Controller.snapshot()
SNAPSHOT = ("z", "chi_hat", "u", "u_sat")


def _tuple(v) -> tuple:
    if v is None:
        return ()
    if isinstance(v, (int, float)):
        return (float(v),)
    return tuple(v)
