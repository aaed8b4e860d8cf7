"""CAN drivers on python-can, message layouts from a DBC file through cantools.

Which frames carry commands and which carry sensors is data: messages whose sender is the
controller node (``CONTROLLER`` unless the spec says ``node=...``) are commands, every other
message is a sensor message. DBC signal names are the canonical signal names, so values
flow without renaming; scaling, offset and the [min|max] range come from the DBC.

Conventions the shipped DBC files follow (documented in their comments):

* A signal whose name ends in ``_counter`` is a rolling counter. The sender increments it on
  every frame of that message; the receiver counts skips (lost frames) and repeats (a frozen
  sender: the frame's values are not taken, so their age keeps growing).
* The raw code just outside [min|max] (most negative for signed, all ones for unsigned) means
  *not available*: senders put it for missing or non-finite values, receivers never take it.
* ``GrcHeartbeat`` (message attribute) = 1: the device sends this message on every write.
* ``GrcPeriod`` (signal attribute): the device wraps the value into [min, min + period)
  before encoding (electrical angle).
* ``GrcFault`` (signal attribute) = 1: the device's fault code; a received nonzero value
  sets ``Health.extra['drive_fault']`` (the safety supervisor's device_fault trigger), a
  received 0 clears it. A device side that is not given the value sends 0 (no fault).

Receivers drain without blocking (``recv(timeout=0)``, at most ``max_frames`` per call) and
stamp each accepted value with the ``now`` passed in. Nothing received ever raises: wrong
DLC, undecodable data, unknown IDs, out-of-range values and error frames are counted in
:class:`~grc_hil.bus.base.Health`.
"""

from __future__ import annotations

import logging
import math
import time

import can
import cantools

from grc_hil.bus.base import Bus, DeviceBus, Health, MultiTurn, Sample, wrap
from grc_hil.errors import ConfigError, InputError

log = logging.getLogger(__name__)

#: keys of a CAN bus spec this driver consumes; every other key goes to ``can.Bus``
OWN_KEYS = ("dbc", "id_offset", "node", "max_frames", "send_timeout", "brs", "kind", "interface")

_FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


class _Sig:
    """One DBC signal, compiled for the hot path."""

    __slots__ = ("counter", "fault", "hi", "initial", "lo", "modulo", "na", "name", "period", "tol", "unwrap")

    def __init__(self, s):
        self.name = s.name
        self.counter = s.name.endswith("_counter")
        self.modulo = 1 << s.length
        if s.is_float:
            lo_raw, hi_raw = -math.inf, math.inf
            na = math.nan
        elif s.is_signed:
            lo_raw, hi_raw = -(1 << (s.length - 1)), (1 << (s.length - 1)) - 1
            na = lo_raw * s.scale + s.offset
        else:
            lo_raw, hi_raw = 0, (1 << s.length) - 1
            na = hi_raw * s.scale + s.offset
        rep_lo = min(lo_raw * s.scale, hi_raw * s.scale) + s.offset
        rep_hi = max(lo_raw * s.scale, hi_raw * s.scale) + s.offset
        self.lo = float(s.minimum) if s.minimum is not None else rep_lo
        self.hi = float(s.maximum) if s.maximum is not None else rep_hi
        # decoded raw*scale is not exact in binary floating point: half a step of slack
        self.tol = abs(s.scale) / 2 if not s.is_float else 0.0
        # the not-available code exists only if it lies outside [min|max]
        if s.is_float or self.lo - self.tol <= na <= self.hi + self.tol:
            self.na = math.nan if s.is_float else None
        else:
            self.na = na
        self.initial = s.initial
        period = 0.0
        attrs = s.dbc.attributes if s.dbc is not None else {}
        if "GrcPeriod" in attrs:
            period = float(attrs["GrcPeriod"].value or 0.0)
        # GrcMultiTurn: the sender wraps the value into [min, max), the receiver unwraps it
        self.unwrap = None
        if "GrcMultiTurn" in attrs and attrs["GrcMultiTurn"].value:
            period = self.hi - self.lo
            self.unwrap = MultiTurn(self.lo, period)
        self.period = period
        self.fault = bool("GrcFault" in attrs and attrs["GrcFault"].value)


