"""The remote reference input: `grc/<node>/<axis>/reference` over Zenoh, off unless a profile
enables it. Payloads are validated, clamped to the profile's limits, rate-limited and slewed;
a deadman returns the reference to its safe value when the sender goes quiet."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from grc_hil.errors import ConfigError

#: schema of a reference payload sent as an object
REFERENCE = "grc_hil.reference/1"


@dataclass
class RemoteReferenceConfig:
    """Per-axis remote reference input (off unless the profile enables it).

    min/max: accepted reference range (profile units); max_rate: slew limit of the output,
    units/s; deadman_ms: after this long without a valid message the output goes to `safe`;
    max_msgs_per_s: flood limit (token bucket, burst of 10% of a second, at least 10).
    """

    enabled: bool = False
    min: float = 0.0
    max: float = 0.0
    max_rate: float = math.inf
    deadman_ms: float = 200.0
    safe: float = 0.0
    max_msgs_per_s: float = 1000.0

    @classmethod
    def from_dict(
        cls, d: Mapping[str, Any] | None, source: str = "profile", keypath: str = "reference.remote"
    ) -> RemoteReferenceConfig:
        d = dict(d or {})
        known = {"enabled", "min", "max", "max_rate", "deadman_ms", "safe", "max_msgs_per_s"}
        for k in d:
            if k not in known:
                raise ConfigError(source, f"{keypath}.{k}", f"unknown key (expected one of {sorted(known)})")
        enabled = d.get("enabled", False)
        if not isinstance(enabled, bool):
            raise ConfigError(source, f"{keypath}.enabled", "must be true or false")
        vals: dict[str, float] = {}
        for k, default in (
            ("min", 0.0),
            ("max", 0.0),
            ("max_rate", math.inf),
            ("deadman_ms", 200.0),
            ("safe", None),
            ("max_msgs_per_s", 1000.0),
        ):
            v = d.get(k, default)
            if v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
                raise ConfigError(source, f"{keypath}.{k}", f"must be a number, got {v!r}")
            vals[k] = float(v)
        if enabled:
            if "min" not in d or "max" not in d:
                raise ConfigError(source, keypath, "an enabled remote reference needs min and max")
            if not (math.isfinite(vals["min"]) and math.isfinite(vals["max"]) and vals["min"] < vals["max"]):
                raise ConfigError(
                    source, keypath, f"min {vals['min']} must be finite and below max {vals['max']}"
                )
        if vals["max_rate"] <= 0:
            raise ConfigError(source, f"{keypath}.max_rate", "must be > 0 (units/s)")
        if not (0 < vals["deadman_ms"] < 60_000):
            raise ConfigError(source, f"{keypath}.deadman_ms", "must be in (0, 60000) ms")
        if vals["max_msgs_per_s"] <= 0:
            raise ConfigError(source, f"{keypath}.max_msgs_per_s", "must be > 0")
        safe = vals.get("safe", min(max(0.0, vals["min"]), vals["max"]) if enabled else 0.0)
        if enabled and not (vals["min"] <= safe <= vals["max"]):
            raise ConfigError(
                source, f"{keypath}.safe", f"safe value {safe} is outside [{vals['min']}, {vals['max']}]"
            )
        return cls(
            enabled=enabled,
            min=vals["min"],
            max=vals["max"],
            max_rate=vals["max_rate"],
            deadman_ms=vals["deadman_ms"],
            safe=safe,
            max_msgs_per_s=vals["max_msgs_per_s"],
        )


class RemoteReference:
    """Validated, clamped, slew-limited, dead-manned reference from `grc/<node>/<axis>/reference`.

    `feed(payload)` runs in Zenoh's receive thread; `value(now)` is what the loop polls each
    cycle: no lock, no allocation, never blocks. `now` must be on the same clock as `clock`
    (default `time.monotonic`). The output starts at `safe`, moves toward the latest accepted
    value at most `max_rate` units/s, and toward `safe` (also slew-limited, so a lost link never
    makes a step) once the last accepted message is older than `deadman_ms`.

    Accepted payloads: a JSON number, or {"value": number} with an optional "schema":
    "grc_hil.reference/1"; at most 256 bytes of UTF-8. Counted and ignored: garbage (not JSON,
    wrong shape or schema, booleans, strings), non-finite values, huge values (more than one
    range width outside [min, max]), and messages beyond `max_msgs_per_s` (flood). Values
    between the limits and the huge band are clamped (counted as `clamped`).
    """

    def __init__(self, config: RemoteReferenceConfig, clock: Callable[[], float] = time.monotonic):
        self.config = config
        self._clock = clock
        self._latest: tuple[float, float] | None = None  # (value, receive time): one atomic store
        self._out = config.safe
        self._t_out: float | None = None
        self._stale = True
        span = config.max - config.min
        self._huge_lo = config.min - span
        self._huge_hi = config.max + span
        self._burst = max(10.0, config.max_msgs_per_s * 0.1)
        self._tokens = self._burst
        self._t_bucket: float | None = None
        self.received = 0
        self.accepted = 0
        self.clamped = 0
        self.garbage = 0
        self.nonfinite = 0
        self.huge = 0
        self.flood = 0
        self.disabled = 0
        self.deadman_trips = 0

    # -- receive side (Zenoh thread) -------------------------------------------------------
    def feed(self, payload: bytes | str | float, now: float | None = None) -> bool:
        """Validate one message; True if it became the new target."""
        now = self._clock() if now is None else now
        self.received += 1
        if not self.config.enabled:
            self.disabled += 1
            return False
        # token bucket: refill at max_msgs_per_s, burst self._burst
        if self._t_bucket is not None:
            self._tokens = min(
                self._burst, self._tokens + (now - self._t_bucket) * self.config.max_msgs_per_s
            )
        self._t_bucket = now
        if self._tokens < 1.0:
            self.flood += 1
            return False
        self._tokens -= 1.0
        v = self._parse(payload)
        if v is None:
            return False
        c = self.config
        if v < c.min or v > c.max:
            self.clamped += 1
            v = c.min if v < c.min else c.max
        self._latest = (v, now)
        self.accepted += 1
        return True

    def _parse(self, payload: bytes | str | float) -> float | None:
        if isinstance(payload, bool):
            self.garbage += 1
            return None
        if isinstance(payload, (int, float)):
            obj: Any = payload
        else:
            if len(payload) > 256:
                self.garbage += 1
                return None
            try:
                text = (
                    payload.decode("utf-8")
                    if isinstance(payload, (bytes, bytearray, memoryview))
                    else payload
                )
                obj = json.loads(text)
            except (ValueError, UnicodeDecodeError, TypeError):
                self.garbage += 1
                return None
        if isinstance(obj, dict):
            if "schema" in obj and obj["schema"] != REFERENCE:
                self.garbage += 1
                return None
            obj = obj.get("value")
        if isinstance(obj, bool) or not isinstance(obj, (int, float)):
            self.garbage += 1
            return None
        v = float(obj)
        if not math.isfinite(v):
            self.nonfinite += 1
            return None
        if v < self._huge_lo or v > self._huge_hi:
            self.huge += 1
            return None
        return v

    # -- loop side -------------------------------------------------------------------------
    def value(self, now: float) -> float:
        """The reference for this cycle: latest accepted value, slew-limited, deadman applied."""
        c = self.config
        if not c.enabled:
            return c.safe
        latest = self._latest
        if latest is not None and now - latest[1] <= c.deadman_ms * 1e-3:
            target = latest[0]
            self._stale = False
        else:
            if not self._stale:
                self.deadman_trips += 1
            self._stale = True
            target = c.safe
        t_prev = self._t_out
        self._t_out = now
        if t_prev is None:
            return self._out
        step = c.max_rate * max(0.0, now - t_prev)
        d = target - self._out
        self._out = target if abs(d) <= step else self._out + math.copysign(step, d)
        return self._out

    def latest(self) -> tuple[float, float] | None:
        """(value, receive time on `clock`) of the newest accepted message, or None: the raw
        validated, clamped input, before slew limit and deadman (for a consumer with its own
        shaping, e.g. the joystick feed)."""
        return self._latest

    def restart(self, value: float | None = None) -> None:
        """Start the output again from `value` (clamped to [min, max]; default: `safe`), e.g.
        the measured position when the axis enters RUNNING, so the output makes no step."""
        c = self.config
        v = c.safe if value is None or not math.isfinite(value) else min(max(float(value), c.min), c.max)
        self._out = v
        self._t_out = None

    @property
    def active(self) -> bool:
        """True while fresh messages drive the reference (False: the deadman holds it at safe)."""
        return not self._stale

    @property
    def counters(self) -> dict[str, Any]:
        return {
            "enabled": self.config.enabled,
            "active": self.active,
            "received": self.received,
            "accepted": self.accepted,
            "clamped": self.clamped,
            "garbage": self.garbage,
            "nonfinite": self.nonfinite,
            "huge": self.huge,
            "flood": self.flood,
            "disabled": self.disabled,
            "deadman_trips": self.deadman_trips,
        }


# -- the Zenoh sink --------------------------------------------------------------------------
