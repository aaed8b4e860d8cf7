"""Plant emulator interface: the physics on the far side of the bus.

A plant knows its own parameters (the profile's `plant:` section, which the controller
never sees). It takes named physical commands (volts, valve signal), advances with a
fixed internal step, and returns named physical sensor signals (SI units).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class Plant(ABC):
    #: model name used in a profile's `plant.model`
    model: str = ""
    #: command signal names it accepts, e.g. ("u_q", "u_d")
    inputs: tuple[str, ...] = ()
    #: sensor signal names it produces, e.g. ("position", "velocity", "i_a", ...)
    outputs: tuple[str, ...] = ()

    @abstractmethod
    def step(self, commands: dict[str, float], dt: float) -> None:
        """Advance the plant by dt seconds holding `commands` constant (zero-order hold)."""

    @abstractmethod
    def measure(self) -> dict[str, float]:
        """Sensor values now, with the profile's noise and quantisation applied."""

    def select_outputs(self, names: tuple[str, ...] | None) -> None:  # noqa: B027 - optional
        """From now on only `names` of measure()'s values are read (None: all of them): the
        plant may leave the others without their sensor effects. Nothing by default."""

    @abstractmethod
    def truth(self) -> dict[str, float]:
        """Noise-free physical state, for tests and reports only."""

    @property
    @abstractmethod
    def t(self) -> float:
        """Simulated time (s)."""


def rng_from_seed(seed: int | None) -> np.random.Generator:
    return np.random.default_rng(seed)