class _FastCodec:
    """The DBC's little-endian integer signals as shifts and masks on one Python int.

    Same results as cantools (checked by the fuzz tests) at a fraction of the cost; other
    messages (big-endian, float or multiplexed signals) go through cantools.
    """

    __slots__ = ("fields", "length", "names")

    def __init__(self, m):
        self.length = m.length
        self.names = tuple(s.name for s in m.signals)
        f = []
        for s in m.signals:
            mask = (1 << s.length) - 1
            sign = (1 << (s.length - 1)) if s.is_signed else 0
            rmin, rmax = (-sign, sign - 1) if s.is_signed else (0, mask)
            f.append((s.name, s.start, mask, sign, float(s.scale), float(s.offset), rmin, rmax))
        self.fields = tuple(f)

    @staticmethod
    def eligible(m) -> bool:
        return not m.is_multiplexed() and all(
            s.byte_order == "little_endian" and not s.is_float and s.start + s.length <= 8 * m.length
            for s in m.signals
        )

    def decode(self, data) -> dict:
        raw = int.from_bytes(data, "little")
        out = {}
        for name, start, mask, sign, scale, offset, _, _ in self.fields:
            r = (raw >> start) & mask
            if sign and r & sign:
                r -= sign << 1
            out[name] = r * scale + offset
        return out

    def encode(self, values: dict) -> bytes:
        acc = 0
        for name, start, mask, _, scale, offset, rmin, rmax in self.fields:
            r = round((values[name] - offset) / scale)
            if r < rmin:
                r = rmin
            elif r > rmax:
                r = rmax
            acc |= (r & mask) << start
        return acc.to_bytes(self.length, "little")


class _Msg:
    __slots__ = (
        "cmod",
        "cname",
        "counter",
        "counters",
        "decode",
        "encode",
        "extended",
        "faults",
        "fd",
        "frame",
        "heartbeat",
        "last_counter",
        "length",
        "m",
        "name",
        "names",
        "sigs",
        "values",
        "vfast",
        "wire_id",
    )

    def __init__(self, m, offset: int, fd: bool):
        self.m = m
        self.name = m.name
        self.length = m.length
        self.wire_id = m.frame_id + offset
        self.extended = m.is_extended_frame
        self.fd = fd or m.is_fd
        self.sigs = [_Sig(s) for s in m.signals]
        self.values = [s for s in self.sigs if not s.counter]
        self.counters = [s for s in self.sigs if s.counter]
        self.counter = 0
        self.last_counter = None
        self.names = tuple(s.name for s in self.values)
        # (name, min - tol, max + tol, sig): the in-range test of the hot path
        self.vfast = tuple((s.name, s.lo - s.tol, s.hi + s.tol, s) for s in self.values)
        self.faults = tuple(s.name for s in self.values if s.fault)
        c = self.counters[0] if self.counters else None
        self.cname, self.cmod = (c.name, c.modulo) if c else (None, 1)
        self.frame = None
        hb = m.dbc.attributes.get("GrcHeartbeat") if m.dbc is not None else None
        self.heartbeat = bool(hb and hb.value)
        if _FastCodec.eligible(m):
            fc = _FastCodec(m)
            self.decode, self.encode = fc.decode, fc.encode
        else:
            self.decode = lambda data, _m=m: _m.decode(bytes(data), decode_choices=False)
            self.encode = lambda values, _m=m: _m.encode(values, scaling=True, strict=False)


def load_dbc(path: str):
    try:
        return cantools.database.load_file(path, strict=True)
    except FileNotFoundError:
        raise ConfigError(path, "", "DBC file not found") from None
    except OSError as exc:
        raise ConfigError(path, "", f"cannot read DBC file: {exc.strerror}") from None
    except Exception as exc:  # cantools raises several parser error types
        raise ConfigError(path, "", f"not a valid DBC file: {exc}") from None


