"""The joystick source interface shared by every input device.

A `JoystickSource` is polled once per control cycle. `poll(now)` never blocks: it
drains whatever the device delivered since the last call and returns the latest
`JoystickState` (or None while nothing valid has arrived yet). `now` and every stamp
are in the caller's clock (the loop's monotonic time, or simulated time in `sim`).

`JoystickState.stamp` is the last time the source *confirmed* the state is current:
for periodic sources (J1939, Zenoh) the arrival of the last valid message; for
event-driven sources (js, evdev, which only report changes) the last poll that found
the device healthy; for file replay the replay time while the session lasts. The
shaping layer compares it with `deadman_ms`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

# Per-axis status, as the J1939 2-bit status fields define it.
OK = "ok"
ERROR = "error"  # J1939 "10" / position 0x3FE: the device detected a fault
NOT_AVAILABLE = "not_available"  # J1939 "11" / position 0x3FF: the axis is not fitted/reported
STATUSES = (OK, ERROR, NOT_AVAILABLE)


@dataclass(slots=True, frozen=True)
class JoystickState:
    """One snapshot: normalised axes in [-1, 1], buttons (True = pressed, None = the
    device reports the button as unavailable or in error), per-axis status, stamp (s)."""

    axes: tuple[float, ...]
    buttons: tuple[bool | None, ...]
    stamp: float
    axis_status: tuple[str, ...] = ()

    def status(self, axis: int) -> str:
        if axis >= len(self.axes):
            return NOT_AVAILABLE
        if axis < len(self.axis_status):
            return self.axis_status[axis]
        return OK

    def axis(self, axis: int) -> float | None:
        """The axis value if it is present, OK and a finite number in [-1, 1]; else None."""
        if self.status(axis) != OK:
            return None
        v = self.axes[axis]
        if not isinstance(v, (int, float)) or not math.isfinite(v) or abs(v) > 1.0 + 1e-9:
            return None
        return float(v)

    def button(self, index: int) -> bool:
        """Pressed? An absent, unavailable or faulty button counts as released."""
        return index < len(self.buttons) and self.buttons[index] is True


@dataclass(slots=True)
class InputHealth:
    """Counters a source keeps (monotonic while open)."""

    events: int = 0  # records/messages/events accepted
    garbage: int = 0  # bytes/records/frames that could not be parsed
    unknown_types: int = 0  # js_event records with an unknown type
    out_of_range: int = 0  # values outside the device's range (ignored)
    errors: int = 0  # device read errors (unplugged, I/O error)
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("events", "garbage", "unknown_types", "out_of_range", "errors")}
        d.update(self.extra)
        return d


class JoystickSource(ABC):
    """One input device. Subclasses: js device, evdev, J1939 BJM1, file replay, feed adapter."""

    health: InputHealth
    name: str = ""

    @abstractmethod
    def poll(self, now: float) -> JoystickState | None:
        """Drain pending input without blocking; return the latest state (None: nothing yet)."""

    def close(self) -> None:  # noqa: B027 - optional
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
