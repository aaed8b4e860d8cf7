"""Recorded joystick sessions: file formats, loading, replay and recording.

Two formats, told apart by content:

* JSON lines (`.jsonl`), schema `grc_hil.joystick_session/1`. Line 1 is a header
  `{"schema": "grc_hil.joystick_session/1", "axes": N, "buttons": M, "rate_hz": R?,
  "device": "...", "note": "...", "mapping": {axis, invert, enable_button, dead_band, expo}}`
  (rate_hz, device, note, mapping optional; mapping: the wiring `sim --joystick` uses when the
  profile has no joystick shaping). Every further line
  is a full snapshot `{"t": s, "axes": [N numbers in -1..1], "buttons": [M of 0/1]}` with
  t in seconds from the start, non-decreasing; optional `"status": "ok" | "error" |
  "not_available"` (one for all axes, or a list with one per axis) and `"lost": true`
  (the device went silent from t until the next line: the deadman's stale-input path).
  Blank lines are ignored.
* Raw js_event records: the bytes a `/dev/input/jsN` device delivers, 8 bytes each
  (u32 time ms, s16 value, u8 type, u8 number; little-endian). Times come from the
  records (relative to the first; u32 wrap-around handled).

Any other content (a short tail record, an unknown event type, a value out of range, NaN,
time running backwards, a bad header) is a `ConfigError` naming the file, the line or
record number and what is wrong.
"""

from __future__ import annotations

import bisect
import json
import math
import os
from dataclasses import dataclass, field
from typing import TypeGuard

from grc_hil.errors import ConfigError
from grc_hil.files import MAX_DEPTH, decode_utf8, depth, read_bytes
from grc_hil.inputs.base import OK, STATUSES, InputHealth, JoystickSource, JoystickState
from grc_hil.inputs.jsdev import (
    AXIS_FULL_SCALE,
    JS_EVENT,
    JS_EVENT_AXIS,
    JS_EVENT_BUTTON,
    JS_EVENT_INIT,
    MAX_AXES,
    RECORD,
)

SCHEMA = "grc_hil.joystick_session/1"
MAX_SESSION_BYTES = 256 * 1024 * 1024  # a day at 100 Hz with a dozen axes
MAX_T_S = 1e6  # times, and any number in a session
_HEADER_KEYS = {"schema", "axes", "buttons", "rate_hz", "device", "note", "recorded", "seed", "mapping"}
# "mapping": how the recorded device is wired to a velocity reference, used by
# `sim --joystick` when the profile gives no joystick shaping of its own
_MAPPING_KEYS = {"axis", "invert", "enable_button", "dead_band", "expo"}
_EVENT_KEYS = {"t", "axes", "buttons", "status", "lost"}


@dataclass(slots=True, frozen=True)
class Snapshot:
    t: float
    axes: tuple[float, ...]
    buttons: tuple[bool, ...]
    status: tuple[str, ...] = ()
    lost: bool = False


@dataclass(slots=True)
class Session:
    path: str
    format: str  # "jsonl" or "js_event"
    n_axes: int
    n_buttons: int
    events: list[Snapshot]
    header: dict = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return self.events[-1].t if self.events else 0.0


def load_session(path: str | os.PathLike) -> Session:
    """Read a session file in either format (auto-detected)."""
    p = str(path)
    data = read_bytes(p, "joystick session file", limit=MAX_SESSION_BYTES)
    if not data.strip():
        raise ConfigError(p, "", "empty joystick session file")
    if data.lstrip(b"\xef\xbb\xbf \t\r\n")[:1] == b"{":
        sess = _load_jsonl(p, data)
    else:
        sess = _load_raw(p, data)
    if sess.duration > MAX_T_S:
        raise ConfigError(p, "", f"the session lasts {sess.duration:g} s, more than {MAX_T_S:g} s")
    return sess


def _no_constants(name):
    raise ValueError(f"{name} is not a number")


