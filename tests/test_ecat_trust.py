"""EtherCAT over UDP trusts no sender: forged replies and foreign masters.

* Master: a reply from the slave's own address and port with the next idx, but not the
  datagram in flight as a slave returns it (outputs changed: a forger does not know this
  cycle's commands), is dropped and counted, never taken as sensor values; a run of them is
  a bus error that faults the axis.
* Slave: bound to one master (the first to take it out of INIT, or `master=`); frames of any
  other sender change no state, apply no command, feed no watchdog and get no reply; a new
  master takes over only after the slave went back to INIT (watchdog expiry or release()).
"""

from __future__ import annotations

import os
import socket
import time

import pytest

from grc_hil.bus import cia402, drivers_dir, open_bus
from grc_hil.bus.ecat import (
    CMD,
    LRW,
    TRAILER,
    Datagram,
    EcatUdpBus,
    EcatUdpSlave,
    decode_frame,
    encode_frame,
    frame_tag,
    load_key,
)
from grc_hil.bus.image import load_image
from grc_hil.runtime.safety import AxisSafety, SafetyConfig

VALVE = os.path.join(drivers_dir(), "cia402_valve.yaml")
DRIVE = os.path.join(drivers_dir(), "cia402_drive.yaml")


class _Slave:
    """A socket at the slave's address: the genuine replies and the forged ones leave from
    the same address and port, as a forger on the segment would send them."""

    def __init__(self):
        self.s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.s.bind(("127.0.0.1", 0))
        self.s.settimeout(2.0)
        self.port = self.s.getsockname()[1]

    def recv(self):
        buf, addr = self.s.recvfrom(2048)
        return decode_frame(buf)[0], addr

    def close(self):
        self.s.close()


def _inputs(img, sw: int, position: float) -> bytes:
    raw = [0] * len(img.inputs)
    raw[img.in_index("statusword")] = sw
    raw[img.in_index("position")] = round(position / 1e-7)
    return img.pack_inputs(raw)


def test_forged_replies_with_the_next_idx_are_never_taken():
    img = load_image(DRIVE)
    fake = _Slave()
    bus = EcatUdpBus(img, port=fake.port, timeout_ms=300)
    safety = AxisSafety("x", {"position": 1.0}, SafetyConfig(error_burst=10, error_window=100))
    try:
        taken = []
        fault = None
        for cycle in range(40):
            bus.write({"u_q": 0.0}, float(cycle))
            dg, addr = fake.recv()
            # the forger predicts the idx but not the outputs of this cycle
            forged = Datagram(LRW, dg.idx, dg.address, bytes(img.out_size) + _inputs(img, 0x0250, 0.5), wkc=3)
            forged.data = bytes([dg.data[0] ^ 0xFF]) + forged.data[1:]
            fake.s.sendto(encode_frame([forged]), addr)
            genuine = Datagram(
                LRW, dg.idx, dg.address, dg.data[: img.out_size] + _inputs(img, 0x0237, 0.01), wkc=3
            )
            fake.s.sendto(encode_frame([genuine]), addr)
            got = bus.read(float(cycle))
            taken.append(got["position"].value)
            fault = fault or safety.check_bus(bus.health, float(cycle))
        assert all(v == pytest.approx(0.01) for v in taken), taken  # never the forged 0.5
        assert bus.health.extra["foreign_frames"] == 40 and bus.health.extra["reply_mismatch"] == 40
        assert bus.health.lost_cycles == 0
        # a run of mismatches is a bus error: more than 10 within 100 cycles faults the axis
        assert fault is not None and fault.code == "bus_errors", fault
    finally:
        bus.close()
        fake.close()


def test_reply_to_another_command_address_or_length_is_not_taken():
    img = load_image(DRIVE)
    fake = _Slave()
    bus = EcatUdpBus(img, port=fake.port, timeout_ms=200)
    try:
        bus.write({}, 0.0)
        dg, addr = fake.recv()
        data = dg.data[: img.out_size] + _inputs(img, 0x0250, 0.3)
        for forged in (
            [Datagram(CMD["LRD"], dg.idx, dg.address, data, wkc=3)],
            [Datagram(LRW, dg.idx, dg.address + 1, data, wkc=3)],
            [Datagram(LRW, dg.idx, dg.address, data + b"\0", wkc=3)],
            [Datagram(LRW, dg.idx, dg.address, data, wkc=3), Datagram(LRW, dg.idx, dg.address, data, wkc=3)],
        ):
            fake.s.sendto(encode_frame(forged), addr)
        got = bus.read(0.0)  # nothing valid arrived: a lost cycle, no value
        assert "position" not in got or got["position"].value != pytest.approx(0.3)
        assert bus.health.lost_cycles == 1 and bus.health.extra["reply_mismatch"] == 4
    finally:
        bus.close()
        fake.close()