class _CanEndpoint:
    """Shared machinery of both sides. ``role`` is "controller" or "device"."""

    role = "controller"

    def __init__(
        self,
        bus: can.BusABC,
        db,
        *,
        source: str = "dbc",
        id_offset: int = 0,
        node: str = "CONTROLLER",
        fd: bool = False,
        brs: bool = True,
        max_frames: int = 256,
        send_timeout: float = 0.0,
        own_bus: bool = True,
        channel=None,
    ):
        self.health = Health()
        self.health.extra.update(
            counter_skips=0,
            counter_repeats=0,
            not_available=0,
            remote_frames=0,
            refused_commands=0,
            drain_limit_hits=0,
        )
        self._bus = bus
        self._own_bus = own_bus
        self._brs = brs
        self._fd = fd
        self._max_frames = int(max_frames)
        self._send_timeout = send_timeout
        nodes = {n.name.lower(): n.name for n in db.nodes}
        if node.lower() not in nodes:
            raise ConfigError(
                source,
                "node",
                f"controller node {node!r} is not a node of the DBC (nodes: {sorted(nodes.values())})",
            )
        node = nodes[node.lower()]  # DBC node names are matched case-insensitively
        commands, sensors = [], []
        for m in db.messages:
            (commands if node in m.senders else sensors).append(m)
            if m.is_fd and not fd:
                raise ConfigError(source, m.name, "the DBC has CAN FD messages; open the bus with fd=true")
            if m.length > 8 and not (fd or m.is_fd):
                raise ConfigError(source, m.name, f"{m.length}-byte message needs CAN FD")
            limit = 0x1FFFFFFF if m.is_extended_frame else 0x7FF
            if not 0 <= m.frame_id + id_offset <= limit:
                raise ConfigError(
                    source,
                    "id_offset",
                    f"id_offset {id_offset:#x} moves {m.name} ({m.frame_id:#x}) outside the CAN ID range",
                )
        tx, rx = (commands, sensors) if self.role == "controller" else (sensors, commands)
        self._tx = [_Msg(m, id_offset, fd) for m in tx]
        self._rx = {(mm.wire_id, mm.extended): mm for mm in (_Msg(m, id_offset, fd) for m in rx)}
        self._tx_by_signal: dict[str, list[_Msg]] = {}
        for mm in self._tx:
            for s in mm.values:
                self._tx_by_signal.setdefault(s.name, []).append(mm)
        self.signals_in = tuple(s.name for mm in self._rx.values() for s in mm.values)
        self.signals_out = tuple(self._tx_by_signal)
        self._samples: dict[str, Sample] = {}
        self._trace = None
        self._channel = channel

    def set_trace(self, trace) -> bool:
        self._trace = trace
        return True

    # -- receive ---------------------------------------------------------------------
    def _accept(self, sig: _Sig, v: float) -> float | None:
        """Controller side: a value outside [min|max] is not taken (last good value kept)."""
        if not (sig.lo - sig.tol <= v <= sig.hi + sig.tol):  # also False for NaN
            self.health.out_of_range += 1
            return None
        return v

    def _drain(self, now: float) -> dict[str, Sample]:
        h = self.health
        x = h.extra
        recv = self._bus.recv
        rx = self._rx
        samples = self._samples
        for _ in range(self._max_frames):
            try:
                msg = recv(timeout=0)
            except (can.CanError, OSError, ValueError):
                h.error_frames += 1
                continue
            if msg is None:
                break
            h.frames_in += 1
            if self._trace is not None:
                self._trace(msg)
            if msg.is_error_frame:
                h.error_frames += 1
                continue
            if msg.is_remote_frame:
                x["remote_frames"] += 1
                continue
            mm = rx.get((msg.arbitration_id, msg.is_extended_id))
            if mm is None:
                h.unknown_ids += 1
                continue
            data = msg.data
            if len(data) != mm.length:
                h.decode_errors += 1
                continue
            try:
                decoded = mm.decode(data)
            except Exception:  # cantools: DecodeError, ValueError, struct errors
                h.decode_errors += 1
                continue
            if mm.cname is not None:
                c = int(decoded[mm.cname])
                last = mm.last_counter
                mm.last_counter = c
                if last is not None:
                    step = (c - last) % mm.cmod
                    if step == 0:
                        # a frozen sender repeats its frame: its values are not fresh
                        x["counter_repeats"] += 1
                        continue
                    if step != 1:
                        x["counter_skips"] += 1
            for name, lo, hi, sig in mm.vfast:
                v = decoded[name]
                if lo <= v <= hi:
                    samples[name] = Sample(v if sig.unwrap is None else sig.unwrap(v), now)
                elif sig.na is not None and abs(v - sig.na) <= sig.tol:
                    x["not_available"] += 1
                else:
                    v = self._accept(sig, float(v))
                    if v is not None:
                        samples[name] = Sample(v if sig.unwrap is None else sig.unwrap(v), now)
            for name in mm.faults:
                s = samples.get(name)
                if s is not None and s.stamp == now:
                    x["drive_fault"] = f"{name} {int(s.value):#06x}" if s.value else 0
        else:
            x["drain_limit_hits"] += 1
        return dict(samples)

    # -- send ------------------------------------------------------------------------
    def _encode_value(self, sig: _Sig, v) -> float | None:
        """Controller side: refuse (None) a non-finite value or one the DBC cannot carry."""
        if v is None:
            return sig.na if sig.na is not None else None
        v = float(v)
        if not math.isfinite(v) or not (sig.lo - sig.tol <= v <= sig.hi + sig.tol):
            return None
        return v

    def _send(self, values: dict[str, float], now: float) -> None:
        h = self.health
        send = self._bus.send
        for mm in self._tx:
            if not mm.heartbeat:
                for n in mm.names:
                    if n in values:
                        break
                else:
                    continue
            data = {}
            for name, lo, hi, sig in mm.vfast:
                v = values.get(name)
                if v is not None and lo <= v <= hi:  # the common case; NaN fails here
                    data[name] = v
                    continue
                v = self._encode_value(sig, v)
                if v is None:
                    break
                data[name] = v
            else:
                if mm.cname is not None:
                    data[mm.cname] = mm.counter % mm.cmod
                try:
                    payload = mm.encode(data)
                except Exception:
                    h.extra["refused_commands"] += 1
                    continue
                mm.counter += 1
                # one Message per DBC message, refilled: interfaces copy or serialise on send
                frame = mm.frame
                if frame is None:
                    frame = mm.frame = can.Message(
                        arbitration_id=mm.wire_id,
                        is_extended_id=mm.extended,
                        data=payload,
                        is_fd=mm.fd,
                        bitrate_switch=mm.fd and self._brs,
                        check=False,
                    )
                # immutable bytes: interfaces only read them, and the virtual bus's per-frame
                # deepcopy takes bytes as they are (a bytearray costs it a full reconstruct)
                frame.data = payload
                frame.dlc = len(payload)
                try:
                    send(frame, timeout=self._send_timeout)
                    h.frames_out += 1
                    if self._trace is not None:
                        self._trace(self._sent_copy(frame))
                except (can.CanError, OSError, ValueError):
                    # bus off, TX queue full, interface gone: counted, never raised to the loop
                    h.send_errors += 1
                continue
            h.extra["refused_commands"] += 1

    def _sent_copy(self, frame: can.Message) -> can.Message:
        """A frame as sent, for the trace: the driver refills its own Message objects."""
        return can.Message(
            timestamp=time.time(),
            arbitration_id=frame.arbitration_id,
            is_extended_id=frame.is_extended_id,
            data=frame.data,
            dlc=frame.dlc,
            is_fd=frame.is_fd,
            bitrate_switch=frame.bitrate_switch,
            is_rx=False,
            channel=self._channel,
            check=False,
        )

    def close(self) -> None:
        if self._own_bus and self._bus is not None:
            try:
                self._bus.shutdown()
            except Exception as exc:
                log.warning("self._bus.shutdown() failed: %s", exc)
            self._bus = None


