"""Sensor models: additive Gaussian noise (std) then quantisation (quantum) per signal.

y = quantum·round((x + noise_std·n) / quantum),  n ~ N(0, 1), half-way values round up.
Noise is drawn from a seeded generator in blocks (one numpy call per 4096 samples), so a
seed gives the same sequence and measure() stays cheap.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from grc_hil.emulation.plants.params import as_number
from grc_hil.errors import ConfigError

_KEYS = {"noise_std", "quantum", "bias"}


class Sensors:
    def __init__(
        self,
        raw: Any,
        outputs: tuple[str, ...],
        source: str,
        rng: np.random.Generator,
        path: str = "plant.sensors",
    ):
        raw = raw or {}
        if not isinstance(raw, dict):
            raise ConfigError(source, path, "expected a mapping signal -> {noise_std, quantum}")
        self.spec: list[tuple[str, float, float, float]] = []
        for name, cfg in raw.items():
            p = f"{path}.{name}"
            if name not in outputs:
                raise ConfigError(
                    source, p, f"this plant has no output {name!r}; outputs: {', '.join(outputs)}"
                )
            if not isinstance(cfg, dict):
                raise ConfigError(source, p, "expected a mapping {noise_std: ..., quantum: ...}")
            vals = {}
            for k, v in cfg.items():
                if k not in _KEYS:
                    raise ConfigError(source, f"{p}.{k}", f"unknown key; known: {sorted(_KEYS)}")
                x = as_number(v)
                if x is None:
                    raise ConfigError(source, f"{p}.{k}", f"expected a finite number, got {v!r}")
                if k != "bias" and x < 0:
                    raise ConfigError(source, f"{p}.{k}", f"must be >= 0, got {v!r}")
                vals[k] = x
            self.spec.append(
                (name, vals.get("noise_std", 0.0), vals.get("quantum", 0.0), vals.get("bias", 0.0))
            )
        self._rng = rng
        self._buf: list[float] = []
        self._i = 0
        self._draws = sum(1 for _, std, _, _ in self.spec if std)
        self._keep: frozenset[str] | None = None
        self.select(None)

    def select(self, names: tuple[str, ...] | None) -> None:
        """Apply the sensor effects to `names` only from now on (None: to every signal). Every
        noisy signal keeps its draw, read or not, so a seed gives the same values whatever
        is selected."""
        keep = self._keep = None if names is None else frozenset(names)
        # apply's plan, by kind, each noisy signal with its draw's offset in the cycle (the
        # draws stay in spec order, so a seed gives the same values whatever the grouping)
        nq: list[tuple[str, float, float, float, int]] = []
        no: list[tuple[str, float, float, float, int]] = []
        qo: list[tuple[str, float, float]] = []
        bo: list[tuple[str, float]] = []
        o = 0
        for name, std, q, bias in self.spec:
            kept = keep is None or name in keep
            if std:
                if kept:
                    (nq if q else no).append((name, std, q, bias, o))
                o += 1
            elif not kept:
                continue
            elif q:
                qo.append((name, q, bias))
            else:  # bias only, or nothing (still the + bias: -0.0 and ints as before)
                bo.append((name, bias))
        self._plan = (tuple(nq), tuple(no), tuple(qo), tuple(bo))

    def apply(self, values: dict[str, float]) -> dict[str, float]:
        buf, i = self._buf, self._i
        if i + self._draws > len(buf):
            return self._apply_refilling(values)
        floor = math.floor
        nq, no, qo, bo = self._plan
        for name, std, q, bias, o in nq:
            v = values[name] + bias
            v += std * buf[i + o]
            values[name] = q * floor(v / q + 0.5)
        for name, std, _q, bias, o in no:
            v = values[name] + bias
            values[name] = v + std * buf[i + o]
        for name, q, bias in qo:
            v = values[name] + bias
            values[name] = q * floor(v / q + 0.5)
        for name, bias in bo:
            values[name] = values[name] + bias
        self._i = i + self._draws
        return values

    def _apply_refilling(self, values: dict[str, float]) -> dict[str, float]:
        """`apply` for the call that runs past the noise block: draws a new one on the way."""
        floor = math.floor
        buf, i = self._buf, self._i
        n = len(buf)
        keep = self._keep
        try:
            for name, std, q, bias in self.spec:
                kept = keep is None or name in keep
                if std:
                    if i >= n:
                        buf = self._buf = self._rng.standard_normal(4096).tolist()
                        n, i = len(buf), 0
                    i += 1
                    if not kept:  # not read: its draw is used up all the same
                        continue
                    v = values[name] + bias
                    v += std * buf[i - 1]
                elif not kept:
                    continue
                else:
                    v = values[name] + bias
                if q:
                    v = q * floor(v / q + 0.5)
                values[name] = v
        finally:
            self._i = i
        return values