def _load_jsonl(p: str, data: bytes) -> Session:
    text = decode_utf8(data, p, "joystick session")
    header = None
    events: list[Snapshot] = []
    n_axes = n_buttons = 0
    last_t = -math.inf
    for lineno, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        where = f"line {lineno}"
        try:
            obj = json.loads(line, parse_constant=_no_constants)
        except ValueError as exc:
            raise ConfigError(p, where, f"not valid JSON: {exc}") from None
        except RecursionError:
            raise ConfigError(p, where, f"nested deeper than {MAX_DEPTH} levels") from None
        if depth(obj) > 2:  # a header's mapping and an event's lists are the deepest
            raise ConfigError(p, where, "nested deeper than a session line can be (2 levels)")
        if not isinstance(obj, dict):
            raise ConfigError(p, where, "expected a JSON object")
        if header is None:
            header = obj
            if obj.get("schema") != SCHEMA:
                raise ConfigError(
                    p, where, f'the header needs "schema": "{SCHEMA}", got {obj.get("schema")!r}'
                )
            unknown = set(obj) - _HEADER_KEYS
            if unknown:
                raise ConfigError(p, where, f"unknown header key(s): {', '.join(sorted(unknown))}")
            mp = obj.get("mapping")
            if mp is not None and (not isinstance(mp, dict) or set(mp) - _MAPPING_KEYS):
                raise ConfigError(
                    p,
                    f"{where}.mapping",
                    f"expected a mapping with keys from {', '.join(sorted(_MAPPING_KEYS))}, got {mp!r}",
                )
            n_axes = _count(p, where, obj, "axes", MAX_AXES)
            n_buttons = _count(p, where, obj, "buttons", 256)
            if "rate_hz" in obj and not (_is_num(obj["rate_hz"]) and 0 < obj["rate_hz"] <= 10_000):
                raise ConfigError(p, where, "rate_hz must be a number in (0, 10000]")
            continue
        unknown = set(obj) - _EVENT_KEYS
        if unknown:
            raise ConfigError(p, where, f"unknown key(s): {', '.join(sorted(unknown))}")
        t = obj.get("t")
        if not _is_num(t) or t < 0:
            raise ConfigError(p, where, f"t must be a number of seconds >= 0, got {t!r}")
        if t < last_t:
            raise ConfigError(p, where, f"t goes backwards ({t} after {last_t})")
        last_t = t
        lost = obj.get("lost", False)
        if not isinstance(lost, bool):
            raise ConfigError(p, where, "lost must be true or false")
        if lost and not events:
            raise ConfigError(p, where, 'a session cannot start with "lost"')
        if lost and set(obj) == {"t", "lost"}:
            prev = events[-1]
            events.append(Snapshot(float(t), prev.axes, prev.buttons, prev.status, True))
            continue
        axes = obj.get("axes")
        if not isinstance(axes, list) or len(axes) != n_axes:
            raise ConfigError(p, where, f"axes must be a list of {n_axes} numbers")
        for i, a in enumerate(axes):
            if not _is_num(a) or not -1.0 <= a <= 1.0:
                raise ConfigError(p, f"{where}: axes[{i}]", f"must be a number in -1..1, got {a!r}")
        buttons = obj.get("buttons", [0] * n_buttons)
        if not isinstance(buttons, list) or len(buttons) != n_buttons:
            raise ConfigError(p, where, f"buttons must be a list of {n_buttons} values 0/1")
        for i, b in enumerate(buttons):
            if b not in (0, 1) or isinstance(b, float):
                raise ConfigError(p, f"{where}: buttons[{i}]", f"must be 0, 1, true or false, got {b!r}")
        status = obj.get("status", OK)
        if isinstance(status, str):
            status = [status] * n_axes
        if not isinstance(status, list) or len(status) != n_axes or any(s not in STATUSES for s in status):
            raise ConfigError(
                p, where, f"status must be one of {', '.join(STATUSES)} or a list of {n_axes} of them"
            )
        events.append(
            Snapshot(
                float(t), tuple(float(a) for a in axes), tuple(bool(b) for b in buttons), tuple(status), lost
            )
        )
    if header is None:
        raise ConfigError(p, "line 1", "no header line")
    if not events:
        raise ConfigError(p, "", "the session has a header but no events")
    return Session(p, "jsonl", n_axes, n_buttons, events, header)


def _count(p, where, obj, key, limit) -> int:
    v = obj.get(key)
    if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v <= limit:
        raise ConfigError(p, where, f"header {key!r} must be an integer 0..{limit}, got {v!r}")
    return v


def _is_num(v: object) -> TypeGuard[float]:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and abs(v) <= MAX_T_S and math.isfinite(v)


