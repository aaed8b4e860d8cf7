"""What the baseline controllers (PID, MFAC, BSMC) share: tuning validation and the
mapping of a ControlSpec onto single-loop structure.

A baseline sees exactly what GRC sees: the state vector x in profile units, the reference
sample (x_d, ẋ_d, ẍ_d) and the limits of every u_v. Its tuning is the profile's
`controllers.<name>` mapping, checked here key by key: an unknown key or a bad value
raises `TuningError`, a ConfigError that names `controllers.<name>.<key>`.

Structure (per kind, from the spec alone):
- the *error state* x_j (j = spec.error_state: x1 position or x2 velocity) and its
  reference r = x_d or ẋ_d (with ṙ = ẋ_d or ẍ_d);
- the *main input*: the first real input u_m whose state is chained (desired = a virtual
  control), e.g. u_q of a PMSM, the valve of an HDA;
- *auxiliary inputs*: real inputs whose state has a constant set-point (the PMSM's
  i_d → 0). Every baseline regulates those with the same discrete PI (`AuxPI`), with
  tuning keys `aux_k` and `aux_ti`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from grc_hil.errors import ConfigError


class TuningError(ConfigError, ValueError):
    """A bad `controllers.<name>` tuning value. `source` is the profile file when the
    caller knows it (see `with_source`), else "tuning"."""

    def __init__(self, controller: str, key: str, message: str, source: str = "tuning"):
        self.controller = controller
        self.key = key
        path = f"controllers.{controller}" + (f".{key}" if key else "")
        super().__init__(source, path, message)

    def with_source(self, source: str) -> TuningError:
        return TuningError(self.controller, self.key, self.message, source)


@dataclass(frozen=True)
class Param:
    """One tuning key: default, meaning (with unit), kind and admissible range."""

    default: object
    doc: str
    kind: str = "float"  # float | int | bool | floats (a number or a list of numbers)
    min: float | None = None  # inclusive
    max: float | None = None  # inclusive
    positive: bool = False  # > 0
    nullable: bool = False  # None (YAML null) allowed: "off" or "automatic"
    allow_inf: bool = False


def _check_number(ctrl, key, value, p: Param):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TuningError(ctrl, key, f"expected a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if math.isnan(value) or (math.isinf(value) and not p.allow_inf):
        raise TuningError(ctrl, key, f"must be finite, got {value!r}")
    if p.positive and not value > 0:
        raise TuningError(ctrl, key, f"must be > 0, got {value!r}")
    if p.min is not None and value < p.min:
        raise TuningError(ctrl, key, f"must be ≥ {p.min:g}, got {value!r}")
    if p.max is not None and value > p.max:
        raise TuningError(ctrl, key, f"must be ≤ {p.max:g}, got {value!r}")
    return value


def check_tuning(ctrl: str, params: dict[str, Param], tuning: dict | None) -> dict:
    """Validated tuning: defaults filled in, every key checked against `params`."""
    tuning = dict(tuning or {})
    out: dict[str, Any] = {}
    for key in tuning:
        if key not in params:
            raise TuningError(ctrl, str(key), f"unknown key; expected one of {sorted(params)}")
    for key, p in params.items():
        value = tuning.get(key, p.default)
        if value is None:
            if not p.nullable:
                raise TuningError(ctrl, key, "must not be null")
            out[key] = None
            continue
        if p.kind == "bool":
            if not isinstance(value, bool):
                raise TuningError(ctrl, key, f"expected true or false, got {value!r}")
            out[key] = value
        elif p.kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise TuningError(ctrl, key, f"expected an integer, got {value!r}")
            out[key] = int(_check_number(ctrl, key, value, p))
        elif p.kind == "floats":
            items = value if isinstance(value, (list, tuple)) else [value]
            if not items:
                raise TuningError(ctrl, key, "expected a number or a non-empty list of numbers")
            out[key] = [_check_number(ctrl, key, v, p) for v in items]
        else:
            out[key] = _check_number(ctrl, key, value, p)
    return out


def describe(params: dict[str, Param]) -> str:
    """The tuning keys as a YAML-commented block (for docs and `tune` output)."""
    return "\n".join(f"# {k}: default {p.default!r}. {p.doc}" for k, p in params.items())


AUX_PARAMS = {
    "aux_k": Param(
        1.0,
        "proportional gain of the PI on each constant-set-point state "
        "(PMSM i_d → 0), command unit per state unit",
        positive=True,
    ),
    "aux_ti": Param(
        0.01, "integral time of that PI, s (null: P only)", positive=True, nullable=True, allow_inf=True
    ),
}


class Structure:
    """The single-loop reading of a ControlSpec (see the module docstring)."""

    def __init__(self, spec):
        self.spec = spec
        self.j = spec.error_state
        real = list(spec.real_inputs)
        self.aux = [v for v in real if isinstance(spec.states[v].desired, float)]
        chained = [v for v in real if v not in self.aux]
        if not chained:
            raise ValueError(f"kind {spec.kind!r} has no chained real input to drive")
        self.main = chained[0]
        self.real = real
        self.lo = [c.u_min for c in spec.controls]
        self.hi = [c.u_max for c in spec.controls]

    def reference(self, ref) -> tuple[float, float]:
        """(r, ṙ) of the error state."""
        return ref[self.j], ref[self.j + 1]

    def assemble(self, main_u: float, aux_u: dict[int, float]) -> list[float]:
        return [main_u if v == self.main else aux_u[v] for v in self.real]


def clip(u: float, lo: float, hi: float) -> float:
    return hi if u > hi else lo if u < lo else u


class PIDCore:
    """Discrete PID of Åström & Hägglund (Advanced PID Control, 2006, §3.5 and ch. 13):

        P = K (b·r − y)
        D(k) = a_d D(k−1) − b_d [(y(k) − c·r(k)) − (y(k−1) − c·r(k−1))],
              a_d = T_d / (T_d + N h), b_d = K T_d N / (T_d + N h)   (backward difference)
        v = P + I + D,  u = Sat(v) (clip to [u_min, u_max])
        I(k+1) = I(k) + (K h / T_i)(r − y) + (h / T_t)(u − v)        (back-calculation)

    T_t defaults to √(T_i T_d), or T_i when T_d = 0. T_i = None or ∞: no integral action.
    """

    def __init__(self, K, Ti, Td, N, b, c, Tt, h, lo, hi, anti_windup=True):
        self.K, self.b, self.c, self.h, self.lo, self.hi = K, b, c, h, lo, hi
        self.bi = 0.0 if Ti is None or math.isinf(Ti) else K * h / Ti
        Td = Td or 0.0
        if Td > 0:
            self.ad = Td / (Td + N * h)
            self.bd = K * Td * N / (Td + N * h)
        else:
            self.ad = self.bd = 0.0
        if Tt is None:
            if self.bi == 0.0:
                Tt = math.inf
            else:
                Tt = math.sqrt(Ti * Td) if Td > 0 else Ti
        self.Tt = Tt
        self.ar = h / Tt if anti_windup and math.isfinite(Tt) else 0.0
        self.reset()

    def reset(self):
        self.I = 0.0
        self.D = 0.0
        self.prev = None  # y − c·r of the previous step (derivative on measurement)
        self.v = 0.0

    def step(self, r: float, y: float) -> float:
        P = self.K * (self.b * r - y)
        dm = y - self.c * r
        if self.prev is not None:
            self.D = self.ad * self.D - self.bd * (dm - self.prev)
        self.prev = dm
        v = P + self.I + self.D
        u = clip(v, self.lo, self.hi)
        self.I += self.bi * (r - y) + self.ar * (u - v)
        self.v = v
        return u


class AuxPI:
    """PI on each constant-set-point state (PMSM i_d → 0), one PIDCore per input."""

    def __init__(self, st: Structure, p: dict, h: float):
        self.targets = {}
        for v in st.aux:
            self.targets[v] = (
                float(st.spec.states[v].desired),
                PIDCore(p["aux_k"], p["aux_ti"], 0.0, 10.0, 1.0, 0.0, None, h, st.lo[v], st.hi[v]),
            )

    def reset(self):
        for _, core in self.targets.values():
            core.reset()

    def step(self, x) -> dict[int, float]:
        return {v: core.step(r, x[v]) for v, (r, core) in self.targets.items()}


def params_for(spec, own: dict[str, Param]) -> dict[str, Param]:
    """A controller's keys plus the aux PI keys when the kind has a constant set-point."""
    st = Structure(spec)
    return {**own, **AUX_PARAMS} if st.aux else dict(own)