def _lrw(img, la, idx, cw, valve_v):
    raw = [0] * len(img.outputs)
    raw[img.out_index("controlword")] = cw
    raw[img.out_index("modes_of_operation")] = img.mode
    raw[img.outputs.index(img.out_signals[0])] = round(valve_v / 1e-3)
    data = img.pack_outputs(raw) + bytes(img.in_size)
    return encode_frame([Datagram(LRW, idx, la, data)])


@pytest.fixture
def bound_valve():
    img = load_image(VALVE)
    dev = EcatUdpSlave(img, port=0, watchdog_ms=150)
    dev.start()
    bus = open_bus(f"ecat-udp:port={dev.address[1]},timeout_ms=500", "hydraulic_valve")
    intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    intruder.bind(("127.0.0.1", 0))
    intruder.settimeout(0.05)
    try:
        bus.enable(timeout_s=10.0)
        yield img, dev, bus, intruder
    finally:
        intruder.close()
        bus.close()
        dev.close()


def test_a_foreign_master_changes_nothing_and_gets_no_reply(bound_valve):
    img, dev, bus, intruder = bound_valve
    replies = 0
    for i in range(30):
        bus.write({"valve": 1.0}, 0.0)
        bus.read(0.0)
        # +10 V, then a controlword of 0 (disable voltage), from another process's socket
        intruder.sendto(_lrw(img, dev.la, i, 0x000F if i % 2 else 0x0000, 10.0), dev.address)
    # every forged frame has been answered or refused once the slave has seen them all; a
    # late reply is still counted
    t_end = time.monotonic() + 5.0
    while dev.health.extra["foreign_frames"] < 30 and time.monotonic() < t_end:
        time.sleep(0.005)
    time.sleep(0.05)
    intruder.setblocking(False)
    while True:
        try:
            intruder.recvfrom(2048)
            replies += 1
        except BlockingIOError:
            break
    assert replies == 0
    assert dev.sm.state == cia402.OPERATION_ENABLED
    assert dev.read_commands(0.0)["valve"].value == pytest.approx(1.0)  # never the intruder's 10 V
    assert dev.health.extra["foreign_frames"] >= 30
    assert bus.health.extra["enabled"] is True


def test_foreign_frames_do_not_feed_the_watchdog_and_takeover_needs_init(bound_valve):
    img, dev, bus, intruder = bound_valve
    bus.write({"valve": 1.0}, 0.0)
    bus.read(0.0)
    # the master goes quiet; only the intruder keeps sending
    t_end = time.monotonic() + 0.6
    i = 0
    while time.monotonic() < t_end:
        intruder.sendto(_lrw(img, dev.la, i, 0x000F, 10.0), dev.address)
        i += 1
        time.sleep(0.005)
        if dev.health.extra["watchdog_trips"]:
            break
    assert dev.health.extra["watchdog_trips"] == 1  # the intruder did not keep it alive
    assert dev.sm.state in (cia402.FAULT, cia402.FAULT_REACTION)
    assert dev.master is None  # back to INIT: a master may take it now
    # the next valid frame's sender takes it: here the intruder, which gets replies from now on
    intruder.sendto(_lrw(img, dev.la, 0, 0x0000, 0.0), dev.address)
    buf, _ = intruder.recvfrom(2048)
    assert decode_frame(buf)[0].wkc == 3
    assert dev.master == intruder.getsockname()
    # and the old master is now the foreign one
    before = dev.health.extra["foreign_frames"]
    bus.write({}, 0.0)
    bus.read(0.0)
    assert dev.health.extra["foreign_frames"] == before + 1


