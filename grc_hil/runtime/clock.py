"""Clocks the loop runs on: the monotonic clock for service, a fake one for tests and
simulations (injectable into `Loop`)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float: ...
    def sleep(self, dt: float) -> None: ...
    def spin_until(self, t: float) -> None: ...
    def wait_until(self, deadline: float, spin_s: float) -> float:
        """Sleep until `spin_s` before `deadline` (if that is still ahead), spin to it, and
        return the time of waking: the loop's pacing in one call."""
        ...

    def wall_offset(self) -> float:
        """Log time minus `now()`: Unix time of the monotonic clock, 0 for simulated time."""
        ...


class MonotonicClock:
    """CLOCK_MONOTONIC (the clock drivers stamp samples with), time.sleep, a busy-wait spin."""

    now = staticmethod(time.monotonic)

    @staticmethod
    def sleep(dt: float) -> None:
        if dt > 0:
            time.sleep(dt)

    @staticmethod
    def spin_until(t: float) -> None:
        now = time.monotonic
        while now() < t:
            pass

    @staticmethod
    def wait_until(deadline: float, spin_s: float) -> float:
        now = time.monotonic
        t = now()
        if deadline - t > spin_s:
            time.sleep(deadline - t - spin_s)
        while now() < deadline:
            pass
        return now()

    @staticmethod
    def wall_offset() -> float:
        return time.time() - time.monotonic()


class FakeClock:
    """Simulated time. `sleep(dt)` advances by dt plus `jitter()` (late wake-ups),
    `spin_until` jumps to the target, `advance(dt)` lets fakes model work."""

    def __init__(self, start: float = 1000.0, jitter: Callable[[], float] | None = None):
        self.t = float(start)
        self.jitter = jitter
        self.sleeps = 0

    def now(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.sleeps += 1
        if dt > 0:
            self.t += dt
        if self.jitter is not None:
            self.t += max(0.0, self.jitter())

    def spin_until(self, t: float) -> None:
        if t > self.t:
            self.t = t

    def wait_until(self, deadline: float, spin_s: float) -> float:
        t = self.t
        if deadline - t > spin_s:  # sleep(), inline: once per simulated cycle
            self.sleeps += 1
            t += deadline - t - spin_s
            if self.jitter is not None:
                t += max(0.0, self.jitter())
        if deadline > t:
            t = deadline
        self.t = t
        return t

    def advance(self, dt: float) -> None:
        self.t += dt

    def wall_offset(self) -> float:
        """Simulated time is its own log time (a sim's log spans the simulated duration)."""
        return 0.0