def _load_raw(p: str, data: bytes) -> Session:
    if len(data) % RECORD:
        n = len(data) // RECORD + 1
        raise ConfigError(
            p,
            f"record {n}",
            f"incomplete js_event record: {len(data) % RECORD} of "
            f"{RECORD} bytes (file length {len(data)} is not a "
            f"multiple of {RECORD}; not a JSON lines session either)",
        )
    axes: list[float] = []
    buttons: list[bool] = []
    events: list[Snapshot] = []
    t0 = prev = None
    elapsed = 0
    for i, (time_ms, value, type_, number) in enumerate(JS_EVENT.iter_unpack(data), 1):
        where = f"record {i}"
        kind = type_ & ~JS_EVENT_INIT
        if kind == JS_EVENT_AXIS:
            if number >= MAX_AXES or value < -32767:
                raise ConfigError(p, where, f"axis {number} value {value} out of range")
            if number >= len(axes):
                axes.extend([0.0] * (number + 1 - len(axes)))
            axes[number] = value / AXIS_FULL_SCALE
        elif kind == JS_EVENT_BUTTON:
            if value not in (0, 1):
                raise ConfigError(p, where, f"button {number} value {value} is not 0 or 1")
            if number >= len(buttons):
                buttons.extend([False] * (number + 1 - len(buttons)))
            buttons[number] = bool(value)
        else:
            raise ConfigError(p, where, f"unknown js_event type 0x{type_:02x} (not a js_event record file?)")
        if t0 is None:
            t0 = prev = time_ms
        d = (time_ms - prev) & 0xFFFFFFFF
        if d >= 1 << 31:
            raise ConfigError(p, where, f"time goes backwards ({time_ms} ms after {prev} ms)")
        elapsed += d
        prev = time_ms
        events.append(Snapshot(elapsed / 1000.0, tuple(axes), tuple(buttons)))
    n_a, n_b = len(axes), len(buttons)
    # pad early snapshots (before the init events named every axis) to full width
    events = [
        Snapshot(e.t, e.axes + (0.0,) * (n_a - len(e.axes)), e.buttons + (False,) * (n_b - len(e.buttons)))
        for e in events
    ]
    return Session(p, "js_event", n_a, n_b, events, {"format": "js_event"})


class FileJoystickSource(JoystickSource):
    """Replays a session by the caller's clock (simulated time in `sim`: deterministic).

    Session time s = now − t0, with t0 the first poll's `now` unless given. The state is
    the last snapshot with t ≤ s; it is fresh (stamp = now) while the session lasts and
    not "lost"; after the last snapshot, or in a lost stretch, the stamp freezes so the
    deadman ramps the reference to zero.
    """

    name = "file"

    def __init__(self, path: str | os.PathLike | Session, t0: float | None = None):
        self.session = path if isinstance(path, Session) else load_session(path)
        self.health = InputHealth()
        self.t0 = t0
        self._times = [e.t for e in self.session.events]
        self._index = -1

    def poll(self, now: float) -> JoystickState | None:
        if self.t0 is None:
            self.t0 = now
        s = now - self.t0
        i = bisect.bisect_right(self._times, s) - 1
        if i < 0:
            return None
        if i != self._index:
            self.health.events += max(0, i - self._index)
            self._index = i
        ev = self.session.events[i]
        if ev.lost or (i == len(self._times) - 1 and s > ev.t):
            stamp = self.t0 + ev.t
        else:
            stamp = now
        return JoystickState(ev.axes, ev.buttons, stamp, ev.status)


def header(n_axes: int, n_buttons: int, **extra) -> dict:
    h = {"schema": SCHEMA, "axes": n_axes, "buttons": n_buttons}
    h.update({k: v for k, v in extra.items() if v is not None})
    return h


def snapshot_line(t: float, axes, buttons, status=None, lost: bool = False) -> str:
    obj = {
        "t": round(t, 6),
        "axes": [round(float(a), 5) for a in axes],
        "buttons": [1 if b else 0 for b in buttons],
    }
    if status and any(s != OK for s in status):
        obj["status"] = list(status) if len(set(status)) > 1 else status[0]
    if lost:
        obj["lost"] = True
    return json.dumps(obj, separators=(",", ":"))


def write_jsonl(path, hdr: dict, snapshots) -> None:
    """Write a session: header dict and an iterable of Snapshot."""
    with open(path, "w", encoding="utf-8") as f:
        f.write(json.dumps(hdr, separators=(",", ":")) + "\n")
        for s in snapshots:
            f.write(snapshot_line(s.t, s.axes, s.buttons, s.status, s.lost) + "\n")