class CanBus(_CanEndpoint, Bus):
    """Controller side: reads sensor messages, writes command messages."""

    role = "controller"

    def read(self, now: float) -> dict[str, Sample]:
        return self._drain(now)

    def write(self, commands: dict[str, float], now: float) -> None:
        self._send(commands, now)


class CanDevice(_CanEndpoint, DeviceBus):
    """Device side (drive, valve controller, emulator): reads commands, writes sensors.

    A command outside its DBC range is clamped to that range and counted (the device never
    applies it); a non-finite one is not taken. A sensor value it cannot carry (non-finite or
    outside the range) goes out as the not-available code and is counted; a signal not given
    goes out as that code too, or, where the DBC has none, as its start value (else 0).
    """

    role = "device"

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.health.extra["sensor_not_available"] = 0
        #: the device's fault-code signals (GrcFault), for the emulator to report into
        self.fault_signals = tuple(n for mm in self._tx for n in mm.faults)

    def _accept(self, sig: _Sig, v: float) -> float | None:
        if not math.isfinite(v):
            self.health.out_of_range += 1
            return None
        if v < sig.lo - sig.tol or v > sig.hi + sig.tol:
            self.health.out_of_range += 1
            return min(max(v, sig.lo), sig.hi)
        return v

    def _encode_value(self, sig: _Sig, v) -> float | None:
        if v is not None:
            v = float(v)
            if sig.period and math.isfinite(v):
                v = wrap(v, sig.lo, sig.period)
            if math.isfinite(v) and sig.lo - sig.tol <= v <= sig.hi + sig.tol:
                return v
            self.health.extra["sensor_not_available"] += 1
        elif sig.fault:
            return 0.0  # a device with nothing to report has no fault
        if sig.na is not None:
            return sig.na
        if sig.initial is not None:
            return float(sig.initial)
        # no code for "missing" in this DBC (e.g. a 2-bit J1939 status): the DBC default 0
        return min(max(0.0, sig.lo), sig.hi)

    def read_commands(self, now: float) -> dict[str, Sample]:
        return self._drain(now)

    def write_sensors(self, values: dict[str, float], now: float) -> None:
        self._send(values, now)


