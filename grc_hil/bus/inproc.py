"""In-process seam: a controller side and a device side sharing two dicts.

No frames, no codec: the reference the real drivers are compared against, and the bus
`grc-hil sim --bus inproc` uses when frames are not the point.
"""

from __future__ import annotations

from grc_hil.bus.base import Bus, DeviceBus, Health, Sample


class _Link:
    def __init__(self):
        self.commands: dict[str, Sample] = {}
        self.sensors: dict[str, Sample] = {}


class InprocBus(Bus):
    def __init__(self, link: _Link):
        self._link = link
        self.health = Health()

    def read(self, now):
        self.health.frames_in += 1
        return dict(self._link.sensors)

    def write(self, commands, now):
        self.health.frames_out += 1
        for k, v in commands.items():
            self._link.commands[k] = Sample(float(v), now)


class InprocDevice(DeviceBus):
    def __init__(self, link: _Link):
        self._link = link
        self.health = Health()

    def read_commands(self, now):
        self.health.frames_in += 1
        return dict(self._link.commands)

    def write_sensors(self, values, now):
        self.health.frames_out += 1
        for k, v in values.items():
            self._link.sensors[k] = Sample(float(v), now)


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
