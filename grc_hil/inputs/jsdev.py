"""Linux joystick API source (`/dev/input/jsN`, linux/joystick.h).

The device delivers 8-byte records, native endianness (little-endian on x86/ARM):

    struct js_event { __u32 time; /* ms */  __s16 value;  __u8 type;  __u8 number; };

type: JS_EVENT_BUTTON 0x01, JS_EVENT_AXIS 0x02, ORed with JS_EVENT_INIT 0x80 for the
synthetic events the driver sends on open to report the initial state. Axis values are
-32767..32767, button values 0/1. The same records, concatenated, are the raw session
file format (see `session.py`).
"""

from __future__ import annotations

import errno
import os
import struct
from dataclasses import dataclass

from grc_hil.errors import InputError
from grc_hil.inputs.base import InputHealth, JoystickSource, JoystickState

JS_EVENT_BUTTON = 0x01
JS_EVENT_AXIS = 0x02
JS_EVENT_INIT = 0x80
JS_EVENT = struct.Struct("<IhBB")
RECORD = JS_EVENT.size  # 8
AXIS_FULL_SCALE = 32767.0
MAX_AXES = 64  # ABS_CNT in the kernel: no joystick has more
MAX_BUTTONS = 256  # the record's number field is one byte


@dataclass(slots=True, frozen=True)
class JsEvent:
    time_ms: int
    value: int
    type: int
    number: int

    @property
    def init(self) -> bool:
        return bool(self.type & JS_EVENT_INIT)

    @property
    def kind(self) -> int:
        return self.type & ~JS_EVENT_INIT

    def pack(self) -> bytes:
        return JS_EVENT.pack(self.time_ms & 0xFFFFFFFF, self.value, self.type, self.number)


def encode(time_ms: int, value: int, type_: int, number: int) -> bytes:
    """One js_event record (for tests, recordings and simulators)."""
    return JS_EVENT.pack(time_ms & 0xFFFFFFFF, value, type_, number)


class JsEventParser:
    """Turns a byte stream of js_event records into axis/button state.

    Reads may end inside a record (a pipe, a short read): the tail is kept and completed
    by the next `feed`. Records with an unknown type or an out-of-range value/number are
    counted and ignored, never applied, so garbage cannot move an axis.
    """

    def __init__(self, health: InputHealth | None = None):
        self.health = health or InputHealth()
        self.axes: list[float] = []
        self.buttons: list[bool] = []
        self._rest = b""
        self.records = 0  # complete records seen (valid or not)

    @property
    def pending(self) -> int:
        """Bytes of an incomplete record waiting for the rest."""
        return len(self._rest)

    def feed(self, data: bytes) -> list[JsEvent]:
        """Consume bytes; apply and return the valid events they complete."""
        buf = self._rest + data
        n = len(buf) - len(buf) % RECORD
        self._rest = buf[n:]
        out = []
        for off in range(0, n, RECORD):
            self.records += 1
            ev = JsEvent(*JS_EVENT.unpack_from(buf, off))
            if self.apply(ev):
                out.append(ev)
        return out

    def apply(self, ev: JsEvent) -> bool:
        h = self.health
        if ev.kind == JS_EVENT_AXIS:
            # -32768 is legal s16 but outside the driver's range: out of range, not clipped
            if ev.number >= MAX_AXES or ev.value < -32767:
                h.out_of_range += 1
                return False
            _grow(self.axes, ev.number, 0.0)
            self.axes[ev.number] = ev.value / AXIS_FULL_SCALE
        elif ev.kind == JS_EVENT_BUTTON:
            if ev.number >= MAX_BUTTONS or ev.value not in (0, 1):
                h.out_of_range += 1
                return False
            _grow(self.buttons, ev.number, False)
            self.buttons[ev.number] = bool(ev.value)
        else:
            h.unknown_types += 1
            return False
        h.events += 1
        return True

    def state(self, stamp: float) -> JoystickState:
        return JoystickState(tuple(self.axes), tuple(self.buttons), stamp)


def _grow(lst: list, index: int, fill) -> None:
    if index >= len(lst):
        lst.extend([fill] * (index + 1 - len(lst)))


class JsDeviceSource(JoystickSource):
    """A `/dev/input/jsN` device (or any file descriptor carrying js_event records,
    e.g. a pipe), read without blocking.

    js devices only report changes, so a stick held still is silent: the state counts as
    fresh while the device is open and healthy. A read error (ENODEV: unplugged) or
    end-of-file (a pipe's writer went away) freezes the stamp, so the deadman trips;
    the device path is reopened every `reopen_s` and the driver's init events restore
    the state.
    """

    name = "js"

    def __init__(
        self, device: str | None = None, *, fd: int | None = None, reopen_s: float = 0.5, max_reads: int = 64
    ):
        if (device is None) == (fd is None):
            raise ValueError("give exactly one of device or fd")
        self.device = device
        self.health = InputHealth()
        self.parser = JsEventParser(self.health)
        self.reopen_s = reopen_s
        self.max_reads = max_reads
        self._fd: int | None = fd
        self._owns_fd = fd is None
        self._stamp: float | None = None
        self._next_open = 0.0
        self._seen = False
        if fd is not None:
            os.set_blocking(fd, False)
        elif device is not None:
            try:
                self._fd = os.open(device, os.O_RDONLY | os.O_NONBLOCK)
            except OSError as exc:
                raise InputError(
                    f"{device}: cannot open joystick device: {exc.strerror}{_permission_hint(exc)}"
                ) from None

    def poll(self, now: float) -> JoystickState | None:
        if self._fd is None:
            self._try_reopen(now)
        if self._fd is not None and self._drain():
            self._stamp = now
        if self._stamp is None or not self._seen:
            return None
        return self.parser.state(self._stamp)

    def _drain(self) -> bool:
        """Read what is there; False if the device is gone."""
        fd = self._fd
        if fd is None:
            return False
        for _ in range(self.max_reads):
            try:
                data = os.read(fd, RECORD * 64)
            except BlockingIOError:
                return True
            except InterruptedError:
                continue
            except OSError as exc:
                self.health.errors += 1
                self._lost(exc.errno or 0)
                return False
            if not data:  # EOF: the writer of a pipe closed, a file ended
                self._lost(0)
                return False
            if self.parser.feed(data):
                self._seen = True
        return True

    def _lost(self, err: int) -> None:
        self.health.extra["lost"] = self.health.extra.get("lost", 0) + 1
        self.health.extra["last_errno"] = errno.errorcode.get(err, str(err)) if err else "EOF"
        if self._owns_fd and self._fd is not None:
            os.close(self._fd)
        self._fd = None  # a borrowed fd (pipe) is left to its owner to close

    def _try_reopen(self, now: float) -> None:
        if not self._owns_fd or self.device is None or now < self._next_open:
            return
        self._next_open = now + self.reopen_s
        try:
            self._fd = os.open(self.device, os.O_RDONLY | os.O_NONBLOCK)
        except OSError:
            return
        # A fresh open replays the init events: start from a clean state.
        self.parser = JsEventParser(self.health)
        self._seen = False

    def close(self) -> None:
        if self._fd is not None and self._owns_fd:
            try:
                os.close(self._fd)
            except OSError:
                pass
        self._fd = None


def _permission_hint(exc: OSError) -> str:
    if exc.errno in (errno.EACCES, errno.EPERM):
        return " (add the service user to the 'input' group, or install a udev rule)"
    return ""
