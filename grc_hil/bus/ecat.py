"""EtherCAT frames in UDP (port 34980 = 0x88A4): a master and an emulated CiA 402 slave.

Wire format (ETG.1000.4), all little-endian, carried as the UDP payload:

* frame header, 2 bytes: length of the datagrams (11 bits), reserved (1 bit), type (4 bits,
  1 = EtherCAT commands);
* datagrams, each: cmd (1), idx (1), address (4; the 32-bit logical address for LRD/LWR/LRW),
  len (2: 11 bits length, 3 reserved, C circulating, M more datagrams follow), irq (2),
  data (len bytes), working counter (2).

One LRW (cmd 12) datagram per cycle covers the slave's process image (``drivers/*.yaml``,
see :mod:`grc_hil.bus.image`): the master writes the outputs, the slave takes them and puts
its inputs into the same datagram, adding 1 to the working counter for the inputs it wrote
and 2 for the outputs it read (3 for one slave that does both). ``idx`` carries the cycle
counter mod 256: a reply with another idx is stale and discarded.

:class:`EcatUdpBus` is the master (controller side): ``write()`` sends the cycle's LRW,
``read()`` waits up to ``timeout_ms`` for its reply. :class:`EcatUdpSlave` is the emulated
slave (device side): a UDP server on 127.0.0.1 that answers each LRW, runs the CiA 402 state
machine and a fieldbus watchdog. It can be polled in the caller's thread (``serve_once``,
``serve_pending``; lockstep simulation) or serve from its own thread (``start``).
"""

from __future__ import annotations

import hmac
import logging
import math
import select
import socket
import struct
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from grc_hil.bus import cia402
from grc_hil.bus.base import Bus, DeviceBus, Health, MultiTurn, Sample, wrap
from grc_hil.bus.image import TYPES, ProcessImage
from grc_hil.errors import InputError

log = logging.getLogger(__name__)

PORT = 0x88A4  # 34980
NO_REPLY_LOG_S = 1.0  # a silent slave is named in the log once per this many seconds
FRAME_TYPE_PDU = 1
MAX_DATAGRAMS_LEN = 1498  # Ethernet payload 1500 minus the 2-byte frame header

CMD = {
    "NOP": 0,
    "APRD": 1,
    "APWR": 2,
    "APRW": 3,
    "FPRD": 4,
    "FPWR": 5,
    "FPRW": 6,
    "BRD": 7,
    "BWR": 8,
    "BRW": 9,
    "LRD": 10,
    "LWR": 11,
    "LRW": 12,
    "ARMW": 13,
    "FRMW": 14,
}
LRW = CMD["LRW"]

_DG_HDR = struct.Struct("<BBIHH")
_U16 = struct.Struct("<H")


