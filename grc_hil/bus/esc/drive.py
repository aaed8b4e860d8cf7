"""The application behind an emulated ESC: a CiA 402 drive, and its device-side bus.

:class:`Cia402Application` is the drive's firmware on the PDI: it lays the process data out
from the PDO mapping the master configured through SDOs (0x1600/0x1A00 via 0x1C12/0x1C13),
copies SM2 into the object dictionary and runs the CiA 402 state machine on the
controlword (0x6040) and mode (0x6060) in OP, and fills SM3 from the dictionary
(statusword 0x6041, error code 0x603F, the sensors). Leaving OP with an error (the sync
manager watchdog) faults the drive (error code 0x8130); leaving OP on request disables it.

:class:`EscDevice` is the emulator's :class:`~grc_hil.bus.base.DeviceBus` on one slave:
``read_commands`` returns the commands the drive applies (safe values unless Operation
enabled in OP with the image's mode), ``write_sensors`` puts the plant's values into the
dictionary, scaled by the image (``drivers/cia402_*.yaml``).
"""

from __future__ import annotations

import math
import struct
import threading
from collections.abc import Mapping

from grc_hil.bus import cia402
from grc_hil.bus.base import DeviceBus, Health, Sample, wrap
from grc_hil.bus.esc import od as odm
from grc_hil.bus.esc.esc import (
    AL_OP,
    AL_SAFEOP,
    ALERR_INVALID_INPUT_CONFIG,
    ALERR_INVALID_OUTPUT_CONFIG,
    Application,
    Esc,
)


class Cia402Application(Application):
    def __init__(self, od: odm.ObjectDictionary, health: Health, lock: threading.Lock):
        self.od = od
        self.image = od.desc.image
        self.health = health
        self.lock = lock  # held by the segment while it processes a frame
        self.sm = cia402.DriveStateMachine()
        self._rx: tuple[struct.Struct, list] | None = None
        self._tx: tuple[struct.Struct, list] | None = None
        self.valid = 0  # SM2 buffers taken in OP
        self.mode = None
        self.in_op = False
        h = health.extra
        h.update(
            drive_state=self.sm.state,
            al_state="INIT",
            watchdog_trips=0,
            mode_mismatch=0,
            sensor_not_available=0,
        )

    def _layout(self, layout) -> tuple[struct.Struct, list] | None:
        fmt, keys = "<", []
        for idx, sub, bits in layout:
            if idx == 0:
                if bits % 8:
                    return None
                fmt += f"{bits // 8}x"
                continue
            e = self.od.entry(idx, sub)
            if isinstance(e, int) or e.bits != bits:
                return None
            fmt += odm.struct_code(e.dtype)
            keys.append(e)
        return struct.Struct(fmt), keys

    # -- Application ------------------------------------------------------------------------
    def configure(self, rx, tx) -> int:
        r, t = self._layout(rx), self._layout(tx)
        if r is None:
            return ALERR_INVALID_OUTPUT_CONFIG
        if t is None:
            return ALERR_INVALID_INPUT_CONFIG
        self._rx, self._tx = r, t
        return 0

    def outputs(self, data: bytes, state: int) -> None:
        if state != AL_OP or self._rx is None:
            return  # SAFE-OP: outputs are not valid yet
        st, keys = self._rx
        for e, v in zip(keys, st.unpack_from(data, 0)):
            e.value = v
        od = self.od
        if 0x6060 in od.objects:
            self.mode = od.get(0x6060)
        if 0x6040 in od.objects:
            self.sm.process(od.get(0x6040))
        self.valid += 1
        self.health.frames_in += 1
        self.health.extra["drive_state"] = self.sm.state

    def inputs(self) -> bytes:
        if self._tx is None:
            return b""
        od = self.od
        objs = od.objects
        if 0x6041 in objs:
            objs[0x6041].entries[0].value = self.sm.statusword()
        if 0x603F in objs:
            objs[0x603F].entries[0].value = self.sm.error_code
        if 0x6061 in objs:
            objs[0x6061].entries[0].value = self.mode if self.mode is not None else 0
        st, keys = self._tx
        self.health.frames_out += 1
        return st.pack(*[e.value for e in keys])

    def al_state_changed(self, old: int, new: int, code: int) -> None:
        from grc_hil.bus.esc.esc import AL_STATE_NAMES

        self.in_op = new == AL_OP
        self.health.extra["al_state"] = AL_STATE_NAMES.get(new, hex(new)) + (" + ERROR" if code else "")
        if old == AL_OP and new != AL_OP:
            if code:
                self.sm.fault(cia402.ERR_FIELDBUS)
                self.health.timeouts += 1
                self.health.extra["watchdog_trips"] += 1
            elif self.sm.state not in (cia402.FAULT, cia402.FAULT_REACTION):
                self.sm.process(cia402.CW_DISABLE_VOLTAGE)
        if new < AL_SAFEOP:
            self._rx = self._tx = None
        self.health.extra["drive_state"] = self.sm.state


class EscDevice(DeviceBus):
    """The emulator's side of one slave on a segment."""

    def __init__(self, esc: Esc, app: Cia402Application, segment):
        self.esc, self.app, self.segment = esc, app, segment
        self.health = app.health
        self.image = app.image
        self._outs = [e for e in self.image.out_signals]
        self._ins = [e for e in self.image.in_signals]
        self._stamp_count = -1
        self._stamp = 0.0
        self.signals_in, self.signals_out = self.image.commands, self.image.sensors

    @property
    def position(self) -> int:
        return self.segment.slaves.index(self.esc)

    def read_commands(self, now: float) -> dict[str, Sample]:
        app, od = self.app, self.esc.od
        with app.lock:
            if app.sm.state == cia402.FAULT_REACTION:
                app.sm.step()
            self.health.extra["drive_state"] = app.sm.state
            if app.valid != self._stamp_count:
                self._stamp_count = app.valid
                self._stamp = now
            active = (
                app.in_op
                and app.sm.enabled
                and (self.image.out_index("modes_of_operation") is None or app.mode == self.image.mode)
            )
            if app.in_op and app.sm.enabled and not active:
                self.health.extra["mode_mismatch"] += 1
            out = {}
            for e in self._outs:
                if active:
                    v = e.to_value(od.get(e.index, e.subindex))
                    if not math.isfinite(v):
                        self.health.out_of_range += 1
                        out[e.name] = Sample(e.safe, now)
                        continue
                    if not e.in_range(v):
                        self.health.out_of_range += 1  # applied clamped to the image range
                        v = min(max(v, e.lo), e.hi)
                    out[e.name] = Sample(v, self._stamp)
                else:
                    out[e.name] = Sample(e.safe, now)  # safe outputs are always current
            return out

    def write_sensors(self, values: Mapping[str, float], now: float) -> None:
        od = self.esc.od
        with self.app.lock:
            for e in self._ins:
                v = values.get(e.name)
                if v is not None:
                    v = float(v)
                    if e.period and math.isfinite(v):
                        v = wrap(v, e.lo, e.period)
                    if math.isfinite(v) and e.in_range(v):
                        od.set(e.index, e.subindex, e.to_raw(v))
                        continue
                    self.health.extra["sensor_not_available"] += 1
                od.set(e.index, e.subindex, e.na_raw if e.na_raw is not None else math.nan)

    def inject_fault(self, code: int = cia402.ERR_GENERIC) -> None:
        with self.app.lock:
            self.app.sm.fault(code)

    def close(self) -> None:
        self.segment.release(self)
