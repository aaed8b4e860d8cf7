"""A segment of emulated EtherCAT slaves on raw Ethernet (EtherType 0x88A4, ETG.1000.4).

One ``AF_PACKET`` socket bound to a network interface (one end of a veth pair, or a NIC)
receives each EtherCAT frame the master sends, passes it through the slaves in order (each
processes every datagram addressed to it, increments auto-increment addresses and working
counters) and sends it back on the same socket, as the last slave's open port would return
it. The source MAC's locally administered bit is set on the way back (ETG.1000.4: a frame
leaving port 0 of the processing unit). A frame whose datagrams do not fit its length is
dropped and counted in the first slave's RX error counter (0x0300), as a slave drops a frame
with a CRC error.

The segment serves from a thread and runs every slave's process data watchdog there.
Needs root or CAP_NET_RAW.
"""

from __future__ import annotations

import logging
import select
import socket
import struct
import threading
import time

from grc_hil.bus.base import Health
from grc_hil.bus.esc.device import SlaveDescription, description_for
from grc_hil.bus.esc.drive import Cia402Application, EscDevice
from grc_hil.bus.esc.esc import Esc
from grc_hil.bus.esc.od import ObjectDictionary
from grc_hil.bus.esc.sii import build_sii
from grc_hil.errors import BusOpenError, ConfigError, unknown_key

log = logging.getLogger(__name__)

ETH_P_ECAT = 0x88A4
ETH_P_8021Q = 0x8100
PACKET_OUTGOING = 4
#: forwarding delay per slave and direction that the DC receive times show (ns)
HOP_NS = 500
_U16 = struct.Struct("<H")


def parse_frame(buf, n: int) -> tuple[int, list[tuple[int, int, int]]] | None:
    """(offset of the EtherCAT header, [(position, cmd, data length)]) or None if the
    frame is not an EtherCAT command frame; raises ValueError when it is one but malformed."""
    if n < 16:
        return None
    off = 12
    et = (buf[off] << 8) | buf[off + 1]
    if et == ETH_P_8021Q:
        off += 4
        if n < off + 4:
            return None
        et = (buf[off] << 8) | buf[off + 1]
    if et != ETH_P_ECAT:
        return None
    off += 2
    (hdr,) = _U16.unpack_from(buf, off)
    if hdr >> 12 != 1:
        return None
    length = hdr & 0x7FF
    end = off + 2 + length
    if end > n:
        raise ValueError(f"frame header says {length} bytes, {n - off - 2} present")
    pos = off + 2
    dgs = []
    while True:
        if pos + 12 > end:
            raise ValueError("datagram header cut short")
        (lenf,) = _U16.unpack_from(buf, pos + 6)
        dlen = lenf & 0x7FF
        if pos + 12 + dlen > end:
            raise ValueError(f"datagram of {dlen} data bytes does not fit the frame")
        dgs.append((pos, buf[pos], dlen))
        pos += 12 + dlen
        if not lenf & 0x8000:
            break
    return off, dgs


def process_frame(slaves: list[Esc], buf: bytearray, dgs, t_ns: int) -> None:
    """Pass a parsed frame through the slaves in wire order, in place."""
    last = len(slaves) - 1
    for k, esc in enumerate(slaves):
        esc.begin_frame(t_ns + k * HOP_NS, t_ns + (2 * last - k) * HOP_NS)
        for pos, cmd, dlen in dgs:
            esc.datagram(buf, pos, cmd, dlen)


