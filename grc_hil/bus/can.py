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

The hot path: each received message is compiled into a plan of the signals it must decode
(by default all; after ``select_signals`` only those plus counters, CRCs and fault codes),
each with its preallocated :class:`~grc_hil.bus.base.Sample` slot that is updated in place.
``read`` returns the same mapping every cycle (see :class:`~grc_hil.bus.base.Bus`). An empty
python-can ``virtual`` queue is seen without python-can's ``queue.Empty`` round trip (its
queue is drained directly when the bus has no filters); other interfaces use
``recv(timeout=0)``.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import can
import cantools
from can.interfaces.virtual import VirtualBus

from grc_hil.bus.base import Bus, DeviceBus, Health, MultiTurn, Sample, wrap
from grc_hil.errors import ConfigError, InputError
from grc_hil.files import read_text

log = logging.getLogger(__name__)

#: keys of a CAN bus spec this driver consumes; every other key goes to ``can.Bus``
OWN_KEYS = ("dbc", "id_offset", "node", "max_frames", "send_timeout", "brs", "kind", "interface")

_FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


class _Sig:
    """One DBC signal, compiled for the hot path."""

    __slots__ = (
        "counter",
        "crc",
        "fault",
        "hi",
        "initial",
        "lo",
        "modulo",
        "na",
        "name",
        "period",
        "tol",
        "unwrap",
    )

    def __init__(self, s):
        self.name = s.name
        self.counter = s.name.endswith("_counter")
        self.crc = s.name.endswith("_crc")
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


def _slow_decoder(m: Any) -> Callable[[Any], dict]:
    """cantools' own decoder, for messages the fast codec does not take."""

    def decode(data: Any) -> dict:
        return m.decode(bytes(data), decode_choices=False)

    return decode


def _slow_encoder(m: Any) -> Callable[[dict], bytes]:
    def encode(values: dict) -> bytes:
        return m.encode(values, scaling=True, strict=False)

    return encode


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


def _is_kept(sig: _Sig) -> bool:
    """Signals decoded whatever the selection: counters, CRCs and fault codes."""
    return sig.counter or sig.fault or sig.name.endswith("_crc")


