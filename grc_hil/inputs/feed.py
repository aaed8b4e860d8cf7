"""Adapter from any value feed (e.g. the Zenoh reference topic) to a `JoystickSource`.

A feed is anything with a `latest()` method returning the newest sample or None:

    class ReferenceFeed(Protocol):
        def latest(self) -> FeedSample | tuple[float, float] | None: ...
        # optional: def close(self) -> None

`value` is the normalised command in [-1, 1] (it goes through the same dead band, expo,
scaling, rate limit and deadman as a joystick axis), `stamp` the arrival time in the
loop's clock, `enable` the operator's enable flag (None: the feed has none), `status`
one of ok / error / not_available. The feed does its own I/O and locking (a Zenoh
subscriber callback stores the latest sample); this adapter only reads it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from grc_hil.inputs.base import OK, STATUSES, InputHealth, JoystickSource, JoystickState


@dataclass(slots=True, frozen=True)
class FeedSample:
    value: float
    stamp: float
    enable: bool | None = None
    status: str = OK


@runtime_checkable
class ReferenceFeed(Protocol):
    def latest(self): ...


class FeedSource(JoystickSource):
    """One axis (index 0) and, if the feed has it, one enable button (index 0)."""

    name = "feed"

    def __init__(self, feed: ReferenceFeed):
        if not callable(getattr(feed, "latest", None)):
            raise TypeError("a reference feed needs a latest() method")
        self.feed = feed
        self.health = InputHealth()
        self._last_stamp: float | None = None

    def poll(self, now: float) -> JoystickState | None:
        try:
            s = self.feed.latest()
        except Exception:  # a broken feed is a stale feed: the deadman handles it
            self.health.errors += 1
            return None
        if s is None:
            return None
        if not isinstance(s, FeedSample):
            try:
                value, stamp = s
                s = FeedSample(float(value), float(stamp))
            except (TypeError, ValueError):
                self.health.garbage += 1
                return None
        status = s.status if s.status in STATUSES else "error"
        value = s.value
        if not isinstance(value, (int, float)) or not math.isfinite(value) or abs(value) > 1:
            self.health.out_of_range += 1  # JoystickState.axis() rejects it: deadman
        if s.stamp != self._last_stamp:
            self.health.events += 1
            self._last_stamp = s.stamp
        buttons = () if s.enable is None else (bool(s.enable),)
        return JoystickState((value,), buttons, s.stamp, (status,))

    def close(self) -> None:
        close = getattr(self.feed, "close", None)
        if callable(close):
            close()
