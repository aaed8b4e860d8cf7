"""Worst-case CAN bus load of a daemon config (`grc-hil check CONFIG.yaml`).

Every CAN bus of the config (one per interface and channel) carries, for each axis on it,
the DBC messages that axis uses, and, for a J1939 joystick source on it, the joystick's
message:

* the command messages that carry the profile's commands, sent once per loop cycle;
* every message the device sends (sensors and heartbeat; a drive sends all of them each
  cycle, as the emulator does), once per loop cycle;
* messages not tied to the loop (the J1939 joystick's BJM1) count at the cycle time their
  DBC declares (``GenMsgCycleTime``). The drive DBCs declare 1 ms, the cycle of the
  shipped profiles; the loop's messages count at the loop's rate, and a loop faster than
  the declared cycle time is named in the output (the device was not made for that rate).

The frame lengths come from cantools' view of each message (payload length, standard or
extended identifier, CAN FD), the bits per frame from the frame formats of ISO 11898-1 with
worst-case bit stuffing (one stuff bit per four bits of the stuffed fields, Davis et al.,
"Controller Area Network (CAN) schedulability analysis: Refuted, revisited and revised",
Real-Time Systems 35, 2007), 3 bits of interframe space:

* classical CAN, 11-bit identifier: 47 + 8n + ⌊(34 + 8n − 1)/4⌋ bits; 29-bit: 67 + 8n +
  ⌊(54 + 8n − 1)/4⌋;
* CAN FD: the arbitration phase (SOF … BRS with its stuff bits, then CRC delimiter, ACK,
  EOF and IFS: 13 bits) at the nominal bitrate, the data phase (ESI, DLC, data, stuff count,
  CRC 17 or 21 bits with its fixed stuff bits) at the data bitrate when the frame switches
  bitrate (``brs``, the default), else at the nominal one.

Bitrates are the bus spec's ``bitrate`` and ``data_bitrate``; without them the check
assumes 1 Mbit/s (the classical maximum) and says so, since python-can's socketcan takes
its bitrate from the interface (``ip link``), not from the spec.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from grc_hil.bus.spec import BusSpec, device_files, parse_spec
from grc_hil.errors import ConfigError

WARN_LOAD = 0.70  # warn above this fraction of the bus
MAX_LOAD = 1.00  # refuse above this
DEFAULT_BITRATE = 1_000_000


def classical_bits(length: int, extended: bool = False) -> int:
    """Worst-case bits of one classical CAN data frame with `length` data bytes, IFS included."""
    stuffed = (54 if extended else 34) + 8 * length
    return stuffed + 13 + (stuffed - 1) // 4


def fd_bits(length: int, extended: bool = False) -> tuple[int, int]:
    """Worst-case (arbitration-phase bits, data-phase bits) of one CAN FD frame.

    Arbitration phase: SOF, identifier, RRS/SRR, IDE, FDF, res, BRS (17 bits, 36 extended)
    with their dynamic stuff bits, then CRC delimiter, ACK slot and delimiter, EOF and IFS
    (13). Data phase: ESI, DLC and the data with their dynamic stuff bits, then the stuff
    count (4), the CRC (17 bits up to 16 data bytes, else 21) and the fixed stuff bits of
    that field (one per four bits, and one before it)."""
    head = 36 if extended else 17
    data = 5 + 8 * length
    dynamic = (head + data - 1) // 4
    head_stuff = (head - 1) // 4
    crc = 17 if length <= 16 else 21
    fixed = math.ceil((4 + crc) / 4)
    return head + head_stuff + 13, data + (dynamic - head_stuff) + 4 + crc + fixed


@dataclass
class Frame:
    """One message on a bus and what it costs."""

    axis: str
    name: str
    frame_id: int
    length: int
    extended: bool
    fd: bool
    rate_hz: float
    seconds: float  # on the wire per frame
    cycle_time_ms: float | None

    def as_dict(self) -> dict:
        return {
            "axis": self.axis,
            "message": self.name,
            "id": self.frame_id,
            "length": self.length,
            "extended": self.extended,
            "fd": self.fd,
            "rate_hz": self.rate_hz,
            "us": round(self.seconds * 1e6, 3),
            "cycle_time_ms": self.cycle_time_ms,
        }


@dataclass
class BusLoad:
    """The load of one CAN bus: `load` is the fraction of the bus's time that the frames
    take in the worst case."""

    name: str
    interface: str
    channel: str
    fd: bool
    bitrate: int
    data_bitrate: int
    brs: bool
    assumed: list[str] = field(default_factory=list)
    frames: list[Frame] = field(default_factory=list)
    axes: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def load(self) -> float:
        return sum(f.rate_hz * f.seconds for f in self.frames)

    @property
    def frames_per_s(self) -> float:
        return sum(f.rate_hz for f in self.frames)

    def describe(self) -> str:
        kind = (
            f"CAN FD {self.bitrate / 1e6:g}/{self.data_bitrate / 1e6:g} Mbit/s"
            if self.fd
            else f"classical CAN {self.bitrate / 1e6:g} Mbit/s"
        )
        return kind + (f" ({'; '.join(self.assumed)})" if self.assumed else "")

    def as_dict(self) -> dict:
        return {
            "bus": self.name,
            "interface": self.interface,
            "channel": self.channel,
            "fd": self.fd,
            "bitrate": self.bitrate,
            "data_bitrate": self.data_bitrate if self.fd else None,
            "brs": self.brs if self.fd else None,
            "load": round(self.load, 4),
            "frames_per_s": round(self.frames_per_s, 3),
            "axes": self.axes,
            "assumed": self.assumed,
            "notes": self.notes,
            "messages": [f.as_dict() for f in self.frames],
        }


def _bus_key(spec: BusSpec) -> tuple[str, str]:
    return str(spec.options.get("interface")), str(spec.options.get("channel", ""))


def _seconds(length: int, extended: bool, fd: bool, bus: BusLoad) -> float:
    if not fd:
        return classical_bits(length, extended) / bus.bitrate
    nominal, data = fd_bits(length, extended)
    return nominal / bus.bitrate + data / (bus.data_bitrate if bus.brs else bus.bitrate)


def _new_bus(spec: BusSpec, src: str) -> BusLoad:
    o = spec.options
    iface, channel = _bus_key(spec)
    fd = bool(o.get("fd", False))
    assumed = []
    bitrate = o.get("bitrate")
    if bitrate is None:
        bitrate = DEFAULT_BITRATE
        assumed.append(f"bitrate= not given: assumed {DEFAULT_BITRATE / 1e6:g} Mbit/s")
    data_bitrate = o.get("data_bitrate")
    if fd and data_bitrate is None:
        data_bitrate = bitrate
        assumed.append("data_bitrate= not given: data phase at the nominal bitrate")
    for k, v in (("bitrate", bitrate), ("data_bitrate", data_bitrate)):
        if v is not None and v <= 0:
            raise ConfigError(src, k, f"must be > 0, got {v}")
    return BusLoad(
        name=f"{iface}:{channel}" if channel else iface,
        interface=iface,
        channel=channel,
        fd=fd,
        bitrate=int(bitrate),
        data_bitrate=int(data_bitrate or bitrate),
        brs=bool(o.get("brs", True)),
        assumed=assumed,
    )


def _add_messages(bus: BusLoad, axis: str, db, commands, node: str, loop_hz: float, src: str) -> None:
    node_l = node.lower()
    period_ms = 1000.0 / loop_hz
    for m in db.messages:
        sent_by_controller = any(s.lower() == node_l for s in m.senders)
        if sent_by_controller and not any(s.name in commands for s in m.signals):
            continue  # a command message of another device kind (CMD_VOLTAGE for a PMSM)
        cycle = float(m.cycle_time) if m.cycle_time else None
        rate = loop_hz
        if cycle is not None and cycle > period_ms * (1 + 1e-9):
            note = f"{axis}: {m.name} every {period_ms:g} ms, faster than its DBC cycle time {cycle:g} ms"
            if note not in bus.notes:
                bus.notes.append(note)
        fd = bool(m.is_fd or bus.fd)
        if m.length > 8 and not fd:
            raise ConfigError(src, m.name, f"{m.length}-byte message needs CAN FD (fd=true)")
        bus.frames.append(
            Frame(axis, m.name, m.frame_id, m.length, m.is_extended_frame, fd, rate,
                  _seconds(m.length, m.is_extended_frame, fd, bus), cycle)
        )  # fmt: skip


def config_bus_loads(cfg) -> list[BusLoad]:
    """Every CAN bus of a DaemonConfig with its worst-case frames (see the module doc)."""
    from grc_hil.bus.can import load_dbc

    loop_hz = float((cfg.loop or {}).get("rate_hz", 1000.0))
    buses: dict[tuple[str, str], BusLoad] = {}

    def bus_of(spec: BusSpec, src: str) -> BusLoad:
        key = _bus_key(spec)
        new = _new_bus(spec, src)
        have = buses.setdefault(key, new)
        if have is not new:
            for k in ("fd", "bitrate", "data_bitrate"):
                if k in spec.options and getattr(new, k) != getattr(have, k):
                    raise ConfigError(
                        src,
                        k,
                        f"{getattr(new, k)} differs from another axis on {have.name} ({getattr(have, k)})",
                    )
        return have

    for i, a in enumerate(cfg.axes):
        src = f"{cfg.source}: axes[{i}].bus"
        spec = parse_spec(a.bus, src)
        if spec.kind == "can":
            bus = bus_of(spec, src)
            files = device_files(a.profile.control.kind, spec, src)
            db = load_dbc(files["dbc"])
            _add_messages(
                bus,
                a.name,
                db,
                set(a.profile.control.commands),
                str(spec.options.get("node", "CONTROLLER")),
                loop_hz,
                src,
            )
            bus.axes.append(a.name)
        ref = a.reference
        source = getattr(ref, "source", None) or {}
        if source.get("kind") == "j1939":
            jsrc = f"{cfg.source}: axes[{i}].reference.source.bus"
            jspec = parse_spec(source.get("bus", "socketcan:channel=can1"), jsrc)
            if jspec.kind == "can":
                bus = bus_of(jspec, jsrc)
                files = device_files(source.get("dbc") or "joystick", jspec, jsrc)
                db = load_dbc(files["dbc"])
                for m in db.messages:
                    cycle = float(m.cycle_time) if m.cycle_time else None
                    rate = 1000.0 / cycle if cycle else loop_hz
                    bus.frames.append(
                        Frame(f"{a.name} (joystick)", m.name, m.frame_id, m.length, m.is_extended_frame,
                              bool(m.is_fd), rate, _seconds(m.length, m.is_extended_frame, bool(m.is_fd), bus), cycle)
                    )  # fmt: skip
                if f"{a.name} (joystick)" not in bus.axes:
                    bus.axes.append(f"{a.name} (joystick)")
    return list(buses.values())