def test_configured_master_is_the_only_one_served():
    img = load_image(VALVE)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    stranger.settimeout(0.2)
    ours = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ours.bind(("127.0.0.1", 0))
    ours.settimeout(2.0)
    dev = open_bus(f"ecat-udp:port=0,master=127.0.0.1:{ours.getsockname()[1]}", "hydraulic_valve", "device")
    try:
        # unbound (INIT), yet a stranger cannot take it: it is not the configured master
        stranger.sendto(_lrw(img, dev.la, 0, 0x0006, 5.0), dev.address)
        with pytest.raises(TimeoutError):
            stranger.recvfrom(2048)
        assert dev.master is None and dev.health.extra["foreign_frames"] == 1
        ours.sendto(_lrw(img, dev.la, 0, 0x0006, 0.0), dev.address)
        ours.recvfrom(2048)
        assert dev.master == ours.getsockname()
    finally:
        dev.close()
        stranger.close()
        ours.close()


def test_master_spec_is_checked():
    with pytest.raises(Exception, match="master="):
        open_bus("ecat-udp:port=0,master=127.0.0.1:notaport", "hydraulic_valve", "device")


# -- optional authentication tag (shared key) ------------------------------------------------


@pytest.fixture
def keyed(tmp_path):
    kf = tmp_path / "ecat.key"
    kf.write_text("00112233445566778899aabbccddeeff\n")
    dev = open_bus(f"ecat-udp:port=0,auth_key_file={kf},watchdog_ms=2000", "hydraulic_valve", "device")
    bus = open_bus(f"ecat-udp:port={dev.address[1]},timeout_ms=500,auth_key_file={kf}", "hydraulic_valve")
    try:
        bus.enable(timeout_s=10.0)
        yield dev, bus, kf
    finally:
        bus.close()
        dev.close()


def test_keyed_link_runs_and_refuses_untagged_and_replayed_frames(keyed, tmp_path):
    dev, bus, kf = keyed
    img = dev.image
    key = load_key(str(kf))
    for _ in range(5):
        bus.write({"valve": 2.0}, 0.0)
        bus.read(0.0)
    assert dev.read_commands(0.0)["valve"].value == pytest.approx(2.0)
    assert bus.health.lost_cycles == 0
    # a master without the key: dropped before anything is taken (it is even the bound
    # master's address family; here a stranger whose frames the slave would not take anyway)
    dev.release()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.2)
    try:
        s.sendto(_lrw(img, dev.la, 0, 0x0000, 10.0), dev.address)
        with pytest.raises(TimeoutError):
            s.recvfrom(2048)
        assert dev.health.extra["bad_tags"] == 1 and dev.master is None
        # a replay of a genuine request (its sequence number already taken) is refused too
        frame = _lrw(img, dev.la, 1, 0x000F, 10.0)
        seq = dev._last_seq
        s.sendto(frame + TRAILER.pack(seq, frame_tag(key, b"M", seq, frame)), dev.address)
        with pytest.raises(TimeoutError):
            s.recvfrom(2048)
        assert dev.health.extra["bad_tags"] == 2
    finally:
        s.close()


def test_keyed_master_takes_no_reply_without_the_right_tag(tmp_path):
    img = load_image(DRIVE)
    fake = _Slave()
    bus = EcatUdpBus(img, port=fake.port, timeout_ms=200, key=b"k" * 16)
    try:
        bus.write({}, 0.0)
        buf, addr = fake.s.recvfrom(2048)
        frame = buf[: -TRAILER.size]
        dg = decode_frame(frame)[0]
        genuine = encode_frame(
            [Datagram(LRW, dg.idx, dg.address, dg.data[: img.out_size] + _inputs(img, 0x0237, 0.2), wkc=3)]
        )
        seq, _ = TRAILER.unpack_from(buf, len(frame))
        fake.s.sendto(genuine, addr)  # untagged
        fake.s.sendto(genuine + TRAILER.pack(seq, bytes(16)), addr)  # a wrong tag
        got = bus.read(0.0)
        assert "position" not in got and bus.health.extra["reply_mismatch"] == 2
        assert bus.health.extra["frame_bad_tag"] == 2
    finally:
        bus.close()
        fake.close()


def test_short_key_is_refused(tmp_path):
    kf = tmp_path / "k"
    kf.write_text("abcd")
    with pytest.raises(Exception, match="at least 16 bytes"):
        open_bus(f"ecat-udp:port=0,auth_key_file={kf}", "hydraulic_valve", "device")