class FrameError(ValueError):
    """A frame that is not a well-formed EtherCAT command frame. ``reason`` names the kind."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


@dataclass(slots=True)
class Datagram:
    cmd: int
    idx: int
    address: int
    data: bytes
    irq: int = 0
    wkc: int = 0
    circulating: bool = False


def encode_frame(datagrams: list[Datagram]) -> bytes:
    """EtherCAT frame (header + datagrams) as sent in the UDP payload."""
    parts = []
    n = len(datagrams)
    for i, d in enumerate(datagrams):
        ln = len(d.data)
        if ln > 0x7FF:
            raise ValueError("datagram data longer than 2047 bytes")
        lenf = ln | (0x4000 if d.circulating else 0) | (0x8000 if i < n - 1 else 0)
        parts.append(_DG_HDR.pack(d.cmd, d.idx & 0xFF, d.address & 0xFFFFFFFF, lenf, d.irq))
        parts.append(d.data)
        parts.append(_U16.pack(d.wkc & 0xFFFF))
    body = b"".join(parts)
    if len(body) > MAX_DATAGRAMS_LEN:
        raise ValueError(f"frame of {len(body)} bytes exceeds {MAX_DATAGRAMS_LEN}")
    return _U16.pack(len(body) | (FRAME_TYPE_PDU << 12)) + body


def decode_frame(buf: bytes) -> list[Datagram]:
    """Parse one frame; raise :class:`FrameError` for anything malformed (never else)."""
    n = len(buf)
    if n < 2:
        raise FrameError("truncated", f"{n} bytes, shorter than the frame header")
    if n - 2 > MAX_DATAGRAMS_LEN:
        raise FrameError("oversized", f"{n} bytes, longer than one EtherCAT frame")
    hdr = buf[0] | (buf[1] << 8)
    length, ftype = hdr & 0x7FF, hdr >> 12
    if ftype != FRAME_TYPE_PDU:
        raise FrameError("wrong_type", f"frame type {ftype}, expected 1 (EtherCAT commands)")
    if length > n - 2:
        raise FrameError("truncated", f"header says {length} bytes, {n - 2} present")
    if length < n - 2:
        raise FrameError("length", f"{n - 2 - length} bytes after the frame's {length}")
    pos, end = 2, 2 + length
    out = []
    while True:
        if pos + 12 > end:
            raise FrameError("truncated", "datagram header cut short")
        cmd, idx, adr, lenf, irq = _DG_HDR.unpack_from(buf, pos)
        dlen = lenf & 0x7FF
        if pos + 12 + dlen > end:
            raise FrameError("truncated", f"datagram of {dlen} data bytes cut short")
        data = bytes(buf[pos + 10 : pos + 10 + dlen])
        (wkc,) = _U16.unpack_from(buf, pos + 10 + dlen)
        out.append(Datagram(cmd, idx, adr, data, irq, wkc, bool(lenf & 0x4000)))
        pos += 12 + dlen
        if not lenf & 0x8000:
            break
    if pos != end:
        raise FrameError("length", f"{end - pos} bytes after the last datagram")
    return out


def _count_frame_error(h: Health, exc: FrameError) -> None:
    h.decode_errors += 1
    key = f"frame_{exc.reason}"
    h.extra[key] = h.extra.get(key, 0) + 1


TAG_LEN = 16  # HMAC-SHA256, truncated
TRAILER = struct.Struct("<Q16s")  # sequence number, tag: after the EtherCAT frame in the UDP payload
MIN_KEY = 16


def load_key(path: str) -> bytes:
    """The shared key of ``auth_key_file=PATH``: the file's bytes (at least 16; a hex text
    of at least 32 digits is decoded)."""
    from grc_hil.files import read_bytes

    raw = read_bytes(path, "ecat-udp key file", limit=4096).strip()
    try:
        key = bytes.fromhex(raw.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = raw
    if len(key) < MIN_KEY:
        raise InputError(f"{path}: an ecat-udp key needs at least {MIN_KEY} bytes, got {len(key)}")
    return key


def frame_tag(key: bytes, direction: bytes, seq: int, frame) -> bytes:
    """The frame's authentication tag: HMAC-SHA256 over direction (b"M" requests, b"S"
    replies), the 64-bit sequence number and the EtherCAT frame, truncated to 16 bytes."""
    return hmac.digest(key, direction + seq.to_bytes(8, "little") + bytes(frame), "sha256")[:TAG_LEN]


def _parse_master(text: str) -> tuple[str, int | None]:
    """``master=HOST`` or ``HOST:PORT`` of a slave: the one master it accepts."""
    host, _, port = str(text).partition(":")
    try:
        p = int(port) if port else None
    except ValueError:
        raise InputError(f"ecat-udp: master={text!r}: expected HOST or HOST:PORT") from None
    if p is not None and not 0 < p < 65536:
        raise InputError(f"ecat-udp: master={text!r}: port out of range")
    return _resolve_ipv4(host), p


def _resolve_ipv4(host: str) -> str:
    try:
        return str(socket.getaddrinfo(host, None, socket.AF_INET, socket.SOCK_DGRAM)[0][4][0])
    except (socket.gaierror, IndexError, UnicodeError) as exc:
        raise InputError(f"ecat-udp: cannot resolve host {host!r}: {exc}") from None


_FMAX = sys.float_info.max


def _bounds(e) -> tuple[float, float]:
    """An entry's in-range test [lo, hi] with half a step of slack; always finite, so that
    ``lo <= v <= hi`` is False for ±inf and NaN alike."""
    tol = abs(e.scale) / 2 if e.type != "f32" else 0.0
    return max(e.lo - tol, -_FMAX), min(e.hi + tol, _FMAX)


def _raw_range(e) -> tuple:
    _, _, rmin, rmax = TYPES[e.type]
    return rmin, rmax


class MasterCodec:
    """Master-side process image handling shared by the UDP and the pysoem masters.

    Compiled once: per output signal ``(position, name, lo, hi, scale, offset, rmin, rmax,
    is_float, safe_raw)`` with [lo, hi] the in-range test (half a step of slack), per input
    signal ``(position, name, na_raw, scale, offset, lo, hi, unwrap, slot)`` with its
    preallocated Sample. ``samples`` is the same dict every cycle, its Samples updated in
    place (see :class:`~grc_hil.bus.base.Bus`).
    """

    def __init__(self, image: ProcessImage, health: Health, seq: cia402.MasterSequencer):
        self.image, self.health, self.seq = image, health, seq
        self.samples: dict[str, Sample] = {}
        self._cw_i = image.out_index("controlword")
        self._mode_i = image.out_index("modes_of_operation")
        self._sw_i = image.in_index("statusword")
        self._err_i = image.in_index("error_code")
        self._outs: tuple[tuple[Any, ...], ...] = tuple(
            (
                image.outputs.index(e),
                e.name,
                *_bounds(e),
                e.scale,
                e.offset,
                *_raw_range(e),
                e.type == "f32",
                e.to_raw(e.safe),
            )
            for e in image.out_signals
        )
        self._ins: tuple[tuple[Any, ...], ...] = tuple(
            (
                image.inputs.index(e),
                e.name,
                e.na_raw,
                e.scale,
                e.offset,
                *_bounds(e),
                MultiTurn(e.lo, e.period) if e.multiturn else None,
                Sample(math.nan, -math.inf),
            )
            for e in image.in_signals
        )
        self._raw_out = [e.to_raw(e.safe) if e.signal else 0 for e in image.outputs]
        if self._mode_i is not None:
            self._raw_out[self._mode_i] = image.mode

    def raw_outputs(self, commands: Mapping[str, float]) -> list:
        """The output objects' raw values (a list reused every cycle): the sequencer's
        controlword; commands only in Operation enabled, else the safe values."""
        h = self.health
        raw = self._raw_out
        if self._cw_i is not None:
            raw[self._cw_i] = self.seq.controlword()
        enabled = self.seq.state == cia402.OPERATION_ENABLED
        for i, name, lo, hi, scale, offset, rmin, rmax, is_float, safe_raw in self._outs:
            v = commands.get(name)
            if v is None or not enabled:
                raw[i] = safe_raw
                continue
            if not lo <= v <= hi:  # also ±inf and NaN; anything but a number raises
                v = float(v)
                if not lo <= v <= hi:
                    h.extra["refused_commands"] += 1  # never encoded: the safe value goes instead
                    raw[i] = safe_raw
                    continue
            if is_float:
                raw[i] = float(v)
                continue
            r = round((v - offset) / scale)
            raw[i] = rmin if r < rmin else rmax if r > rmax else r
        return raw

    def outputs(self, commands: Mapping[str, float]) -> bytes:
        """Output image: the sequencer's controlword; commands only in Operation enabled."""
        return self.image.pack_outputs(self.raw_outputs(commands))

    def inputs(self, data, offset: int, now: float) -> None:
        """Take a valid input image: drive state into health.extra, values into samples."""
        h = self.health
        raw = self.image.unpack_inputs(data, offset)
        x = h.extra
        if self._err_i is not None:
            x["error_code"] = raw[self._err_i]
        if self._sw_i is not None:
            sw = raw[self._sw_i]
            st = self.seq.update(sw)
            x["statusword"] = sw
            x["drive_state"] = st
            x["enabled"] = st == cia402.OPERATION_ENABLED
            # the safety supervisor's device_fault trigger (safety.SafetyConfig.fault_keys)
            x["drive_fault"] = (
                f"{st} (error code {x.get('error_code') or 0:#06x})"
                if st in (cia402.FAULT, cia402.FAULT_REACTION)
                else 0
            )
        samples = self.samples
        for i, name, na_raw, scale, offset, lo, hi, unwrap, slot in self._ins:
            r = raw[i]
            if r == na_raw:
                x["not_available"] += 1
                continue
            v = r * scale + offset
            if not lo <= v <= hi:  # also ±inf and NaN
                h.out_of_range += 1
                continue
            if unwrap is not None:
                v = unwrap(v)
            slot.value = v
            slot.stamp = now
            samples[name] = slot


