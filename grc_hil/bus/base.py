"""The one driver interface used by both sides of a fieldbus.

`Bus` is the controller (daemon) side: it reads the latest sensor values and writes
commands. `DeviceBus` is the far side (drive, valve controller, emulator): it reads the
latest commands and writes sensor values. Drivers never do control: they move named
physical values (SI units, as named in the profile's `signals`/commands) and count what
went wrong.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field


@dataclass(slots=True)
class Sample:
    """One received value and the monotonic time (s) it arrived."""

    value: float
    stamp: float

    def age(self, now: float) -> float:
        return now - self.stamp


@dataclass(slots=True)
class Health:
    """Counters every driver keeps. Monotonic: they never go down while open."""

    frames_in: int = 0
    frames_out: int = 0
    decode_errors: int = 0
    unknown_ids: int = 0
    out_of_range: int = 0
    error_frames: int = 0
    timeouts: int = 0
    lost_cycles: int = 0
    wkc_errors: int = 0
    stale_replies: int = 0
    send_errors: int = 0
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "extra"}
        d.update(self.extra)
        return d

    @property
    def errors(self) -> int:
        """Everything that counts toward a burst of bus errors."""
        return (
            self.decode_errors
            + self.error_frames
            + self.timeouts
            + self.lost_cycles
            + self.wkc_errors
            + self.send_errors
        )


class _Endpoint(ABC):
    """What both sides share: health counters, close(), use as a context manager."""

    health: Health

    def close(self) -> None:  # noqa: B027 - optional
        pass

    def set_trace(self, trace) -> bool:
        """Hand every frame this side sends or receives to ``trace(msg)`` (a non-blocking
        `can.Message` sink, e.g. `grc_hil.telemetry.cantrace.CanTrace.offer`) from now on;
        ``None`` stops it. False: this bus carries no CAN frames to trace."""
        return False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class Bus(_Endpoint):
    """Controller side of a bus.

    Optional capabilities, declared here with their defaults (a driver overrides what it
    has): `start()` finishes bringing the bus up once every bus of the process is open
    (several axes on one EtherCAT segment share one master, configured once for all);
    `fault_reset()` asks the device to clear a latched fault (CiA 402 masters);
    `enable()` brings the drive to Operation enabled; `service`, when set, is called while
    the driver waits for a reply, so a device side polled in the same thread can answer
    (lockstep simulation over ecat-udp); `select_signals()` lets a driver skip decoding what
    no axis uses; `command_names()` names the commands its device description carries
    (None: any name).

    ``read`` may return the same mapping on every call, with its `Sample` objects updated in
    place (the drivers here do: no allocation per signal or per cycle). A consumer that keeps
    values beyond the cycle copies them (``s.value``, ``s.stamp``) instead of keeping the
    mapping or its samples. Besides the driver, only the safety supervisor writes them (an
    implausible sample goes back to the last plausible one, runtime/safety.py)."""

    #: called while waiting for a reply (None: nothing to poll)
    service: Callable[[], None] | None = None

    def start(self) -> None:
        """Called once after every bus of the process is open, before the first cycle: a bus
        that shares its medium with other axes' buses (an EtherCAT segment) configures it
        here, raising BusOpenError when it cannot. The default has nothing to do (the bus
        was ready when opened)."""

    def fault_reset(self) -> bool:
        """Ask the device to clear a latched fault; False when this bus cannot (the default)."""
        return False

    def enable(self, timeout_s: float = 1.0) -> None:
        """Bring the device to the state in which it follows commands; a bus without a drive
        state machine always is (the default does nothing)."""

    @abstractmethod
    def read(self, now: float) -> Mapping[str, Sample]:
        """Drain what arrived without blocking; return the latest value of every signal seen."""

    @abstractmethod
    def write(self, commands: Mapping[str, float], now: float) -> None:
        """Send one cycle's commands (already limited by the caller)."""

    def command_names(self) -> frozenset[str] | None:
        """The commands this bus can carry to its device, or None when it takes any name."""
        return None

    def select_signals(self, names: Iterable[str]) -> None:
        """Optional: from now on ``read`` needs to deliver only these signals (the union
        over calls; several axes may share a bus). A driver may then skip decoding the
        others; it still checks what it checks for itself (counters, CRCs, fault codes).
        Default: everything is delivered."""


class DeviceBus(_Endpoint):
    """Device side of a bus (a drive, a valve controller, the emulator).

    `fault_signals`: sensor-side signals that carry the device's fault code (CAN GrcFault),
    for the emulator to report its command watchdog into; none by default. As on `Bus`,
    ``read_commands`` may return the same mapping every call, updated in place."""

    fault_signals: tuple[str, ...] = ()

    @abstractmethod
    def read_commands(self, now: float) -> Mapping[str, Sample]:
        """Drain what arrived without blocking; latest value of every command seen."""

    @abstractmethod
    def write_sensors(self, values: Mapping[str, float], now: float) -> None:
        """Send the current sensor values."""

    def consumed_signals(self) -> tuple[str, ...] | None:
        """The sensor signals that reach the other side (write_sensors drops the rest);
        None: every one it is given, or not known (a frame bus sends whatever its layout
        holds)."""
        return None


def wrap(v: float, lo: float, period: float) -> float:
    """Sender side of a periodic or multi-turn value: v wrapped into [lo, lo + period)
    (finite v)."""
    v = lo + math.fmod(v - lo, period)
    return v + period if v < lo else v


class MultiTurn:
    """Receiver side of a multi-turn position that its sender wraps into [lo, lo + span),
    as a 32-bit encoder count does. A step from the top quarter of the range to the bottom
    quarter (or back) is a wrap, not motion, so the value stays continuous for any number
    of turns; a corrupt value anywhere else moves it by less than a span, as without wraps."""

    __slots__ = ("base", "high_q", "last", "low_q", "span")

    def __init__(self, lo: float, span: float):
        self.span = span
        self.low_q, self.high_q = lo + span / 4, lo + 3 * span / 4
        self.base = 0.0
        self.last: float | None = None

    def __call__(self, v: float) -> float:
        last = self.last
        if last is not None:
            if last > self.high_q and v < self.low_q:
                self.base += self.span
            elif last < self.low_q and v > self.high_q:
                self.base -= self.span
        self.last = v
        return v + self.base