class EthSegment:
    """Slaves on one interface. ``slaves`` in wire order; :meth:`start` serves frames."""

    def __init__(
        self,
        ifname: str,
        descs: list[SlaveDescription],
        *,
        watchdog_ms: float | None = None,
        serials: list[int] | None = None,
    ):
        self.ifname = ifname
        self.lock = threading.Lock()
        self.health = Health()
        self.health.extra.update(not_ecat=0, frames_dropped=0)
        wd = None
        if watchdog_ms is not None:
            wd = max(0, min(0xFFFF, round(float(watchdog_ms) * 10)))  # 100 us ticks
        self.slaves: list[Esc] = []
        self.devices: list[EscDevice] = []
        for k, desc in enumerate(descs):
            od = ObjectDictionary(desc, serial=(serials or [0] * len(descs))[k] or k + 1)
            app = Cia402Application(od, Health(), self.lock)
            esc = Esc(desc, build_sii(desc, serial=k + 1), od, app, wd_process_data=wd)
            esc.set_next(k < len(descs) - 1)
            self.slaves.append(esc)
            self.devices.append(EscDevice(esc, app, self))
        try:
            self._sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ECAT))
        except PermissionError:
            raise BusOpenError("ecat-eth: raw Ethernet needs root or CAP_NET_RAW") from None
        except OSError as exc:
            raise BusOpenError(f"ecat-eth: cannot open a packet socket: {exc.strerror}") from None
        try:
            self._sock.bind((ifname, 0))  # keeps the socket's protocol, 0x88A4
        except OSError as exc:
            self._sock.close()
            raise BusOpenError(
                f"ecat-eth: cannot bind to interface {ifname!r}: {exc.strerror or exc}"
            ) from None
        self._sock.setblocking(False)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._open = len(self.devices)
        self._buf = bytearray(2048)

    # -- frames ---------------------------------------------------------------------------
    def handle(self, buf: bytearray, n: int) -> bytes | None:
        """Process one received frame in place; the frame to send back, or None."""
        h = self.health
        try:
            parsed = parse_frame(buf, n)
        except ValueError as exc:
            h.decode_errors += 1
            h.extra["frames_dropped"] += 1
            log.debug("ecat-eth %s: dropped a malformed frame: %s", self.ifname, exc)
            with self.lock:
                self.slaves[0].count_rx_error()
                first = self.devices[0].health
                first.decode_errors += 1
                first.extra["frames_dropped"] = first.extra.get("frames_dropped", 0) + 1
            return None
        if parsed is None:
            h.extra["not_ecat"] += 1
            return None
        _, dgs = parsed
        h.frames_in += 1
        with self.lock:
            process_frame(self.slaves, buf, dgs, time.monotonic_ns())
        buf[6] |= 0x02
        return bytes(buf[:n])

    def serve_once(self, timeout: float) -> bool:
        sock = self._sock
        try:
            n, addr = sock.recvfrom_into(self._buf)
        except BlockingIOError:
            r, _, _ = select.select([sock], [], [], timeout)
            if not r:
                return False
            try:
                n, addr = sock.recvfrom_into(self._buf)
            except (BlockingIOError, OSError):
                return False
        except OSError:
            return False
        if addr[2] == PACKET_OUTGOING:
            return True
        out = self.handle(self._buf, n)
        if out is not None:
            try:
                sock.send(out)
                self.health.frames_out += 1
            except OSError:
                self.health.send_errors += 1
        return True

    def check_watchdogs(self) -> None:
        now = time.monotonic_ns()
        with self.lock:
            for esc in self.slaves:
                esc.check_watchdog(now)

    def serve_forever(self) -> None:
        while True:  # not `while not ...`: see Loop.run (CPython 3.11 specializes this loop)
            if self._stop.is_set():
                break
            self.serve_once(0.002)
            self.check_watchdogs()

    def start(self) -> EthSegment:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(
                target=self.serve_forever, name=f"ecat-eth-{self.ifname}", daemon=True
            )
            self._thread.start()
        return self

    def stop(self) -> None:
        t = self._thread
        if t is not None:
            self._stop.set()
            t.join(timeout=2.0)
            self._thread = None

    def release(self, device) -> None:
        """A device closed; the last one closes the segment."""
        self._open -= 1
        if self._open <= 0:
            self.close()

    def close(self) -> None:
        self.stop()
        try:
            self._sock.close()
        except OSError:
            pass


ECAT_ETH_KEYS = {"ifname", "watchdog_ms"}


def open_device_segment(spec, kinds: list, source: str) -> list[EscDevice]:
    """The device side of an ``ecat-eth:`` spec: one started slave per device kind."""
    unknown = set(spec.options) - ECAT_ETH_KEYS
    if unknown:
        raise ConfigError(source, sorted(unknown)[0], unknown_key(sorted(unknown)[0], ECAT_ETH_KEYS))
    return open_segment(spec.options, kinds, source).devices


def open_segment(opts: dict, kinds: list, source: str) -> EthSegment:
    """A started segment with one slave per device kind (profile kinds and aliases too)."""
    ifname = opts.get("ifname")
    if not ifname or not isinstance(ifname, str):
        raise ConfigError(source, "ifname", "ecat-eth needs ifname=INTERFACE (e.g. a veth end)")
    wd = opts.get("watchdog_ms")
    if wd is not None and (isinstance(wd, bool) or not isinstance(wd, (int, float)) or not 0 <= wd <= 6553):
        raise ConfigError(source, "watchdog_ms", f"must be a number of ms in [0, 6553], got {wd!r}")
    descs = [description_for(str(k)) for k in kinds]
    return EthSegment(ifname, descs, watchdog_ms=wd).start()