def master_extra() -> dict:
    return dict(
        drive_state="unknown",
        statusword=None,
        error_code=0,
        enabled=False,
        drive_fault=0,
        refused_commands=0,
        not_available=0,
        foreign_frames=0,
        reply_mismatch=0,
    )


class Cia402Master:
    """Drive-state helpers of a master with ``seq``, ``health``, ``service``, write/read."""

    seq: cia402.MasterSequencer
    service = None
    health: Health

    if TYPE_CHECKING:  # provided by the Bus this mixes into

        def write(self, commands: Mapping[str, float], now: float) -> None: ...
        def read(self, now: float) -> Mapping[str, Sample]: ...
        def describe(self) -> str: ...

    def fault_reset(self) -> bool:
        """Ask for a fault reset (rising edge of controlword bit 7) on the next cycles."""
        self.seq.request_fault_reset()
        return True

    def enable(self, timeout_s: float = 1.0, service=None, clock=time.monotonic) -> None:
        """Sequence the controlword until the drive reports Operation enabled.

        Resets a fault on the way. Raises InputError naming the state reached when the drive
        does not get there within ``timeout_s``.
        """
        old = self.service
        if service is not None:
            self.service = service
        self.seq.enable()
        t0 = clock()
        resets = 0
        try:
            while True:
                now = clock()
                self.write({}, now)
                self.read(now)
                st = self.seq.state
                if st == cia402.OPERATION_ENABLED:
                    return
                if st == cia402.FAULT and resets < 3 and not self.seq.resetting:
                    resets += 1
                    self.seq.request_fault_reset()
                if clock() - t0 > timeout_s:
                    break
                if self.service is None:
                    time.sleep(0.001)
        finally:
            self.service = old
        ec = self.health.extra.get("error_code") or 0
        raise InputError(
            f"{self.describe()}: the drive did not reach "
            f"Operation enabled within {timeout_s:g} s (state {self.seq.state}, "
            f"error code {ec:#06x}, {self.health.lost_cycles} lost cycles)"
        )


