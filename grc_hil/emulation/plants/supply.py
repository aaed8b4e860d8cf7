"""Supply fluctuation: a factor on the nominal supply (DC link voltage, P_s).

factor(t) = 1 + amplitude_frac·sin(2π·freq_hz·t + phase) + noise_frac·n,  n ~ N(0, 1)
drawn once per control period (the supply is held over a `step`). The drives convert a
command against the nominal supply, so the applied voltage / the valve's supply
pressure carries this factor: a matched disturbance the controller must reject.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from grc_hil.emulation.plants.params import as_number
from grc_hil.errors import ConfigError

_KEYS = {"kind", "amplitude_frac", "freq_hz", "phase", "noise_frac"}


class Supply:
    def __init__(self, raw: Any, source: str, rng: np.random.Generator, path: str = "plant.supply"):
        raw = raw or {}
        if not isinstance(raw, dict):
            raise ConfigError(
                source, path, "expected a mapping like {kind: sine, amplitude_frac: 0.05, freq_hz: 2}"
            )
        for k in raw:
            if k not in _KEYS:
                raise ConfigError(source, f"{path}.{k}", f"unknown key; known: {sorted(_KEYS)}")
        kind = raw.get("kind", "sine" if raw else "constant")
        if kind not in ("sine", "constant"):
            raise ConfigError(source, f"{path}.kind", f"expected sine or constant, got {kind!r}")

        def num(k, default, lo=None):
            v0 = raw.get(k, default)
            v = as_number(v0)
            if v is None:
                raise ConfigError(source, f"{path}.{k}", f"expected a finite number, got {v0!r}")
            if lo is not None and v < lo:
                raise ConfigError(source, f"{path}.{k}", f"must be >= {lo}, got {v!r}")
            return float(v)

        self.amplitude = num("amplitude_frac", 0.0, 0.0) if kind == "sine" else 0.0
        self.w = 2 * math.pi * num("freq_hz", 0.0, 0.0)
        self.phase = num("phase", 0.0)
        self.noise = num("noise_frac", 0.0, 0.0)
        if self.amplitude + 4 * self.noise >= 0.9:
            raise ConfigError(
                source,
                path,
                "amplitude_frac + 4·noise_frac must stay below 0.9 (the supply would nearly vanish)",
            )
        self.active = self.amplitude > 0 or self.noise > 0
        self._rng = rng
        self._buf: list[float] = []
        self._i = 0

    def factor(self, t: float) -> float:
        if not self.active:
            return 1.0
        f = 1.0 + self.amplitude * math.sin(self.w * t + self.phase)
        if self.noise:
            i, buf = self._i, self._buf
            if i >= len(buf):
                buf = self._buf = self._rng.standard_normal(4096).tolist()
                i = 0
            f += self.noise * buf[i]
            self._i = i + 1
        return f
