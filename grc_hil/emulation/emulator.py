"""The far side of the bus: plant + device-side bus driver + the device's own watchdog.

`Emulator.cycle(now)` is one device cycle: take the latest commands (or the safe ones
when no fresh command arrived within the watchdog time, as a real drive does), advance
the plant by one period, publish the sensors. `grc-hil sim` calls it in lockstep with the
daemon's loop (grc_hil.analysis.sim);
`grc-hil emulate` paces it in real time on absolute deadlines.

A device bus with fault-code signals (``fault_signals``: CAN GrcFault) reports the watchdog
there, as a drive reports a command timeout: 0x8130 while it holds the safe commands after
commands had arrived, 0 otherwise. (The EtherCAT slave has its own CiA 402 fault handling.)
"""

from __future__ import annotations

import time
from dataclasses import dataclass

#: CiA 301 emergency code "communication: lifeguard error / heartbeat error"
ERR_COMMAND_TIMEOUT = 0x8130


@dataclass
class EmulatorStats:
    cycles: int = 0
    watchdog_trips: int = 0
    in_watchdog: bool = False
    late_cycles: int = 0


class Emulator:
    def __init__(self, plant, device, safe: dict[str, float], period: float, watchdog_s: float = 0.05):
        self.plant, self.device, self.safe = plant, device, dict(safe)
        self.period, self.watchdog_s = period, watchdog_s
        self.stats = EmulatorStats()
        self.applied = self.safe  # what the plant got last (do not modify)
        self._fresh = dict(safe)  # refilled with the fresh commands every cycle
        self.fault_signals = tuple(device.fault_signals)
        self._armed = False
        self._consumed: tuple[str, ...] | None = None  # what the plant was told is read

    def publish(self, now: float) -> None:
        """The plant's initial sensor values, before the first cycle."""
        self.device.write_sensors(self.plant.measure(), now)

    def cycle(self, now: float, periods: int = 1) -> None:
        """One device cycle; `periods` > 1 after a stall, so the physics keeps real time
        (a real plant does not stop while its drive is late)."""
        cmds = self.device.read_commands(now)
        stats = self.stats
        fresh = self._fresh
        oldest = now - self.watchdog_s
        all_fresh = True
        for n in self.safe:
            try:
                s = cmds[n]
            except KeyError:
                all_fresh = False
                break
            if s.stamp < oldest:
                all_fresh = False
                break
            fresh[n] = s.value
        if all_fresh:
            self.applied = fresh
            stats.in_watchdog = False
            self._armed = True  # the timeout is reported once commands have come
        else:
            if not stats.in_watchdog and stats.cycles > 0:
                stats.watchdog_trips += 1
            stats.in_watchdog = True
            self.applied = self.safe
        self.plant.step(self.applied, self.period * periods)
        consumed = self.device.consumed_signals()
        if consumed is not self._consumed:  # the plant need not model sensors nobody reads
            self._consumed = consumed
            self.plant.select_outputs(consumed)
        meas = self.plant.measure()
        if self.fault_signals:
            code = ERR_COMMAND_TIMEOUT if stats.in_watchdog and self._armed else 0
            for n in self.fault_signals:
                meas[n] = code
        self.device.write_sensors(meas, now)
        stats.cycles += 1

    def serve(
        self,
        duration: float | None = None,
        report=None,
        report_every: float = 1.0,
        clock=time.monotonic,
        stop=None,
    ) -> None:
        """Run in real time on absolute deadlines until `duration` or `stop()`."""
        start = clock()
        self.publish(start)
        k = 0
        next_report = start + report_every
        while True:
            k += 1
            deadline = start + k * self.period
            now = clock()
            late = 0
            if now < deadline:
                time.sleep(deadline - now)
            else:
                late = int((now - deadline) / self.period)
                if late:
                    self.stats.late_cycles += late
                    k += late
            now = clock()
            self.cycle(now, 1 + late)
            if report and now >= next_report:
                report(self, now - start)
                next_report += report_every
            if (duration is not None and now - start >= duration) or (stop and stop()):
                return
