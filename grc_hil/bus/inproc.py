"""In-process seam: a controller side and a device side sharing two dicts.

No frames, no codec: the reference the real drivers are compared against, and the bus
`grc-hil sim --bus inproc` uses when frames are not the point. Each side reads the link's
dict itself (the same mapping every call), its Samples updated in place by the other side.
After `select_signals` the device side passes only the selected sensor signals, as a
frame driver decodes only those.
"""

from __future__ import annotations

from grc_hil.bus.base import Bus, DeviceBus, Health, Sample


class _Link:
    def __init__(self):
        self.commands: dict[str, Sample] = {}
        self.sensors: dict[str, Sample] = {}
        #: the sensor signals the controller side reads (`select_signals`, sorted); None: all
        self.selected: tuple[str, ...] | None = None


class _Side:
    """What both sides share: the link, their own health counters."""

    def __init__(self, link: _Link):
        self._link = link
        self.health = Health()


class InprocBus(_Side, Bus):
    def read(self, now):
        self.health.frames_in += 1
        return self._link.sensors

    def write(self, commands, now):
        self.health.frames_out += 1
        _put(self._link.commands, commands, commands, now)

    def select_signals(self, names):
        """From now on the device side passes only these sensor signals (the union over
        calls), as a frame driver decodes only them; the others are dropped here."""
        link = self._link
        sel = link.selected = tuple(sorted({*(link.selected or ()), *names}))
        for name in [n for n in link.sensors if n not in sel]:
            del link.sensors[name]


class InprocDevice(_Side, DeviceBus):
    def read_commands(self, now):
        self.health.frames_in += 1
        return self._link.commands

    def consumed_signals(self):
        return self._link.selected

    def write_sensors(self, values, now):
        self.health.frames_out += 1
        link = self._link
        sel = link.selected
        _put(link.sensors, values, values if sel is None else sel, now)


def _put(samples: dict[str, Sample], values, names, now: float) -> None:
    """`values` of `names` (those it has) into the link's Samples, in place (a Sample per
    name, created once)."""
    for k in names:
        try:
            v = values[k]
        except KeyError:
            continue
        if v.__class__ is not float:
            v = float(v)
        try:
            s = samples[k]
        except KeyError:
            samples[k] = Sample(v, now)
            continue
        s.value = v
        s.stamp = now


def pair() -> tuple[InprocBus, InprocDevice]:
    link = _Link()
    return InprocBus(link), InprocDevice(link)


# Named links let two sides opened separately (`open_bus("inproc:name=axis0", ...)` once
# per side) find each other inside one process, as two ends of one virtual CAN channel do.
_LINKS: dict[str, _Link] = {}


def link(name: str = "default") -> _Link:
    """The shared link of that name, created on first use."""
    return _LINKS.setdefault(name, _Link())


def release(name: str) -> None:
    """Forget a named link (the next `link(name)` starts empty)."""
    _LINKS.pop(name, None)
