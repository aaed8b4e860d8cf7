"""A proportional valve's onboard electronics closing its own spool position loop.

Closed-loop proportional valves (on-board electronics with a spool position transducer,
the Festo MPYE or Bosch 4WRPE class) take a spool position set-point, not a drive
current: the electronics measure the spool and drive its force motor themselves. With
`spool_loop: true` a valve plant models that device instead of the open first-order
lag of eq. 11; the command keeps its name and range, and means the set-point
x_ref (the plant's docstring gives the map from volts).

Spool: a mass m_s driven by the force motor (flow forces, springs and friction are
compensated by the electronics and left out):

    m_s ẍ_v = F,   |F| <= F_max (the drive's current limit),
    |x_v| <= x_stop = (1 + overtravel) x_v_max (the mechanical stops)

Electronics: a PD position loop updated once per integration sub-step h (their own
rate 1/h, `plant.step_s`), the force held over the sub-step (ZOH), designed from the
spool's own data for the declared −3 dB bandwidth f_bw and damping ζ:

    x_ref = clip(set-point, −x_v_max, x_v_max)                        (set-point limit)
    F_k   = clip(m_s (ω_n² (x_ref − x_v,k) − 2 ζ ω_n ẋ_v,k), −F_max, F_max)
    ω_n   = 2π f_bw / √(1 − 2ζ² + √((1 − 2ζ²)² + 1))

so that, off the limits, x_v/x_ref = ω_n²/(s² + 2ζω_n s + ω_n²), whose −3 dB frequency
is f_bw (ζ = 1/√2: ω_n = 2π f_bw, Butterworth, 4.3 % overshoot). Large steps are
acceleration-limited at F_max/m_s. The set-point range is the valve's full opening
±x_v_max; the stops sit `spool_overtravel` beyond it, where the spool stops
inelastically; the ports are fully open from x_v_max on (the opening is clipped there).

The spool mechanics under the held force are integrated exactly
(x⁺ = x + h ẋ + h² F/(2 m_s), ẋ⁺ = ẋ + h F/m_s); the only discretisation is the
electronics' own sampling, which is the device's. The sampled loop keeps the declared
bandwidth within 4 % (it comes out slightly wider) while ω_n h <= MAX_WH = 0.1; the
default step honours that, and a longer `step_s` is refused (ConfigError naming
spool_bandwidth_hz, with the step it would need).
"""

from __future__ import annotations

import math

from grc_hil.emulation.plants.params import ParamSpec
from grc_hil.errors import ConfigError

P = ParamSpec

#: largest ω_n·h at which the sampled PD loop still has the declared bandwidth (±5 %)
MAX_WH = 0.1

SPOOL_PARAMS: tuple[ParamSpec, ...] = (
    P(
        "spool_loop",
        "-",
        "the valve's electronics close a spool position loop (the command is the spool set-point)",
        False,
        "bool",
    ),
    P("spool_bandwidth_hz", "Hz", "−3 dB bandwidth of the closed spool loop (spool_loop)", 100.0),
    P("spool_damping", "-", "damping ratio ζ the electronics are tuned for (spool_loop)", 0.7071, "frac"),
    P("spool_mass", "kg", "spool mass m_s with the force motor's armature (spool_loop)", 0.01),
    P("spool_force_max", "N", "largest force the drive gives the spool, F_max (spool_loop)", 5.0),
    P(
        "spool_overtravel",
        "-",
        "travel from full opening to the mechanical stops, as a fraction of x_v_max (spool_loop)",
        0.1,
        "nonneg",
    ),
)


def natural_frequency(bandwidth_hz: float, zeta: float) -> float:
    """ω_n (rad/s) of the second-order loop whose −3 dB frequency is bandwidth_hz."""
    a = 1.0 - 2.0 * zeta * zeta
    return 2.0 * math.pi * bandwidth_hz / math.sqrt(a + math.sqrt(a * a + 1.0))


class SpoolLoop:
    """The electronics' constants: kp = ω_n², kd = 2ζω_n, a_max = F_max/m_s; the stops."""

    def __init__(self, p: dict, source: str):
        self.wn = natural_frequency(p["spool_bandwidth_hz"], p["spool_damping"])
        self.kp = self.wn * self.wn
        self.kd = 2.0 * p["spool_damping"] * self.wn
        self.a_max = p["spool_force_max"] / p["spool_mass"]
        self.x_stop = (1.0 + p["spool_overtravel"]) * p["x_v_max"]
        self.bandwidth_hz = p["spool_bandwidth_hz"]
        self.source = source

    def advance(self, xv: float, vv: float, x_ref: float, h: float) -> tuple[float, float]:
        """One update of the electronics and the spool's motion over h, the force held
        (ZOH), then the stops: (x_v, ẋ_v) after it. x_ref is the clipped set-point."""
        am = self.a_max
        a = self.kp * (x_ref - xv) - self.kd * vv
        if a > am:
            a = am
        elif a < -am:
            a = -am
        xv += h * vv + 0.5 * h * h * a
        vv += h * a
        xst = self.x_stop
        if xv > xst:
            xv = xst
            if vv > 0.0:
                vv = 0.0
        elif xv < -xst:
            xv = -xst
            if vv < 0.0:
                vv = 0.0
        return xv, vv

    def longest_step(self) -> float:
        """The longest update interval that keeps the declared bandwidth (ω_n·h <= MAX_WH)."""
        return MAX_WH / self.wn

    def check_rate(self, h: float) -> None:
        """Refuse an update interval too long for the declared bandwidth."""
        if self.wn * h > MAX_WH:
            raise ConfigError(
                self.source,
                "plant.params.spool_bandwidth_hz",
                f"{self.bandwidth_hz:g} Hz needs the electronics' update (plant.step_s,"
                f" {h:g} s) at most {MAX_WH / self.wn:.3g} s (ω_n·h <= {MAX_WH:g});"
                " lower the bandwidth or the step",
            )