class EcatUdpBus(Cia402Master, Bus):
    """EtherCAT master over UDP (controller side).

    ``write(commands, now)`` sends one LRW with the controlword the CiA 402 sequencer picks
    and the commands (safe values unless the drive reports Operation enabled); ``read(now)``
    waits up to ``timeout_ms`` for the reply with the same idx, checks the working counter
    and takes the inputs, stamped with the ``now`` of the write that sent the request. A
    missing reply is a lost cycle; replies with another idx are stale. ``service``
    (optional) is called while waiting, so a slave polled in the same thread can answer
    (lockstep simulation). Drive state: ``health.extra['drive_state']``, ``['statusword']``,
    ``['error_code']``, ``['enabled']``, ``['drive_fault']``.
    """

    def __init__(
        self,
        image: ProcessImage,
        host: str = "127.0.0.1",
        port: int = PORT,
        *,
        timeout_ms: float = 5.0,
        bind: str | None = None,
        auto_enable: bool = True,
        expected_wkc: int | None = None,
        logical_address: int | None = None,
        service=None,
        key: bytes | None = None,
    ):
        self.image = image
        self.health = Health()
        self.health.extra.update(master_extra())
        #: optional shared key: every request and reply carries a sequence number and an
        #: HMAC tag (see frame_tag); a reply is taken only with a valid tag for the request's number
        self._key = key
        self._seq = time.time_ns()  # grows across restarts, so a slave can refuse replays
        self._pending_seq = 0
        self.peer = (_resolve_ipv4(host), int(port))
        self.timeout = float(timeout_ms) / 1000.0
        self.expected_wkc = image.expected_wkc if expected_wkc is None else int(expected_wkc)
        self.la = image.logical_address if logical_address is None else int(logical_address)
        self.service = service
        self.seq = cia402.MasterSequencer(auto_enable=auto_enable)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind(
                (bind if bind is not None else ("127.0.0.1" if self.peer[0].startswith("127.") else ""), 0)
            )
        except OSError as exc:
            self._sock.close()
            raise InputError(f"ecat-udp: cannot bind the master socket: {exc.strerror}") from None
        self._sock.setblocking(False)
        self._poll = select.poll()
        self._poll.register(self._sock, select.POLLIN)
        self._cycle = 0
        self._pending: int | None = None
        self._sent_at = 0.0
        self._last_commands: Mapping[str, float] = {}
        self._codec = MasterCodec(image, self.health, self.seq)
        self._samples = self._codec.samples
        self.signals_in, self.signals_out = image.sensors, image.commands
        size = image.size
        self._hdr_v = (10 + size + 2) | (FRAME_TYPE_PDU << 12)
        # the whole request as one struct: frame header, LRW header, outputs, zeroed room
        # for the inputs, working counter; packed into one preallocated buffer per cycle
        self._req = struct.Struct(f"<HBBIHH{image.out_codes}{image.in_size}xH")
        self._wbuf = bytearray(self._req.size)
        self._rbuf = bytearray(65536)
        # what the one reply to expect starts with: frame header, LRW, (idx), address, len
        self._reply_len = self._req.size
        self._reply_head = struct.Struct("<HBBIH")
        # "no reply from HOST:PORT" once a second while the slave stays silent
        self._last_reply = time.monotonic()
        self._next_silence_log = self._last_reply + NO_REPLY_LOG_S

    # -- cycle -------------------------------------------------------------------------
    def write(self, commands: Mapping[str, float], now: float) -> None:
        h = self.health
        if self._pending is not None:
            h.lost_cycles += 1  # the previous cycle's reply was never read
            self._pending = None
        self._last_commands = commands
        raw = self._codec.raw_outputs(commands)
        idx = self._cycle & 0xFF
        self._cycle += 1
        buf = self._wbuf
        self._req.pack_into(buf, 0, self._hdr_v, LRW, idx, self.la, self.image.size, 0, *raw, 0)
        try:
            if self._key is None:
                self._sock.sendto(buf, self.peer)
            else:
                self._seq += 1
                self._pending_seq = seq = self._seq
                self._sock.sendto(
                    bytes(buf) + TRAILER.pack(seq, frame_tag(self._key, b"M", seq, buf)), self.peer
                )
        except OSError:
            h.send_errors += 1
            return
        h.frames_out += 1
        self._pending = idx
        self._sent_at = now

    def read(self, now: float) -> Mapping[str, Sample]:
        if self._pending is None:
            # nothing in flight (first cycle, or after a send error): exchange once now
            self.write(self._last_commands, now)
        deadline = time.perf_counter() + self.timeout
        sock, poll, rbuf = self._sock, self._poll.poll, self._rbuf
        service = self.service
        while self._pending is not None:
            if service is not None:
                service()
            # wait for something to read (poll, not a raised BlockingIOError per empty try)
            if not poll(0):
                remaining = deadline - time.perf_counter()
                if remaining <= 0:
                    self.health.lost_cycles += 1
                    self._pending = None
                    self._silence()
                    break
                poll(1.0 if service is not None else remaining * 1e3)  # ms, rounded up
                continue
            try:
                n, addr = sock.recvfrom_into(rbuf)
            except BlockingIOError:
                continue
            except OSError:
                # ICMP port unreachable surfaces here on Linux: no slave listening
                self.health.send_errors += 1
                continue
            self._handle(rbuf, addr, now, n)
        return self._samples

    def _handle(self, buf, addr, now: float, n: int | None = None) -> None:
        """One received frame (``buf[:n]``): the reply to the request in flight, or counted."""
        h = self.health
        h.frames_in += 1
        if n is None:
            n = len(buf)
        if addr != self.peer:
            h.extra["foreign_frames"] += 1  # not even from the slave's address: dropped
            return
        if self._key is not None:
            if n < 2 + TRAILER.size:
                self._mismatch("frame_bad_tag")
                return
            n -= TRAILER.size
            seq, tag = TRAILER.unpack_from(buf, n)
            if seq != self._pending_seq or not hmac.compare_digest(
                tag, frame_tag(self._key, b"S", seq, buf[:n])
            ):
                self._mismatch("frame_bad_tag")
                return
        size = self.image.size
        # the expected reply: exactly one LRW datagram over this image
        if n == self._reply_len:
            hdr, cmd, idx, adr, lenf = self._reply_head.unpack_from(buf, 0)
            if hdr == self._hdr_v and cmd == LRW and adr == self.la and lenf == size:
                (wkc,) = _U16.unpack_from(buf, n - 2)
                self._take(idx, wkc, buf, 12, now)
                return
        # anything else: parsed in full, malformed frames counted by kind
        try:
            dgs = decode_frame(bytes(buf[:n]))
        except FrameError as exc:
            _count_frame_error(h, exc)
            return
        if len(dgs) == 1:
            d = dgs[0]
            if d.cmd == LRW and d.address == self.la and len(d.data) == size and not d.circulating:
                self._take(d.idx, d.wkc, d.data, 0, now)
                return
        self._mismatch("frame_unexpected")

    def _mismatch(self, kind: str) -> None:
        """A frame from the slave's address that is not the reply to the datagram in
        flight: dropped and counted (``foreign_frames``, ``reply_mismatch`` and the kind);
        each one is a bus error, so a run of them faults the axis (SafetyConfig's
        error_burst within error_window)."""
        h = self.health
        x = h.extra
        x["foreign_frames"] += 1
        x["reply_mismatch"] += 1
        x[kind] = x.get(kind, 0) + 1
        h.decode_errors += 1

    def _take(self, idx: int, wkc: int, data, at: int, now: float) -> None:
        """The LRW datagram of a reply, its data at ``data[at:]``: taken only when it is the
        datagram in flight as the slave returns it — same idx, command, address and length
        (checked by the caller), and the output bytes exactly as sent. A slave changes only
        its input bytes, the working counter and the IRQ field."""
        h = self.health
        if idx != self._pending:
            h.stale_replies += 1
            return
        osz = self.image.out_size
        if data[at : at + osz] != self._wbuf[12 : 12 + osz]:
            self._mismatch("frame_outputs_changed")  # not what was sent: not the slave's answer
            return
        self._pending = None
        self._last_reply = time.monotonic()
        if wkc != self.expected_wkc:
            h.wkc_errors += 1  # the slave did not process it: inputs not valid
            return
        # stamped with the request's send time: the slave answered at or after it, and a
        # reply that waited in the socket while this process stalled is that old
        self._codec.inputs(data, at + self.image.out_size, min(now, self._sent_at))

    def _silence(self) -> None:
        """A lost cycle: once a second without any reply, say so (the axis waits in INIT)."""
        t = time.monotonic()
        if t - self._last_reply >= NO_REPLY_LOG_S and t >= self._next_silence_log:
            self._next_silence_log = t + NO_REPLY_LOG_S
            log.warning(
                "no reply from %s:%d for %.0f s (%d lost cycles)",
                self.peer[0],
                self.peer[1],
                t - self._last_reply,
                self.health.lost_cycles,
            )

    def describe(self) -> str:
        return f"ecat-udp {self.peer[0]}:{self.peer[1]}"

    def close(self) -> None:
        try:
            self._sock.close()
        except OSError:
            pass


