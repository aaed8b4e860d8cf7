"""evdev joystick source (`/dev/input/eventN`) through python-evdev (optional extra `evdev`).

Axes and buttons are numbered the way the kernel's joydev driver numbers them for the
matching `/dev/input/jsN`: absolute axes in ascending ABS code order, buttons (key codes
from BTN_MISC up) in ascending code order, so `axis:` and `enable_button:` mean the same
for both sources. Axis values are normalised with the device's absinfo range to [-1, 1].
"""

from __future__ import annotations

from grc_hil.errors import InputError
from grc_hil.inputs.base import InputHealth, JoystickSource, JoystickState

BTN_MISC = 0x100


def _import_evdev():
    try:
        import evdev
    except ImportError:
        raise InputError(
            "the evdev joystick source needs python-evdev: "
            "pip install 'grc-hil[evdev]' (or use kind: js with /dev/input/jsN)"
        ) from None
    return evdev


class EvdevSource(JoystickSource):
    """Non-blocking reads of one evdev device; event-driven like js (fresh while healthy)."""

    name = "evdev"

    def __init__(self, device: str):
        evdev = _import_evdev()
        self._ecodes = evdev.ecodes
        self.device = device
        self.health = InputHealth()
        try:
            self.dev = evdev.InputDevice(device)
        except OSError as exc:
            raise InputError(f"{device}: cannot open evdev device: {exc.strerror}") from None
        caps = self.dev.capabilities(absinfo=True)
        ec = evdev.ecodes
        self._abs: dict[int, tuple[int, float, float]] = {}  # code -> (index, centre, half-range)
        for i, (code, info) in enumerate(sorted(caps.get(ec.EV_ABS, []), key=lambda c: c[0])):
            half = (info.max - info.min) / 2.0 or 1.0
            self._abs[code] = (i, (info.max + info.min) / 2.0, half)
        keys = sorted(c for c in caps.get(ec.EV_KEY, []) if c >= BTN_MISC)
        self._keys = {code: i for i, code in enumerate(keys)}
        self.axes = [0.0] * len(self._abs)
        self.buttons = [False] * len(self._keys)
        for code, (i, centre, half) in self._abs.items():  # initial state, like JS_EVENT_INIT
            try:
                self.axes[i] = _clip((self.dev.absinfo(code).value - centre) / half)
            except OSError:
                pass
        try:
            for code in self.dev.active_keys():
                if code in self._keys:
                    self.buttons[self._keys[code]] = True
        except OSError:
            pass
        self._stamp: float | None = None
        self._gone = False

    def poll(self, now: float) -> JoystickState | None:
        if self._gone:
            return self._state()
        ec = self._ecodes
        try:
            for ev in self.dev.read():
                if ev.type == ec.EV_ABS and ev.code in self._abs:
                    i, centre, half = self._abs[ev.code]
                    self.axes[i] = _clip((ev.value - centre) / half)
                    self.health.events += 1
                elif ev.type == ec.EV_KEY and ev.code in self._keys:
                    self.buttons[self._keys[ev.code]] = ev.value != 0
                    self.health.events += 1
        except BlockingIOError:
            pass
        except OSError:  # ENODEV: unplugged; the stamp freezes so the deadman trips
            self.health.errors += 1
            self._gone = True
            return self._state()
        self._stamp = now
        return self._state()

    def _state(self) -> JoystickState | None:
        if self._stamp is None:
            return None
        return JoystickState(tuple(self.axes), tuple(self.buttons), self._stamp)

    def close(self) -> None:
        try:
            self.dev.close()
        except OSError:
            pass


def _clip(v: float) -> float:
    return max(-1.0, min(1.0, v))
