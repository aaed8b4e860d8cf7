"""Load disturbances: constant, step, sine, ramp, summed.

Convention for every model: a load is the external force (N) or torque (N·m) acting
AGAINST the positive direction of motion at the load side (as f_L in eqs. 6/6', −D_L in
eqs. 10/14). A positive constant load on a cylinder is a weight it has to push up.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from grc_hil.emulation.plants.params import as_number
from grc_hil.errors import ConfigError

_KINDS = {
    "constant": ({"value"}, set()),
    "step": ({"t", "value"}, set()),
    "sine": ({"amplitude", "freq_hz"}, {"phase", "offset"}),
    "ramp": ({"t0", "t1", "value"}, set()),
}


def _num(v, source, path):
    x = as_number(v)
    if x is None:
        raise ConfigError(source, path, f"expected a finite number, got {v!r}")
    return x


def _component(item: Any, source: str, path: str) -> Callable[[float], float] | float:
    """One load term -> a float (constant) or a function of time."""
    if isinstance(item, (int, float, str)) and not isinstance(item, bool):
        return _num(item, source, path)
    if not isinstance(item, dict):
        raise ConfigError(source, path, "expected a mapping like {kind: constant, value: 100.0}")
    kind = item.get("kind")
    if kind not in _KINDS:
        raise ConfigError(source, f"{path}.kind", f"expected one of {sorted(_KINDS)}, got {kind!r}")
    req, opt = _KINDS[kind]
    for k in item:
        if k != "kind" and k not in req | opt:
            raise ConfigError(
                source, f"{path}.{k}", f"unknown key for a {kind} load; known: {sorted(req | opt)}"
            )
    for k in req:
        if k not in item:
            raise ConfigError(source, f"{path}.{k}", f"required for a {kind} load")
    p = {k: _num(v, source, f"{path}.{k}") for k, v in item.items() if k != "kind"}
    if kind == "constant":
        return p["value"]
    if kind == "step":
        t0, val = p["t"], p["value"]
        return lambda t: val if t >= t0 else 0.0
    if kind == "sine":
        if p["freq_hz"] < 0:
            raise ConfigError(source, f"{path}.freq_hz", "must be >= 0")
        a, w = p["amplitude"], 2.0 * math.pi * p["freq_hz"]
        ph, off = p.get("phase", 0.0), p.get("offset", 0.0)
        sin = math.sin
        return lambda t: off + a * sin(w * t + ph)
    # ramp: 0 before t0, linear to value at t1, held after
    t0, t1, val = p["t0"], p["t1"], p["value"]
    if not t1 > t0:
        raise ConfigError(source, f"{path}.t1", f"must be > t0 ({t0}), got {t1}")
    rate = val / (t1 - t0)
    return lambda t: 0.0 if t <= t0 else (val if t >= t1 else rate * (t - t0))


class Load:
    """Sum of load terms; `value(t)` is the total. Constant parts are folded together."""

    def __init__(
        self, raw: Any = None, source: str = "<plant>", path: str = "plant.load", scale: float = 1.0
    ):
        if raw is None:
            raw = []
        if isinstance(raw, (dict, int, float)) and not isinstance(raw, bool):
            raw = [raw]
        if not isinstance(raw, list):
            raise ConfigError(source, path, "expected a list of load terms")
        const = 0.0
        funcs = []
        for i, item in enumerate(raw):
            c = _component(item, source, f"{path}[{i}]")
            if isinstance(c, float):
                const += c
            else:
                funcs.append(c)
        self.scale = float(scale)
        self.constant = const * self.scale
        self._funcs = tuple(funcs)
        self.is_constant = not funcs
        s, c0 = self.scale, self.constant
        if not funcs:
            self.value = lambda t: c0
        elif len(funcs) == 1:
            f0 = funcs[0]
            self.value = lambda t: c0 + s * f0(t)
        else:
            self.value = lambda t: c0 + s * sum(f(t) for f in funcs)