class EcatUdpSlave(DeviceBus):
    """Emulated EtherCAT slave with the CiA 402 state machine and a fieldbus watchdog.

    Commands reach the plant only in Operation enabled with the image's mode of operation;
    otherwise :meth:`read_commands` returns the safe values. Commands outside the image's
    [min, max] are clamped and counted; non-finite ones are not taken. The watchdog arms at
    the first valid frame: no valid frame for ``watchdog_ms`` (measured on the ``now`` given
    to :meth:`read_commands`, or the monotonic clock in thread mode) puts the drive into
    Fault (error code 0x8130) with safe outputs until a fault reset.
    """

    def __init__(
        self,
        image: ProcessImage,
        host: str = "127.0.0.1",
        port: int = PORT,
        *,
        watchdog_ms: float = 100.0,
        logical_address: int | None = None,
        defer: bool = False,
        master: str | None = None,
        key: bytes | None = None,
    ):
        self.image = image
        #: optional shared key (as the master's): a request counts only with a valid tag and
        #: a sequence number above the last one taken (no replays); replies carry its number
        self._key = key
        self._last_seq = -1
        #: the one master this slave serves: ``master`` ("HOST" or "HOST:PORT") if given,
        #: else the first sender of a valid frame while unbound (INIT); see _bound_to()
        self._allowed = _parse_master(master) if master else None
        self.master: tuple[str, int] | None = None
        #: poll mode only: hold each reply until the next write_sensors() fills in fresh
        #: inputs (lockstep simulation: the reply carries the values measured after the
        #: commands were applied, as CAN frames sent after the step do)
        self.defer = defer
        self._held: tuple[Any, ...] | None = None
        self.health = Health()
        self.health.extra.update(
            drive_state=cia402.NOT_READY,
            watchdog_trips=0,
            unaddressed=0,
            foreign_frames=0,
            bad_tags=0,
            master=None,
            mode_mismatch=0,
            sensor_not_available=0,
        )
        self.la = image.logical_address if logical_address is None else int(logical_address)
        self.watchdog = float(watchdog_ms) / 1000.0
        self.sm = cia402.DriveStateMachine()
        self.signals_in, self.signals_out = image.commands, image.sensors
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((_resolve_ipv4(host), int(port)))
        except OSError as exc:
            self._sock.close()
            raise InputError(f"ecat-udp: cannot listen on {host}:{port}: {exc.strerror}") from None
        self._sock.setblocking(False)
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._sw_i = image.in_index("statusword")
        self._err_i = image.in_index("error_code")
        self._md_i = image.in_index("modes_of_operation_display")
        self._cw_i = image.out_index("controlword")
        self._mode_i = image.out_index("modes_of_operation")
        self._outs = [(image.outputs.index(e), e) for e in image.out_signals]
        self._ins = [(image.inputs.index(e), e) for e in image.in_signals]
        # compiled: outputs taken (position, name, lo, hi, entry), inputs sent (position,
        # name, scale, offset, rmin, rmax, is_float, period, its lower end, lo, hi, the
        # not-available fill)
        self._out_plan: tuple[tuple[Any, ...], ...] = tuple(
            (i, e.name, *_bounds(e), e) for i, e in self._outs
        )
        self._in_plan: tuple[tuple[Any, ...], ...] = tuple(
            (
                i,
                e.name,
                e.scale,
                e.offset,
                *_raw_range(e),
                e.type == "f32",
                e.period,
                e.lo,
                *_bounds(e),
                e.na_raw if e.na_raw is not None else math.nan,
            )
            for i, e in self._ins
        )
        self._raw_in: list[Any] = [e.na_raw if e.signal and e.na_raw is not None else 0 for e in image.inputs]
        self._received: dict[str, float] = {}
        #: what read_commands() returns, every call the same dict of preallocated Samples
        self._commands = {e.name: Sample(e.safe, 0.0) for _, e in self._outs}
        self._mode = None
        self._valid = 0
        self._wd_count = 0
        self._wd_since: float | None = None
        self._stamp_count = -1
        self._stamp = 0.0
        self._poll = select.poll()
        self._poll.register(self._sock, select.POLLIN)
        # the common frame, one LRW over this image, is answered in place in its buffer
        self._flen = 2 + 10 + image.size + 2
        self._hdr_v = (10 + image.size + 2) | (FRAME_TYPE_PDU << 12)
        self._head = struct.Struct("<HBBIH")
        self._rbuf = bytearray(65536)
        self._hbuf = bytearray(self._flen)  # a held (deferred) reply

    @property
    def address(self) -> tuple[str, int]:
        return self._sock.getsockname()

    # -- frames ------------------------------------------------------------------------
    def _from_master(self, addr) -> bool:
        """True for a frame of the master this slave is bound to, or of the one that may
        take it while unbound (INIT). Any other sender's frame is dropped and counted: no
        state change, no output taken, no watchdog feed, no reply."""
        m = self.master
        if m is None:
            a = self._allowed
            if a is None or (addr[0] == a[0] and (a[1] is None or addr[1] == a[1])):
                return True
        elif addr == m:
            return True
        self.health.extra["foreign_frames"] += 1
        return False

    def _bind(self, addr) -> None:
        """The first valid frame while unbound takes the slave out of INIT for its sender."""
        if self.master is None:
            self.master = (addr[0], addr[1])
            self.health.extra["master"] = f"{addr[0]}:{addr[1]}"
            log.info("ecat-udp slave bound to master %s:%d", addr[0], addr[1])

    def release(self) -> None:
        """Back to INIT: the next valid frame's sender (within ``master=``) becomes the master."""
        with self._lock:
            self._release()

    def _release(self) -> None:
        if self.master is not None:
            log.info("ecat-udp slave released master %s:%d", *self.master)
        self.master = None
        self.health.extra["master"] = None

    def _handle(self, buf, addr, n: int | None = None) -> None:
        """One received frame (``buf[:n]``): answered, or counted and dropped."""
        h = self.health
        h.frames_in += 1
        if n is None:
            n = len(buf)
        if not self._from_master(addr):
            return
        seq = 0
        if self._key is not None:
            if n < 2 + TRAILER.size:
                h.extra["bad_tags"] += 1
                return
            n -= TRAILER.size
            seq, tag = TRAILER.unpack_from(buf, n)
            if seq <= self._last_seq or not hmac.compare_digest(
                tag, frame_tag(self._key, b"M", seq, buf[:n])
            ):
                h.extra["bad_tags"] += 1  # forged, corrupted or replayed: no state change, no reply
                return
            self._last_seq = seq
        img = self.image
        if n == self._flen:
            hdr, cmd, _idx, adr, lenf = self._head.unpack_from(buf, 0)
            if hdr == self._hdr_v and cmd == LRW and adr == self.la and lenf == img.size:
                if buf.__class__ is not bytearray:  # answered in place: a writable copy
                    self._rbuf[:n] = buf
                    buf = self._rbuf
                with self._lock:
                    self._bind(addr)
                    self._take_outputs(img.unpack_outputs(buf, 12))
                    self._valid += 1
                _U16.pack_into(buf, n - 2, (_U16.unpack_from(buf, n - 2)[0] + 3) & 0xFFFF)
                if self.defer:
                    self._flush()  # at most one frame waits for its inputs
                    self._hbuf[:] = memoryview(buf)[:n]
                    self._held = ("one", self._hbuf, addr, seq)
                    return
                self._reply_one(buf, addr, seq)
                return
        try:
            dgs = decode_frame(bytes(buf[:n]))
        except FrameError as exc:
            _count_frame_error(h, exc)
            return  # a real slave drops a broken frame
        mine = []
        for d in dgs:
            if not (d.cmd == LRW and d.address == self.la and len(d.data) == img.size):
                h.extra["unaddressed"] += 1  # passes through untouched, WKC unchanged
                continue
            with self._lock:
                self._bind(addr)
                self._take_outputs(img.unpack_outputs(d.data))
                self._valid += 1
            d.wkc = (d.wkc + 3) & 0xFFFF  # +1 inputs written, +2 outputs read
            mine.append(d)
        if self.defer and mine:
            self._flush()  # at most one frame waits for its inputs
            self._held = ("frames", dgs, mine, addr, seq)
            return
        self._reply(dgs, mine, addr, seq)

    def _raw_inputs(self) -> list:
        """The input objects' raw values, with the drive's state objects (lock held)."""
        raw = self._raw_in
        if self._sw_i is not None:
            raw[self._sw_i] = self.sm.statusword()
        if self._err_i is not None:
            raw[self._err_i] = self.sm.error_code
        if self._md_i is not None:
            raw[self._md_i] = self._mode if self._mode is not None else 0
        return raw

    def _sendto(self, frame, addr, seq: int) -> None:
        if self._key is not None:
            frame = bytes(frame) + TRAILER.pack(seq, frame_tag(self._key, b"S", seq, frame))
        self._sock.sendto(frame, addr)

    def _reply_one(self, buf, addr, seq: int = 0) -> None:
        """Answer the one-LRW frame in ``buf`` (working counter already counted) in place."""
        with self._lock:
            self.image.pack_inputs_into(buf, 12 + self.image.out_size, self._raw_inputs())
        try:
            self._sendto(memoryview(buf)[: self._flen], addr, seq)
            self.health.frames_out += 1
        except (OSError, ValueError):
            self.health.send_errors += 1

    def _reply(self, dgs, mine, addr, seq: int = 0) -> None:
        img = self.image
        with self._lock:
            inputs = img.pack_inputs(self._raw_inputs())
        for d in mine:
            d.data = d.data[: img.out_size] + inputs
        try:
            self._sendto(encode_frame(dgs), addr, seq)
            self.health.frames_out += 1
        except (OSError, ValueError):
            self.health.send_errors += 1

    def _flush(self) -> None:
        held, self._held = self._held, None
        if held is None:
            return
        if held[0] == "one":
            self._reply_one(held[1], held[2], held[3])
        else:
            self._reply(*held[1:])

    def _take_outputs(self, raw) -> None:
        h = self.health
        if self._mode_i is not None:
            self._mode = raw[self._mode_i]
        if self._cw_i is not None:
            self.sm.process(raw[self._cw_i])
        h.extra["drive_state"] = self.sm.state
        received = self._received
        for i, name, lo, hi, e in self._out_plan:
            v = raw[i] * e.scale + e.offset
            if not lo <= v <= hi:
                h.out_of_range += 1
                if not math.isfinite(v):
                    continue
                v = min(max(v, e.lo), e.hi)  # never applied as is: clamped to the image range
            received[name] = v

    def serve_once(self, timeout: float = 0.0) -> bool:
        """Wait up to ``timeout`` s for one frame and answer it. True if one was handled."""
        if not self._poll.poll(timeout * 1e3 if timeout > 0 else 0):
            return False
        try:
            n, addr = self._sock.recvfrom_into(self._rbuf)
        except OSError:  # also BlockingIOError
            return False
        self._handle(self._rbuf, addr, n)
        return True

    def serve_pending(self, limit: int = 64, flush: bool = False) -> int:
        """Answer every frame already queued (non-blocking, at most ``limit``). With
        ``flush`` a reply held for fresh inputs (``defer``) goes out now with the current ones."""
        n = 0
        while n < limit and self.serve_once(0.0):
            n += 1
        if flush:
            self._flush()
        return n

    def serve_and_flush(self) -> int:
        """The master's wait hook in lockstep: never leaves the master without a reply."""
        return self.serve_pending(flush=True)

    def check_watchdog(self, now: float) -> None:
        with self._lock:
            if self._valid != self._wd_count:
                self._wd_count = self._valid
                self._wd_since = now
            elif self._wd_since is not None and now - self._wd_since > self.watchdog:
                self._wd_since = None  # re-armed by the next valid frame
                self._release()  # the master went quiet: back to INIT, another may take over
                if self.sm.state not in (cia402.FAULT, cia402.FAULT_REACTION):
                    self.sm.fault(cia402.ERR_FIELDBUS)
                    self.health.timeouts += 1
                    self.health.extra["watchdog_trips"] += 1
            if self.sm.state == cia402.FAULT_REACTION:
                self.sm.step()
            self.health.extra["drive_state"] = self.sm.state

    def inject_fault(self, code: int = cia402.ERR_GENERIC) -> None:
        with self._lock:
            self.sm.fault(code)

    # -- DeviceBus ---------------------------------------------------------------------
    def read_commands(self, now: float) -> Mapping[str, Sample]:
        if self._thread is None:
            self.serve_pending()
            self.check_watchdog(now)
        with self._lock:
            if self._valid != self._stamp_count:
                self._stamp_count = self._valid
                self._stamp = now
            active = self.sm.enabled and (self._mode_i is None or self._mode == self.image.mode)
            if self.sm.enabled and not active:
                self.health.extra["mode_mismatch"] += 1
            received, stamp = self._received, self._stamp
            for _, e in self._outs:
                slot = self._commands[e.name]
                if active and e.name in received:
                    slot.value, slot.stamp = received[e.name], stamp
                else:
                    slot.value, slot.stamp = e.safe, now  # safe outputs are always current
            return self._commands

    def write_sensors(self, values: Mapping[str, float], now: float) -> None:
        with self._lock:
            raw = self._raw_in
            for i, name, scale, offset, rmin, rmax, is_float, period, p_lo, lo, hi, na in self._in_plan:
                v = values.get(name)
                if v is not None:
                    if period:
                        v = float(v)
                        if math.isfinite(v):
                            v = wrap(v, p_lo, period)
                    if lo <= v <= hi:  # False for NaN and ±inf
                        if is_float:
                            raw[i] = float(v)
                        else:
                            r = round((v - offset) / scale)
                            raw[i] = rmin if r < rmin else rmax if r > rmax else r
                        continue
                    self.health.extra["sensor_not_available"] += 1
                raw[i] = na
        if self._held is not None:
            self._flush()

    # -- thread mode -------------------------------------------------------------------
    def start(self) -> None:
        """Serve frames and run the watchdog from a daemon thread (separate-process emulator)."""
        if self._thread is not None:
            return
        self.defer = False  # a thread answers at once
        self._stop.clear()
        self._thread = threading.Thread(target=self.serve_forever, name="ecat-udp-slave", daemon=True)
        self._thread.start()

    def serve_forever(self) -> None:
        while True:  # not `while not ...`: see Loop.run (CPython 3.11 specializes this loop)
            if self._stop.is_set():
                break
            self.serve_once(0.01)
            self.check_watchdog(time.monotonic())

    def stop(self) -> None:
        t = self._thread
        if t is not None:
            self._stop.set()
            t.join(timeout=2.0)
            self._thread = None

    def close(self) -> None:
        self.stop()
        self._held = None
        try:
            self._sock.close()
        except OSError:
            pass