class _Msg:
    """One DBC message, compiled: its signals, rolling counter, and the receive and send
    plans of the hot path.

    ``rx``: one tuple per value signal to decode, ``(name, start, mask, sign, scale,
    offset, lo, hi, sig, slot)``: bit position and width (fast codec only), the in-range
    test [min − tol, max + tol], and the preallocated Sample the value goes into.
    ``tx``: one tuple per value signal to encode, ``(name, start, mask, rmin, rmax, scale,
    offset, lo, hi, sig)``. Messages the fast codec cannot carry decode through cantools
    into a dict (``fast`` is None) and take the same plan by name.
    """

    __slots__ = (
        "cfield",
        "cmod",
        "cname",
        "counter",
        "counters",
        "crc_byte",
        "crc_name",
        "crc_seed",
        "decode",
        "encode",
        "extended",
        "fast",
        "faults",
        "fd",
        "frame",
        "heartbeat",
        "key",
        "last_counter",
        "length",
        "m",
        "name",
        "names",
        "rx",
        "sigs",
        "tx",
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
        self.key = _key(self.wire_id, self.extended)
        self.fd = fd or m.is_fd
        self.sigs = [_Sig(s) for s in m.signals]
        self.values = [s for s in self.sigs if not s.counter and not s.crc]
        self.counters = [s for s in self.sigs if s.counter]
        # E2E: a `*_crc` signal, one byte-aligned little-endian byte: CRC-8 (SAE J1850, as
        # AUTOSAR E2E profile 1) over the wire ID and every other payload byte
        crcs = [s for s in m.signals if s.name.endswith("_crc")]
        self.crc_byte: int | None = None
        self.crc_name: str | None = None
        self.crc_seed = 0
        if crcs:
            s = crcs[0]
            if (
                len(crcs) > 1
                or s.length != 8
                or s.start % 8
                or s.byte_order != "little_endian"
                or s.is_signed
            ):
                raise ValueError(
                    f"{m.name}: a *_crc signal is one unsigned, byte-aligned, little-endian byte"
                )
            self.crc_byte, self.crc_name = s.start // 8, s.name
            self.crc_seed = crc8_update(CRC8_INIT, self.wire_id.to_bytes(4, "little"))
        self.counter = 0
        self.last_counter: int | None = None
        self.names = tuple(s.name for s in self.values)
        # (name, min - tol, max + tol, sig): the in-range test of the hot path
        self.vfast = tuple((s.name, s.lo - s.tol, s.hi + s.tol, s) for s in self.values)
        self.faults = tuple(s.name for s in self.values if s.fault)
        c = self.counters[0] if self.counters else None
        self.cname: str | None = c.name if c else None
        self.cmod: int = c.modulo if c else 1
        self.frame: can.Message | None = None
        hb = m.dbc.attributes.get("GrcHeartbeat") if m.dbc is not None else None
        self.heartbeat = bool(hb and hb.value)
        self.fast: _FastCodec | None = None
        self.decode: Callable[[Any], dict]
        self.encode: Callable[[dict], bytes]
        if _FastCodec.eligible(m):
            fc = self.fast = _FastCodec(m)
            self.decode, self.encode = fc.decode, fc.encode
        else:
            self.decode = _slow_decoder(m)
            self.encode = _slow_encoder(m)
        fields: dict[str, tuple[Any, ...]] = {f[0]: f for f in self.fast.fields} if self.fast else {}
        # the counter as (start, mask, sign, scale, offset), fast codec only; else ()
        self.cfield: tuple[Any, ...] = ()
        if self.cname is not None and self.fast is not None:
            _, start, mask, sign, scale, offset, _, _ = fields[self.cname]
            self.cfield = (start, mask, sign, scale, offset)
        tx = []
        for name, lo, hi, sig in self.vfast:
            _, start, mask, _, scale, offset, rmin, rmax = fields.get(name, (name, 0, 0, 0, 1.0, 0.0, 0, 0))
            tx.append((name, start, mask, rmin, rmax, scale, offset, lo, hi, sig))
        self.tx = tuple(tx)
        self.rx: tuple = ()

    def plan_rx(self, wanted: frozenset[str] | None, slots: dict[str, Sample]) -> None:
        """The receive plan: every value signal (wanted None), or those in ``wanted`` plus
        the ones always kept (fault codes; counters are decoded on their own)."""
        fields: dict[str, tuple[Any, ...]] = {f[0]: f for f in self.fast.fields} if self.fast else {}
        rx = []
        for name, lo, hi, sig in self.vfast:
            if wanted is not None and name not in wanted and not _is_kept(sig):
                continue
            slot = slots.get(name)
            if slot is None:
                slot = slots[name] = Sample(math.nan, -math.inf)
            _, start, mask, sign, scale, offset, _, _ = fields.get(name, (name, 0, 0, 0, 1.0, 0.0, 0, 0))
            rx.append((name, start, mask, sign, scale, offset, lo, hi, sig, slot))
        self.rx = tuple(rx)


CRC8_INIT = 0xFF
_CRC8_TABLE = []
for _b in range(256):
    _c = _b
    for _ in range(8):
        _c = ((_c << 1) ^ 0x1D) & 0xFF if _c & 0x80 else (_c << 1) & 0xFF
    _CRC8_TABLE.append(_c)
CRC8_TABLE = bytes(_CRC8_TABLE)


def crc8_update(crc: int, data) -> int:
    """CRC-8 SAE J1850 (poly 0x1D), the state after ``data`` (init 0xFF, final XOR 0xFF
    applied by the caller): AUTOSAR E2E profile 1's CRC."""
    t = CRC8_TABLE
    for b in data:
        crc = t[crc ^ b]
    return crc


def e2e_crc(wire_id: int, payload: bytes, crc_byte: int) -> int:
    """The E2E CRC of a frame: over the 4-byte little-endian wire ID and every payload byte
    but the CRC's own."""
    crc = crc8_update(CRC8_INIT, wire_id.to_bytes(4, "little"))
    crc = crc8_update(crc8_update(crc, payload[:crc_byte]), payload[crc_byte + 1 :])
    return crc ^ 0xFF


def _with_crc(mm, payload: bytes) -> bytes:
    cb = mm.crc_byte
    if cb is None:
        return payload
    crc = crc8_update(crc8_update(mm.crc_seed, payload[:cb]), payload[cb + 1 :]) ^ 0xFF
    return payload[:cb] + bytes((crc,)) + payload[cb + 1 :]


def _key(arbitration_id: int, extended: bool) -> int:
    """One int per (ID, frame format): standard IDs as they are, extended ones with bit 30 set."""
    return arbitration_id | 0x40000000 if extended else arbitration_id


def _receiver(bus: can.BusABC) -> Callable[[], can.Message | None]:
    """``recv(timeout=0)`` of one bus, returning None when nothing is queued.

    python-can's ``virtual`` bus keeps the frames sent to it in a ``queue.Queue``; its
    ``recv(timeout=0)`` raises and catches ``queue.Empty`` on every empty read. Without
    filters (which ``recv`` would apply) this reads that queue's deque directly: this
    receiver is its only consumer, and deque operations are atomic.
    """
    if isinstance(bus, VirtualBus) and not bus.filters:
        dq = bus.queue.queue
        pop = dq.popleft

        def recv0():
            return pop() if dq else None

        return recv0
    recv = bus.recv
    return lambda: recv(timeout=0)


def _lockstep_sender(bus: can.BusABC) -> Callable[..., None] | None:
    """``send`` of a python-can ``virtual`` bus for a lockstep simulation, or None.

    Delivers what `VirtualBus.send` delivers (to every other bus on the channel its own
    Message: the same fields, a fresh ``bytearray`` of the data, stamped with ``time.time()``
    unless timestamps are preserved, ``channel`` the channel's ID, ``is_rx`` set) without
    `VirtualBus.send`'s ``deepcopy`` and queue locking: one thread runs both sides, and the
    receivers are drivers draining their queue's deque directly (`_receiver`). None when a
    receiving queue is bounded or filtered (then `VirtualBus.send` is used).
    """
    if type(bus) is not VirtualBus:
        return None
    channel = bus.channel  # the channel's queue list (buses joining later are included)
    own, cid = bus.queue, bus.channel_id
    rx_own, preserve = bus.receive_own_messages, bus.preserve_timestamps
    Message, now = can.Message, time.time
    fallback = bus.send

    def send(msg: can.Message, timeout: float | None = None) -> None:
        if not bus._open:
            return fallback(msg, timeout)  # raises python-can's own error
        for q in channel:
            if q.maxsize:
                return fallback(msg, timeout)
        ts = msg.timestamp if preserve else now()
        d: Any = msg.data
        if d.__class__ is not bytes:
            d = bytes(d)  # Message turns bytes into a bytearray of its own
        aid, ext, rtr, err = msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame
        dlc, fd, brs, esi = msg.dlc, msg.is_fd, msg.bitrate_switch, msg.error_state_indicator
        for q in channel:
            if q is own and not rx_own:
                continue
            q.queue.append(Message(ts, aid, ext, rtr, err, cid, dlc, d, fd, q is not own, brs, esi))

    return send


def load_dbc(path: str):
    """A DBC file read through grc_hil.files (regular file, size, UTF-8), parsed strictly."""
    text = read_text(path, "DBC file")
    try:
        return cantools.database.load_string(text, database_format="dbc", strict=True)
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
            crc_errors=0,
            not_available=0,
            remote_frames=0,
            refused_commands=0,
            drain_limit_hits=0,
        )
        self._bus: can.BusABC | None = bus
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
        commands: list[Any] = []
        sensors: list[Any] = []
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
        try:
            self._tx = [_Msg(m, id_offset, fd) for m in tx]
            self._rx = {mm.key: mm for mm in (_Msg(m, id_offset, fd) for m in rx)}
        except ValueError as exc:
            raise ConfigError(source, "", str(exc)) from None
        self._recv = _receiver(bus)
        self._bus_send: Callable[..., None] | None = None  # lockstep(): the fast send
        #: one preallocated Sample per received signal, updated in place
        self._slots: dict[str, Sample] = {}
        for mm in self._rx.values():
            mm.plan_rx(None, self._slots)
        self._selected: frozenset[str] | None = None
        self._kept = frozenset(s.name for mm in self._rx.values() for s in mm.values if _is_kept(s))
        self._tx_by_signal: dict[str, list[_Msg]] = {}
        for mm in self._tx:
            for s in mm.values:
                self._tx_by_signal.setdefault(s.name, []).append(mm)
        self.signals_in = tuple(s.name for mm in self._rx.values() for s in mm.values)
        self.signals_out = tuple(self._tx_by_signal)
        #: what read() returns, every cycle the same object: the slots received so far
        self._samples: dict[str, Sample] = {}
        self._trace = None
        self._channel = channel

    def lockstep(self) -> bool:
        """Both ends of this bus run in this one thread, in lockstep (grc_hil.bus.
        open_lockstep_pair): a python-can ``virtual`` bus then sends without its per-frame
        deepcopy (`_lockstep_sender`; the frames received are the same). True when it does."""
        send = _lockstep_sender(self._bus) if self._bus is not None else None
        if send is None:
            return False
        self._bus_send = send
        return True

    def set_trace(self, trace) -> bool:
        self._trace = trace
        return True

    # -- receive ---------------------------------------------------------------------
    def select_signals(self, names: Iterable[str]) -> None:
        """Decode only these received signals from now on (the union over calls), plus the
        counters, CRCs and fault codes the driver itself needs. A name the bus does not
        receive is ignored."""
        sel = self._selected = (self._selected or frozenset()) | frozenset(names)
        for mm in self._rx.values():
            mm.plan_rx(sel, self._slots)
        for name in [n for n in self._samples if n not in sel and n not in self._kept]:
            del self._samples[name]

    def _accept(self, sig: _Sig, v: float) -> float | None:
        """Controller side: a value outside [min|max] is not taken (last good value kept)."""
        if not (sig.lo - sig.tol <= v <= sig.hi + sig.tol):  # also False for NaN
            self.health.out_of_range += 1
            return None
        return v

    def _drain(self, now: float) -> Mapping[str, Sample]:
        h = self.health
        x = h.extra
        recv = self._recv
        rx = self._rx
        samples = self._samples
        for _ in range(self._max_frames):
            try:
                msg = recv()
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
            aid = msg.arbitration_id
            mm = rx.get(aid | 0x40000000 if msg.is_extended_id else aid)
            if mm is None:
                h.unknown_ids += 1
                continue
            data = msg.data
            if len(data) != mm.length:
                h.decode_errors += 1
                continue
            cb = mm.crc_byte
            if (
                cb is not None
                and data[cb] != crc8_update(crc8_update(mm.crc_seed, data[:cb]), data[cb + 1 :]) ^ 0xFF
            ):
                # corrupted or not from the device: never decoded, a bus error
                x["crc_errors"] += 1
                h.decode_errors += 1
                continue
            fast = mm.fast
            if fast is not None:
                raw = int.from_bytes(data, "little")
                decoded = None
            else:
                try:
                    decoded = mm.decode(data)
                except Exception:  # cantools: DecodeError, ValueError, struct errors
                    h.decode_errors += 1
                    continue
            # integrity before any value is taken. Rolling counter: skips are lost frames, a
            # repeat is a frozen sender
            if mm.cname is not None:
                if decoded is None:
                    start, mask, sign, scale, offset = mm.cfield
                    r = (raw >> start) & mask
                    if sign and r & sign:
                        r -= sign << 1
                    c = int(r * scale + offset)
                else:
                    c = int(decoded[mm.cname])
                last = mm.last_counter
                mm.last_counter = c
                if last is None:
                    # the first frame: taken; its fault code only if a CRC vouches for it
                    in_sequence = cb is not None
                else:
                    step = (c - last) % mm.cmod
                    if step == 0:
                        # a frozen sender repeats its frame: its values are not fresh
                        x["counter_repeats"] += 1
                        continue
                    if step != 1:
                        # frames lost, or one that is not the device's: this one is not used
                        x["counter_skips"] += 1
                        continue
                    in_sequence = True
            else:
                in_sequence = True
            # values: in place into their slots
            for name, start, mask, sign, scale, offset, lo, hi, sig, slot in mm.rx:
                if decoded is None:
                    r = (raw >> start) & mask
                    if sign and r & sign:
                        r -= sign << 1
                    v = r * scale + offset
                else:
                    v = decoded[name]
                if not lo <= v <= hi:
                    if sig.na is not None and abs(v - sig.na) <= sig.tol:
                        x["not_available"] += 1
                        continue
                    v = self._accept(sig, float(v))
                    if v is None:
                        continue
                if sig.unwrap is not None:
                    v = sig.unwrap(v)
                slot.value = v
                slot.stamp = now
                samples[name] = slot
                if sig.fault and in_sequence:
                    # believed only from a frame whose counter (and CRC) hold
                    x["drive_fault"] = f"{name} {int(v):#06x}" if v else 0
        else:
            x["drain_limit_hits"] += 1
        return samples

    # -- send ------------------------------------------------------------------------
    def _encode_value(self, sig: _Sig, v) -> float | None:
        """Controller side: refuse (None) a non-finite value or one the DBC cannot carry."""
        if v is None:
            return sig.na if sig.na is not None else None
        v = float(v)
        if not math.isfinite(v) or not (sig.lo - sig.tol <= v <= sig.hi + sig.tol):
            return None
        return v

    def _payload(self, mm: _Msg, values) -> bytes | None:
        """One message's data from the values, or None when a value is refused."""
        if mm.fast is None:
            data = {}
            for name, lo, hi, sig in mm.vfast:
                v = values.get(name)
                if v is None or not lo <= v <= hi:  # the uncommon case; NaN fails the test
                    v = self._encode_value(sig, v)
                    if v is None:
                        return None
                data[name] = v
            if mm.cname is not None:
                data[mm.cname] = mm.counter % mm.cmod
            if mm.crc_name is not None:
                data[mm.crc_name] = 0
            try:
                return _with_crc(mm, mm.encode(data))
            except Exception:  # cantools: EncodeError, ValueError, struct errors
                return None
        acc = 0
        for name, start, mask, rmin, rmax, scale, offset, lo, hi, sig in mm.tx:
            v = values.get(name)
            if v is None or not lo <= v <= hi:
                v = self._encode_value(sig, v)
                if v is None:
                    return None
            r = round((v - offset) / scale)
            if r < rmin:
                r = rmin
            elif r > rmax:
                r = rmax
            acc |= (r & mask) << start
        if mm.cfield:
            start, mask, _, scale, offset = mm.cfield
            acc |= (round((mm.counter % mm.cmod - offset) / scale) & mask) << start
        if mm.crc_byte is not None:
            return _with_crc(mm, acc.to_bytes(mm.length, "little"))
        return acc.to_bytes(mm.length, "little")

    def _send(self, values: Mapping[str, float], now: float) -> None:
        h = self.health
        bus = self._bus
        if bus is None:
            raise InputError("CAN bus is closed")
        send = self._bus_send or bus.send
        for mm in self._tx:
            if not mm.heartbeat:
                for n in mm.names:
                    if n in values:
                        break
                else:
                    continue
            payload = self._payload(mm, values)
            if payload is None:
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
            frame.data = payload  # type: ignore[assignment]  # bytes on purpose, see above
            frame.dlc = len(payload)
            try:
                send(frame, timeout=self._send_timeout)
                h.frames_out += 1
                if self._trace is not None:
                    self._trace(self._sent_copy(frame))
            except (can.CanError, OSError, ValueError):
                # bus off, TX queue full, interface gone: counted, never raised to the loop
                h.send_errors += 1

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

    def command_names(self) -> frozenset[str] | None:
        return frozenset(n for mm in self._tx for n in mm.names)

    def read(self, now: float) -> Mapping[str, Sample]:
        return self._drain(now)

    def write(self, commands: Mapping[str, float], now: float) -> None:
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

    def read_commands(self, now: float) -> Mapping[str, Sample]:
        return self._drain(now)

    def write_sensors(self, values: Mapping[str, float], now: float) -> None:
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
