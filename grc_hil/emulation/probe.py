"""The emulator as a device for step tests (`grc-hil advise` without `--bus`).

This is the only part of the advisor that reads a profile's `plant:` section, and it
reads it only to stand in for the real device: the advisor itself
(`grc_hil.analysis.advise`) gets commands in and measured signals out, through the same
bus seam a real device uses, and nothing else. Each trial starts from a fresh plant (the
device at rest at its initial state); the sensor noise seed differs per trial, so noise
does not cancel between trials.
"""

from __future__ import annotations

from collections.abc import Callable


class EmulatedDevice:
    """`trial(command_of_cycle, cycles)` → the measured signals at each cycle (before the
    command of that cycle is written), like a device on a bus would report them."""

    def __init__(self, profile, seed: int = 0, plant_scale: dict | None = None, bus: str | None = None):
        self.profile = profile
        self.seed = seed
        self.plant_scale = plant_scale
        self.bus = bus or "inproc"
        self.dt = 1.0 / profile.control.rate_hz
        self._trials = 0
        self.realtime = False

    def set_rate(self, rate_hz: float) -> None:
        """Run the trials at this loop rate (`--rate`)."""
        self.dt = 1.0 / rate_hz

    def trial(self, command_of_cycle: Callable[[int], dict], cycles: int, stop=None) -> list[dict]:
        from grc_hil.bus import open_lockstep_pair
        from grc_hil.emulation.plants import build_plant

        self._trials += 1
        plant = build_plant(
            dict(self.profile.plant),
            self.profile.source,
            seed=self.seed * 1000 + self._trials,
            scale=self.plant_scale,
        )
        spec = self.profile.control
        safe = spec.safe_command
        cbus, dev, service = open_lockstep_pair(self.profile, self.bus)
        out: list[dict] = []
        latest: dict = {}
        try:
            dev.write_sensors(plant.measure(), 0.0)
            if service:
                service()
            for k in range(cycles):
                t = k * self.dt
                for name, s in cbus.read(t).items():
                    latest[name] = s.value
                out.append(dict(latest))
                if stop is not None and stop(latest):
                    break
                cbus.write(command_of_cycle(k), t)
                if service:
                    service()
                applied = {name: smp.value for name, smp in dev.read_commands(t).items()}
                for name, value in safe.items():
                    applied.setdefault(name, value)
                plant.step(applied, self.dt)
                dev.write_sensors(plant.measure(), t + self.dt)
                if service:
                    service()
        finally:
            cbus.close()
            dev.close()
        return out
