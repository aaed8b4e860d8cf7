"""Common machinery of the emulated plants: configuration, sub-stepping, sensors.

A `PhysicalPlant` subclass declares PARAMS (ParamSpec tuple), INITIAL (initial-state
keys), its inputs/outputs, and implements

* `_setup()`       derive constants from `self.p` (validated params), check cross-limits;
* `_set_inputs(c)` latch the commands (already finite) into plain float attributes,
                   saturated to what the device can apply;
* `_advance(n, h, sf)`  n sub-steps of length h with the inputs held (ZOH), supply
                   factor sf; plain-float arithmetic only: this is the hot loop;
* `_values()`      the noise-free outputs as a dict.

`step(commands, dt)` chooses n = ceil(dt / step_s) so the sub-step never exceeds the
configured integration step, draws the supply factor once per call and advances.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from grc_hil.emulation.plants.base import Plant
from grc_hil.emulation.plants.loads import Load
from grc_hil.emulation.plants.params import ParamSpec, as_number, check_value, validate
from grc_hil.emulation.plants.sensors import Sensors
from grc_hil.emulation.plants.supply import Supply
from grc_hil.errors import ConfigError


class PhysicalPlant(Plant):
    PARAMS: tuple[ParamSpec, ...] = ()
    #: initial-state keys (unit "any" checks): defaults used when not in `initial:`
    INITIAL: tuple[ParamSpec, ...] = ()
    #: default internal integration step (s)
    DEFAULT_STEP: float = 2.5e-4
    #: one-line description for `describe()`
    SUMMARY: str = ""
    #: what the `load` means for this model (unit)
    LOAD_UNIT: str = "N"

    def __init__(
        self,
        params: dict | None = None,
        *,
        step_s: float | None = None,
        load: Any = None,
        supply: Any = None,
        sensors: Any = None,
        initial: Any = None,
        seed: int | None = None,
        source: str = "<plant>",
        scale: dict[str, float] | None = None,
    ):
        self.source = source
        scale = dict(scale or {})
        known = {s.name for s in self.PARAMS} | {"load"}
        for k, v in scale.items():
            if k not in known:
                raise ConfigError(
                    source,
                    f"scale.{k}",
                    f"no such parameter of {self.model}; scalable: {', '.join(sorted(known))}",
                )
            if as_number(v) is None or isinstance(v, str):
                raise ConfigError(source, f"scale.{k}", f"expected a finite factor, got {v!r}")
        self.scale = scale
        self.p = validate(self.PARAMS, params, source, "plant.params", scale)
        ss = np.random.SeedSequence(seed)
        s_sensor, s_supply = ss.spawn(2)
        self.sensors = Sensors(sensors, self.outputs, source, np.random.default_rng(s_sensor))
        self.supply = Supply(supply, source, np.random.default_rng(s_supply))
        self.load = Load(load, source, "plant.load", scale.get("load", 1.0))
        self._t = 0.0
        self.load_now = self.load.value(0.0)
        self._dt_last: float | None = None
        self._n_last = 1
        self.bad_commands = 0
        self.steps = 0
        self._setup()
        if step_s is None:
            h = self.default_step()
        else:
            h = check_value(ParamSpec("step_s", "s", "integration step"), step_s, source, "plant.step_s")
            bound = self.stable_step()
            if h > bound:
                raise ConfigError(
                    source,
                    "plant.step_s",
                    f"{h:g} s is above the stability bound {bound:.3g} s of this "
                    f"parameter set (fastest mode); use a smaller step",
                )
        self.step_s = float(h)
        init = validate(self.INITIAL, initial, source, "plant.initial")
        self._set_initial(init)
        self._set_inputs({})

    # --- to override -----------------------------------------------------------------
    def _setup(self) -> None:
        raise NotImplementedError

    def _set_initial(self, init: dict[str, float]) -> None:
        raise NotImplementedError

    def _set_inputs(self, commands: dict[str, float]) -> None:
        raise NotImplementedError

    def _advance(self, n: int, h: float, sf: float) -> None:
        raise NotImplementedError

    def _values(self) -> dict[str, float]:
        raise NotImplementedError

    def fastest_rate(self) -> float:
        """Largest |eigenvalue| (1/s) the semi-implicit scheme treats explicitly."""
        return 0.0

    def stable_step(self) -> float:
        """Upper bound on the step for the explicitly treated coupling (h·ω < 1.5)."""
        w = self.fastest_rate()
        return math.inf if w <= 0 else 1.5 / w

    def default_step(self) -> float:
        """DEFAULT_STEP, shortened so that h·ω_fastest <= 0.3 (a few % phase error)."""
        w = self.fastest_rate()
        h = self.DEFAULT_STEP
        if w > 0 and h * w > 0.3:
            h = 0.3 / w
        return h

    # --- Plant API ---------------------------------------------------------------------
    def step(self, commands: dict[str, float], dt: float) -> None:
        if not 0.0 < dt < math.inf:  # not a finite positive number (NaN included)
            if dt == 0:
                return
            raise ValueError(f"step dt must be a finite positive number, got {dt!r}")
        for v in commands.values():
            if v.__class__ is not float or v - v != 0.0:
                # rare: ints, strings, NaN, inf (_clean keeps the finite inputs only, so a
                # bad value of a name that is no input changes nothing)
                commands = self._clean(commands)
                break
        self._set_inputs(commands)
        if dt == self._dt_last:
            n = self._n_last
        else:
            n = int(dt / self.step_s)
            if n * self.step_s < dt * (1.0 - 1e-9):
                n += 1
            self._dt_last, self._n_last = dt, n
        t = self._t
        supply = self.supply
        sf = supply.factor(t) if supply.active else 1.0
        # loads change slowly against the control rate: held over the period at their
        # mid-period value (second-order accurate for smooth loads)
        load = self.load
        if not load.is_constant:
            self.load_now = load.value(t + 0.5 * dt)
        self._advance(n, dt / n, sf)
        self._t = t + dt
        self.steps += 1

    def _clean(self, commands: dict) -> dict:
        good = {}
        for name in self.inputs:
            v = commands.get(name)
            if v is None:
                continue
            try:
                v = float(v)
            except (TypeError, ValueError):
                v = math.nan
            if v - v == 0.0:  # finite
                good[name] = v
            else:
                # a NaN/inf command is ignored: the device holds its last valid input
                self.bad_commands += 1
        return good

    def measure(self) -> dict[str, float]:
        return self.sensors.apply(self._values())

    def select_outputs(self, names: tuple[str, ...] | None) -> None:
        self.sensors.select(names)

    def truth(self) -> dict[str, float]:
        return self._values()

    @property
    def t(self) -> float:
        return self._t

    @classmethod
    def describe(cls) -> dict:
        return {
            "model": cls.model,
            "summary": cls.SUMMARY,
            "doc": (cls.__doc__ or "").strip(),
            "inputs": list(cls.inputs),
            "outputs": list(cls.outputs),
            "load_unit": cls.LOAD_UNIT,
            "default_step_s": cls.DEFAULT_STEP,
            "params": [s.describe() for s in cls.PARAMS],
            "initial": [s.describe() for s in cls.INITIAL],
        }
