"""Parameter specifications for the plant models: names, units, meaning, checks.

Every model declares its parameters as a tuple of `ParamSpec`. `validate` turns the raw
`plant.params` mapping of a profile into plain floats (or strings/bools for choices),
and every problem becomes a ConfigError naming the key path, e.g. `plant.params.J_m`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from grc_hil.errors import ConfigError

REQUIRED = object()

#: checks: "pos" (> 0), "nonneg" (>= 0), "any" (finite), "frac" (0 < x <= 1),
#: "int_pos" (integer >= 1), "bool", or a tuple of allowed strings
_CHECK_TEXT = {
    "pos": "a number > 0",
    "nonneg": "a number >= 0",
    "any": "a finite number",
    "frac": "a number in (0, 1]",
    "int_pos": "an integer >= 1",
    "bool": "true or false",
}


MAX_PARAM = 1e12  # any plant parameter (the largest shipped: a bulk modulus of 1e9 Pa)
MIN_POSITIVE = 1e-20  # a positive parameter (the smallest shipped: a leakage of 5e-13)


@dataclass(frozen=True)
class ParamSpec:
    name: str
    unit: str
    meaning: str
    default: Any = REQUIRED
    check: Any = "pos"

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def describe(self) -> dict:
        return {
            "name": self.name,
            "unit": self.unit,
            "meaning": self.meaning,
            "required": self.required,
            "default": None if self.required else self.default,
            "check": (list(self.check) if isinstance(self.check, tuple) else _CHECK_TEXT[self.check]),
        }


def as_number(value: Any) -> float | None:
    """A finite float from a number or a numeric string, else None.

    PyYAML (YAML 1.1) reads `1.0e9` (no sign in the exponent) as a string: accepting
    numeric strings spares users that trap."""
    if isinstance(value, bool):
        return None
    if isinstance(value, str):
        try:
            value = float(value.strip())
        except ValueError:
            return None
    if not isinstance(value, (int, float)):
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def check_value(spec: ParamSpec, value: Any, source: str, path: str):
    """Validate and convert one value; raise ConfigError(source, path, ...) when wrong."""
    c = spec.check
    if isinstance(c, tuple):
        if not isinstance(value, str) or value not in c:
            raise ConfigError(source, path, f"expected one of {list(c)}, got {value!r}")
        return value
    if c == "bool":
        if not isinstance(value, bool):
            raise ConfigError(source, path, f"expected true or false, got {value!r}")
        return value
    v = as_number(value)
    if v is None:
        raise ConfigError(
            source, path, f"expected {_CHECK_TEXT[c]} ({spec.unit}), got {type(value).__name__} {value!r}"
        )
    if not abs(v) <= MAX_PARAM:
        raise ConfigError(source, path, f"must be within ±{MAX_PARAM:g} ({spec.meaning}), got {value!r}")
    if c == "pos" and not v > 0:
        raise ConfigError(source, path, f"must be > 0 ({spec.meaning}), got {value!r}")
    if c == "pos" and v < MIN_POSITIVE:
        raise ConfigError(source, path, f"must be ≥ {MIN_POSITIVE:g} ({spec.meaning}), got {value!r}")
    if c == "nonneg" and v < 0:
        raise ConfigError(source, path, f"must be >= 0 ({spec.meaning}), got {value!r}")
    if c == "frac" and not 0 < v <= 1:
        raise ConfigError(source, path, f"must be in (0, 1] ({spec.meaning}), got {value!r}")
    if c == "int_pos":
        if v != int(v) or v < 1:
            raise ConfigError(source, path, f"must be an integer >= 1, got {value!r}")
        return int(v)
    return v


def validate(
    specs: tuple[ParamSpec, ...], raw: Any, source: str, prefix: str, scale: dict[str, float] | None = None
) -> dict[str, Any]:
    """Raw mapping -> dict of checked values with defaults filled in.

    `scale` multiplies numeric values by name before the checks (robustness runs)."""
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(source, prefix, f"expected a mapping, got {type(raw).__name__}")
    known = {s.name: s for s in specs}
    for key in raw:
        if key not in known:
            raise ConfigError(
                source, f"{prefix}.{key}", f"unknown parameter; known: {', '.join(sorted(known))}"
            )
    out: dict[str, Any] = {}
    for s in specs:
        path = f"{prefix}.{s.name}"
        if s.name in raw:
            v = check_value(s, raw[s.name], source, path)
        elif s.required:
            raise ConfigError(source, path, f"required parameter missing ({s.meaning}, {s.unit})")
        else:
            v = s.default
        if scale and s.name in scale and isinstance(v, (int, float)) and not isinstance(v, bool):
            v = check_value(s, v * scale[s.name], source, f"{path} (scaled by {scale[s.name]})")
        out[s.name] = v
    return out
