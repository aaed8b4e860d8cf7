"""References of a daemon axis that come from outside: a joystick (any source) or the
remote reference topic `grc/<node>/<axis>/reference`.

The loop calls `reference(t)` with t the control time since the axis entered RUNNING
(restarting at 0 on every entry, see grc_hil.runtime.loop). Both wrappers here detect that restart
themselves (t going back) and begin again from the measured state, read through
`StateTap` (the axis' state mapping, wrapped), so a re-entry never makes a reference step.

* `LiveJoystickReference` — a `JoystickReference`; `start(t, x0)` with the measured
  position at each entry to RUNNING.
* `RemoteFeed` — a `RemoteReference` as a joystick feed (source `kind: zenoh`): the
  validated, clamped value in [-1, 1] and its arrival time in control time.
* `RemoteAxisReference` — a `RemoteReference` driving a trajectory axis directly
  (profile `reference.remote.enabled`): for a position axis (error state x1) the slewed
  output is x_d, ẋ_d the slope of the output over the cycle, ẍ_d = 0 (the slew-limited
  output is piecewise linear); for a velocity axis (x2) the output is ẋ_d, x_d its integral
  and ẍ_d its slope.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

from grc_hil.inputs.feed import FeedSample


class StateTap:
    """Wraps an axis' state mapping and keeps the last state vector it returned."""

    def __init__(self, state=None):
        self._state = state
        self.x: Sequence[float] | None = None

    def wrap(self, state) -> StateTap:
        """Tap `state` (an axis' state mapping, samples → x); use the tap in its place."""
        self._state = state
        return self

    def __call__(self, samples):
        x = self._state(samples)
        self.x = x
        return x

    def get(self, j: int, default: float = 0.0) -> float:
        x = self.x
        if x is None:
            return default
        try:
            v = float(x[j])
        except (TypeError, IndexError, ValueError):
            return default
        return v if math.isfinite(v) else default


class LiveJoystickReference:
    """A JoystickReference in the loop: started from the measured position on each entry
    to RUNNING; `feed` (a RemoteFeed, or None) learns the control time of each cycle."""

    def __init__(self, joystick, tap: StateTap, feed=None):
        self.joystick = joystick
        self.tap = tap
        self.feed = feed
        self._last: float | None = None
        self.starts = 0

    def sample(self, t: float) -> tuple[float, float, float]:
        if self.feed is not None:
            self.feed.now = t
        if self._last is None or t < self._last:
            self.joystick.start(t, self.tap.get(0))
            self.starts += 1
        self._last = t
        return self.joystick.sample(t)

    def diagnostics(self) -> dict:
        return self.joystick.diagnostics()

    def close(self) -> None:
        self.joystick.close()


class RemoteFeed:
    """`latest()` for grc_hil.inputs.feed.FeedSource from a RemoteReference (min -1, max 1).

    The reference stamps arrivals on the monotonic clock; the shaper compares stamps with
    control time, so each sample's stamp is control time minus the message's age."""

    def __init__(self, remote, clock=time.monotonic):
        self.remote = remote
        self.clock = clock
        self.now: float | None = None  # control time of the current cycle (set by the loop side)

    def latest(self):
        got = self.remote.latest()
        if got is None or self.now is None:
            return None
        value, recv = got
        return FeedSample(value, self.now - max(0.0, self.clock() - recv))


class RemoteAxisReference:
    """A RemoteReference as the reference of a position (x1) or velocity (x2) axis."""

    def __init__(self, remote, error_state: str, tap: StateTap, clock=time.monotonic):
        if error_state not in ("x1", "x2"):
            raise ValueError(f"error_state must be x1 or x2, got {error_state!r}")
        self.remote = remote
        self.velocity = error_state == "x2"
        self.tap = tap
        self.clock = clock
        self._last: float | None = None
        self._prev = 0.0
        self._pos = 0.0
        self.starts = 0

    def sample(self, t: float) -> tuple[float, float, float]:
        now = self.clock()
        if self._last is None or t < self._last:
            self.starts += 1
            self._pos = self.tap.get(0)
            # a position axis starts from where it is; a velocity axis from standstill (safe)
            self.remote.restart(None if self.velocity else self._pos)
            self._prev = self.remote.value(now)
            self._last = t
            return (self._pos, self._prev, 0.0) if self.velocity else (self._prev, 0.0, 0.0)
        dt = t - self._last
        self._last = t
        out = self.remote.value(now)
        slope = (out - self._prev) / dt if dt > 0 else 0.0
        prev, self._prev = self._prev, out
        if self.velocity:
            self._pos += 0.5 * (prev + out) * dt  # exact for the piecewise-linear ẋ_d
            return (self._pos, out, slope)
        return (out, slope, 0.0)

    def close(self) -> None:
        pass
