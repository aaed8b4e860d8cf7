"""SI units for plots and tables: a profile's states back in the units of their signals.

A profile scales each measured signal into controller units, x_j = scale_j · (signal −
offset_j) (grc_hil.control.spec), so that GRC's gains act on numbers of order one (`cm`,
`2 MPa`, `33.3 A`). An engineer reads a run in SI: the signal's value is
signal = x_j / scale_j + offset_j, and a tracking error e_j = x_j − x_jd is e_j / scale_j
in the signal's unit (the offset cancels). A signal reported in a unit that is not SI (bar,
mm, rpm, deg, …) is converted with the small table `TO_SI`; a unit the table does not know
is kept as it is, and `StateSI.known` says so.

`states_si(profile)` lists what each state needs for that (`sim` and `run` write it into the
MCAP run metadata as `<axis>.states_si`, which `grc-hil report` reads); `StateSI.value` and
`StateSI.error` convert.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from typing import Any

_DEG = math.pi / 180.0
_RPM = 2.0 * math.pi / 60.0

#: unit → (SI unit, factor): value in SI = factor · value in the unit
TO_SI: dict[str, tuple[str, float]] = {
    # SI already
    **{
        u: (u, 1.0)
        for u in ("m", "m/s", "m/s²", "Pa", "A", "V", "rad", "rad/s", "rad/s²", "N", "N·m", "s", "W")
    },
    "m/s^2": ("m/s²", 1.0),
    "rad/s^2": ("rad/s²", 1.0),
    "Nm": ("N·m", 1.0),
    # lengths and their rates
    "km": ("m", 1e3),
    "dm": ("m", 1e-1),
    "cm": ("m", 1e-2),
    "mm": ("m", 1e-3),
    "µm": ("m", 1e-6),
    "um": ("m", 1e-6),
    "dm/s": ("m/s", 1e-1),
    "cm/s": ("m/s", 1e-2),
    "mm/s": ("m/s", 1e-3),
    "mm/s²": ("m/s²", 1e-3),
    "mm/s^2": ("m/s²", 1e-3),
    # pressure
    "bar": ("Pa", 1e5),
    "mbar": ("Pa", 1e2),
    "kPa": ("Pa", 1e3),
    "MPa": ("Pa", 1e6),
    "psi": ("Pa", 6894.757293168361),
    # angles and speeds
    "deg": ("rad", _DEG),
    "°": ("rad", _DEG),
    "rev": ("rad", 2.0 * math.pi),
    "deg/s": ("rad/s", _DEG),
    "°/s": ("rad/s", _DEG),
    "rpm": ("rad/s", _RPM),
    "1/min": ("rad/s", _RPM),
    # electrical, force, torque
    "mA": ("A", 1e-3),
    "kA": ("A", 1e3),
    "mV": ("V", 1e-3),
    "kV": ("V", 1e3),
    "kN": ("N", 1e3),
    "N·mm": ("N·m", 1e-3),
    "Nmm": ("N·m", 1e-3),
}


def to_si(unit: str) -> tuple[str, float, bool]:
    """(SI unit, factor, known) of `unit`; an unknown unit is itself with factor 1."""
    u = (unit or "").strip()
    hit = TO_SI.get(u)
    if hit is None:
        return u, 1.0, False
    return hit[0], hit[1], True


@dataclass(frozen=True)
class StateSI:
    """How state `name` (in controller units `unit`) maps back to its signal in SI."""

    name: str
    unit: str  # the controller unit of x_j (the profile's states.xj.unit)
    scale: float
    offset: float
    signal: str  # the signal(s) the state is built from: `position`, `p_a − p_b`, `q of i_a, i_b`
    signal_unit: str  # the unit the signal is reported in (the profile's signals.NAME.unit)
    si_unit: str  # the SI unit of the signal (signal_unit where unknown)
    si_factor: float  # SI per signal unit
    known: bool  # signal_unit is SI or in TO_SI; False: shown in signal_unit, unconverted

    def value(self, x):
        """x_j (controller units) → the signal in SI: si_factor · (x / scale + offset)."""
        return self.si_factor * (x / self.scale + self.offset)

    def error(self, e):
        """An error or difference of x_j → SI: si_factor · e / scale."""
        return self.si_factor * e / self.scale

    @property
    def converted(self) -> str | None:
        """How the signal's unit became SI, where it was not SI already (`bar → Pa (× 1e+05)`)."""
        if not self.known or self.si_unit == self.signal_unit:
            return None
        return f"{self.signal_unit} → {self.si_unit} (× {self.si_factor:g})"

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> StateSI:
        scale = float(d["scale"])
        if not (math.isfinite(scale) and scale != 0.0):
            raise ValueError(f"scale {scale!r}")
        return cls(
            name=str(d["name"]),
            unit=str(d.get("unit", "")),
            scale=scale,
            offset=float(d.get("offset", 0.0)),
            signal=str(d.get("signal", "")),
            signal_unit=str(d.get("signal_unit", "")),
            si_unit=str(d.get("si_unit", "")),
            si_factor=float(d.get("si_factor", 1.0)),
            known=bool(d.get("known", False)),
        )


def _signal(kind: str, sources: tuple[str, ...]) -> tuple[str, tuple[str, ...]]:
    """A short description of a state's signal and the sources whose unit it has."""
    if kind == "difference":
        return f"{sources[0]} − {sources[1]}", sources
    if kind.startswith("park_"):
        return f"{kind[-1]} of {sources[0]}, {sources[1]}", sources[:2]  # not the angle
    return sources[0], sources[:1]


def states_si(profile) -> list[StateSI]:
    """Per state of `profile` (a config.profile.Profile): its way back to SI."""
    out = []
    for s in profile.control.states:
        desc, sources = _signal(s.signal.kind, s.signal.sources)
        units = sorted({profile.signals[n].unit for n in sources})
        sig_unit = " / ".join(units)
        # sources in different units (a profile error check would catch): left unconverted
        si, factor, known = to_si(sig_unit) if len(units) == 1 else (sig_unit, 1.0, False)
        out.append(StateSI(s.name, s.unit, s.scale, s.offset, desc, sig_unit, si, factor, known))
    return out


def states_si_json(profile) -> str:
    return json.dumps([s.as_dict() for s in states_si(profile)], ensure_ascii=False)


def parse_states_si(raw: str | None) -> dict[str, StateSI]:
    """The `states_si` run metadata → {state name: StateSI}; {} for none or a bad record."""
    if not raw:
        return {}
    try:
        items = json.loads(raw)
        return {s.name: s for s in (StateSI.from_dict(d) for d in items)}
    except (ValueError, TypeError, KeyError):
        return {}