def open_can(opts: dict, dbc_path: str, side: str, source: str = "bus spec"):
    """Open a python-can bus from spec options and wrap it in CanBus or CanDevice."""
    interface = opts.get("interface")
    if not interface:
        raise ConfigError(
            source,
            "interface",
            "a CAN bus needs a python-can interface name (virtual, socketcan, pcan, kvaser, ...)",
        )
    if interface == "udp_multicast":
        raise ConfigError(
            source,
            "interface",
            "udp_multicast is not supported (it leaves the host); use virtual for in-process buses",
        )
    db = load_dbc(dbc_path)
    fd = bool(opts.get("fd", False)) or any(m.is_fd for m in db.messages)
    kwargs = {k: v for k, v in opts.items() if k not in OWN_KEYS}
    if fd:
        kwargs["fd"] = True
    try:
        offset = int(opts.get("id_offset", 0))
    except (TypeError, ValueError):
        raise ConfigError(source, "id_offset", f"not an integer: {opts.get('id_offset')!r}") from None
    try:
        raw = can.Bus(interface=interface, **kwargs)
    except (can.CanError, OSError, ValueError, TypeError, ImportError, NotImplementedError) as exc:
        ch = kwargs.get("channel")
        raise InputError(
            f"cannot open CAN interface {interface!r}"
            + (f" channel {ch!r}" if ch is not None else "")
            + f": {exc}"
        ) from None
    cls = CanBus if side == "controller" else CanDevice
    try:
        return cls(
            raw,
            db,
            source=dbc_path,
            id_offset=offset,
            node=str(opts.get("node", "CONTROLLER")),
            fd=fd,
            brs=bool(opts.get("brs", True)),
            max_frames=int(opts.get("max_frames", 256)),
            send_timeout=float(opts.get("send_timeout", 0.0)),
            channel=kwargs.get("channel"),
        )
    except BaseException:
        raw.shutdown()
        raise
