"""EtherCAT frames over UDP on 127.0.0.1: codec, master, emulated CiA 402 slave, watchdog."""

import math
import os
import shutil
import socket
import struct
import subprocess

import pytest

from grc_hil.bus import cia402, drivers_dir, open_bus, open_lockstep_pair
from grc_hil.bus.ecat import LRW, Datagram, EcatUdpBus, EcatUdpSlave, FrameError, decode_frame, encode_frame
from grc_hil.bus.image import load_image
from grc_hil.errors import ConfigError, InputError


def _image(name="cia402_drive.yaml"):
    return load_image(os.path.join(drivers_dir(), name))


@pytest.fixture
def lockstep():
    bus, dev, service = open_lockstep_pair(None, "ecat-udp:timeout_ms=200", "electric_drive")
    yield bus, dev, service
    bus.close()
    dev.close()


# -- frame codec -----------------------------------------------------------------------


def test_frame_layout_is_ethercat():
    f = encode_frame([Datagram(LRW, 0x2A, 0x00010000, b"\x01\x02\x03", irq=0, wkc=3)])
    hdr = struct.unpack_from("<H", f)[0]
    assert hdr & 0x7FF == len(f) - 2 and hdr >> 12 == 1 and not hdr & 0x800
    cmd, idx, adr, lenf, irq = struct.unpack_from("<BBIHH", f, 2)
    assert (cmd, idx, adr, lenf & 0x7FF, lenf >> 15, irq) == (12, 0x2A, 0x10000, 3, 0, 0)
    assert struct.unpack_from("<H", f, len(f) - 2)[0] == 3
    two = encode_frame([Datagram(7, 1, 0x01300000, b"\0\0"), Datagram(LRW, 2, 0x10000, b"\x09")])
    d = decode_frame(two)
    assert [x.cmd for x in d] == [7, LRW] and d[1].data == b"\x09"
    assert struct.unpack_from("<H", two, 2 + 6)[0] >> 15 == 1  # M bit on the first


@pytest.mark.parametrize(
    "buf, reason",
    [
        (b"\x01", "truncated"),
        (struct.pack("<H", 20 | 0x1000) + b"\x00" * 10, "truncated"),
        (struct.pack("<H", 0 | 0x5000), "wrong_type"),
        (b"\x00" * 1600, "oversized"),
        (encode_frame([Datagram(LRW, 0, 0, b"12")]) + b"xx", "length"),
        (struct.pack("<H", 16 | 0x1000) + struct.pack("<BBIHH", 12, 0, 0, 2, 0) + b"\0" * 6, "length"),
    ],
)
def test_malformed_frames_raise_frame_error_only(buf, reason):
    with pytest.raises(FrameError) as ei:
        decode_frame(buf)
    assert ei.value.reason == reason


# -- state machine ---------------------------------------------------------------------


def test_cia402_path_to_operation_enabled_and_statusword_bits():
    sm = cia402.DriveStateMachine()
    assert sm.state == cia402.NOT_READY and sm.statusword() & 0x4F == 0
    sm.process(0x00)
    assert sm.state == cia402.SWITCH_ON_DISABLED and sm.statusword() == 0x240  # SOD + remote
    sm.process(cia402.CW_SHUTDOWN)
    assert sm.state == cia402.READY and sm.statusword() == 0x231
    sm.process(cia402.CW_SWITCH_ON)
    assert sm.state == cia402.SWITCHED_ON and sm.statusword() == 0x233
    sm.process(cia402.CW_ENABLE_OPERATION)
    assert sm.state == cia402.OPERATION_ENABLED and sm.statusword() == 0x637
    sm.process(cia402.CW_QUICK_STOP)
    assert sm.state == cia402.QUICK_STOP and sm.statusword() & 0x6F == 0x07
    sm.process(cia402.CW_DISABLE_VOLTAGE)
    assert sm.state == cia402.SWITCH_ON_DISABLED
    for cw in (0x06, 0x07, 0x0F):
        sm.process(cw)
    sm.process(cia402.CW_SWITCH_ON)  # disable operation (5)
    assert sm.state == cia402.SWITCHED_ON
    sm.process(cia402.CW_SHUTDOWN)  # 6
    assert sm.state == cia402.READY


def test_fault_needs_a_rising_edge_of_bit_7():
    sm = cia402.DriveStateMachine()
    for cw in (0x00, 0x06, 0x07, 0x0F):
        sm.process(cw)
    sm.fault(cia402.ERR_FIELDBUS)
    assert sm.state == cia402.FAULT_REACTION and sm.statusword() & 0x4F == 0x0F
    sm.process(0x80)  # reaction completes first
    assert sm.state == cia402.FAULT and sm.statusword() & 0x4F == 0x08
    sm.process(0x80)  # held high: no edge
    assert sm.state == cia402.FAULT
    sm.process(0x00)
    sm.process(0x80)
    assert sm.state == cia402.SWITCH_ON_DISABLED and sm.error_code == 0


@pytest.mark.parametrize(
    "sw, state",
    [
        (0x0250, cia402.SWITCH_ON_DISABLED),
        (0x0231, cia402.READY),
        (0x0233, cia402.SWITCHED_ON),
        (0x0637, cia402.OPERATION_ENABLED),
        (0x0217, cia402.QUICK_STOP),
        (0x0218, cia402.FAULT),
        (0x021F, cia402.FAULT_REACTION),
        (0x0000, cia402.NOT_READY),
    ],
)
def test_statusword_decoding(sw, state):
    assert cia402.decode_statusword(sw) == state


# -- master and slave ------------------------------------------------------------------


def test_lockstep_enables_and_values_round_trip(lockstep):
    bus, dev, service = lockstep
    assert bus.health.extra["drive_state"] == cia402.OPERATION_ENABLED
    assert dev.sm.state == cia402.OPERATION_ENABLED
    dev.write_sensors(
        {
            "position": 0.0123456,
            "velocity": -0.5,
            "torque": 2.5,
            "i_a": 100.0,
            "i_b": -50.0,
            "i_c": -50.0,
            "theta_e": 3.0,
            "i_d": 0.1,
            "i_q": 3.3,
        },
        0.0,
    )
    service()
    for k in range(50):
        t = k * 1e-3
        got = bus.read(t)
        assert got["position"].value == pytest.approx(0.0123456, abs=1e-7)
        assert got["i_a"].value == pytest.approx(100.0)
        bus.write({"u_d": -1.0, "u_q": 0.25 * k}, t)
        service()
        cmd = dev.read_commands(t)
        assert cmd["u_q"].value == pytest.approx(0.25 * k)
        dev.write_sensors({"position": 0.0123456, "i_a": 100.0}, t)
        service()
    bus.read(1.0)
    h = bus.health
    assert (h.lost_cycles, h.stale_replies, h.wkc_errors, h.decode_errors) == (0, 0, 0, 0)
    assert h.frames_in == h.frames_out


def test_lockstep_reply_carries_the_sensors_written_after_the_step(lockstep):
    # the order `grc-hil sim` uses; the reply waits for write_sensors, as CAN frames sent
    # after the step do, so the bus adds no cycle of delay over the in-process seam
    bus, dev, service = lockstep
    dev.write_sensors({"position": 0.0}, 0.0)
    service()
    for k in range(1, 30):
        got = bus.read(k)
        assert got["position"].value == pytest.approx((k - 1) * 1e-3, abs=1e-7)
        bus.write({"u_d": 0.0, "u_q": float(k)}, k)
        service()
        u = dev.read_commands(k)["u_q"].value
        dev.write_sensors({"position": u * 1e-3}, k)  # "plant": position follows u_q
        service()
    assert bus.health.lost_cycles == 0 and bus.health.stale_replies == 0


def test_commands_are_safe_until_operation_enabled():
    img = _image()
    dev = EcatUdpSlave(img, port=0)
    bus = EcatUdpBus(img, port=dev.address[1], timeout_ms=200, auto_enable=False, service=dev.serve_pending)
    try:
        for _ in range(5):
            bus.write({"u_q": 50.0}, 0.0)
            bus.read(0.0)
        assert dev.sm.state == cia402.SWITCH_ON_DISABLED
        assert dev.read_commands(0.0)["u_q"].value == 0.0
        bus.enable(timeout_s=5.0)
        bus.write({"u_q": 50.0}, 0.0)
        bus.read(0.0)
        assert dev.read_commands(0.0)["u_q"].value == 50.0
    finally:
        bus.close()
        dev.close()


def test_watchdog_faults_the_drive_with_safe_outputs_and_reset_recovers(lockstep):
    bus, dev, service = lockstep
    bus.write({"u_d": 0.0, "u_q": 20.0}, 0.0)
    service()
    assert dev.read_commands(1.0)["u_q"].value == 20.0
    bus.read(1.0)
    dev.read_commands(1.05)  # 50 ms without frames: still fine
    assert dev.sm.state == cia402.OPERATION_ENABLED
    cmd = dev.read_commands(1.2)  # > 100 ms: fieldbus watchdog
    assert dev.sm.state == cia402.FAULT and dev.sm.error_code == cia402.ERR_FIELDBUS
    assert cmd["u_q"].value == 0.0
    assert dev.health.extra["watchdog_trips"] == 1
    bus.write({"u_q": 20.0}, 1.2)
    service()
    bus.read(1.2)
    assert bus.health.extra["drive_state"] == cia402.FAULT
    assert bus.health.extra["error_code"] == 0x8130
    assert dev.read_commands(1.2)["u_q"].value == 0.0  # no silent reset
    bus.enable(timeout_s=5.0)
    bus.write({"u_q": 20.0}, 1.3)
    service()
    assert dev.read_commands(1.3)["u_q"].value == 20.0


def test_non_finite_or_out_of_range_commands_are_replaced_by_safe_values(lockstep):
    bus, dev, service = lockstep
    bus.write({"u_q": math.nan, "u_d": 5000.0}, 0.0)
    service()
    cmd = dev.read_commands(0.0)
    assert cmd["u_q"].value == 0.0 and cmd["u_d"].value == 0.0
    assert bus.health.extra["refused_commands"] == 2
    bus.read(0.0)


def test_slave_clamps_out_of_range_commands_and_answers_wkc_3():
    img = _image("cia402_valve.yaml")
    dev = EcatUdpSlave(img, port=0)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(5)
    try:

        def exchange(cw, valve_raw, idx):
            out = struct.pack("<Hbh", cw, img.mode, valve_raw)
            s.sendto(
                encode_frame([Datagram(LRW, idx, img.logical_address, out + bytes(img.in_size))]), dev.address
            )
            assert dev.serve_once(5.0)
            return decode_frame(s.recvfrom(2048)[0])[0]

        for i, cw in enumerate((0x06, 0x07, 0x0F)):
            exchange(cw, 0, i)
        r = exchange(0x0F, 30000, 3)  # 30 V: beyond the valve's +-10 V
        assert r.wkc == 3 and r.idx == 3
        sw = struct.unpack_from("<H", r.data, img.out_size)[0]
        assert cia402.decode_statusword(sw) == cia402.OPERATION_ENABLED
        assert dev.read_commands(0.0)["valve"].value == 10.0
        assert dev.health.out_of_range == 1
        # an LRW for another logical address passes through untouched
        s.sendto(encode_frame([Datagram(LRW, 9, 0x20000, bytes(4))]), dev.address)
        dev.serve_once(5.0)
        assert decode_frame(s.recvfrom(2048)[0])[0].wkc == 0
        assert dev.health.extra["unaddressed"] == 1
    finally:
        s.close()
        dev.close()


def test_mode_of_operation_mismatch_keeps_safe_outputs():
    img = _image("cia402_pneumatic_valve.yaml")
    dev = EcatUdpSlave(img, port=0)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(5)
    try:
        for i, cw in enumerate((0x06, 0x07, 0x0F, 0x0F)):
            s.sendto(
                encode_frame(
                    [
                        Datagram(
                            LRW, i, img.logical_address, struct.pack("<Hbh", cw, 8, 9000) + bytes(img.in_size)
                        )
                    ]
                ),
                dev.address,
            )
            dev.serve_once(5.0)
            s.recvfrom(2048)
        assert dev.sm.enabled
        assert dev.read_commands(0.0)["valve"].value == 5.0  # pneumatic safe value: centred
        assert dev.health.extra["mode_mismatch"] == 1
    finally:
        s.close()
        dev.close()


class _FakeSlave:
    """A UDP endpoint that answers the master's LRW with whatever a test asks for."""

    def __init__(self):
        self.s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.s.bind(("127.0.0.1", 0))
        self.s.settimeout(5)
        self.port = self.s.getsockname()[1]

    def recv(self):
        buf, addr = self.s.recvfrom(2048)
        return decode_frame(buf)[0], addr

    def close(self):
        self.s.close()


def test_master_counts_stale_wrong_wkc_malformed_and_lost_replies():
    img = _image()
    fake = _FakeSlave()
    bus = EcatUdpBus(img, port=fake.port, timeout_ms=300)
    try:
        sw = struct.pack("<H", 0x0250)

        def reply(dg, idx=None, wkc=3, data=None):
            d = data if data is not None else dg.data[: img.out_size] + sw + bytes(img.in_size - 2)
            return encode_frame([Datagram(LRW, dg.idx if idx is None else idx, dg.address, d, wkc=wkc)])

        # stale idx, then the right one
        bus.write({}, 0.0)
        dg, addr = fake.recv()
        fake.s.sendto(reply(dg, idx=(dg.idx + 1) & 0xFF), addr)
        fake.s.sendto(reply(dg), addr)
        bus.read(0.0)
        assert bus.health.stale_replies == 1 and bus.health.lost_cycles == 0
        assert bus.health.extra["drive_state"] == cia402.SWITCH_ON_DISABLED
        # wrong working counter: inputs not taken
        bus.write({}, 0.0)
        dg, addr = fake.recv()
        fake.s.sendto(reply(dg, wkc=1), addr)
        bus.read(0.0)
        assert bus.health.wkc_errors == 1
        # truncated, wrong type, oversized, then nothing: a lost cycle
        bus.write({}, 0.0)
        dg, addr = fake.recv()
        good = reply(dg)
        fake.s.sendto(good[:-5], addr)
        fake.s.sendto(struct.pack("<H", 0x5000 | (len(good) - 2)) + good[2:], addr)
        fake.s.sendto(b"\x00" * 1700, addr)
        bus.read(0.0)
        assert bus.health.decode_errors == 3 and bus.health.lost_cycles == 1
        assert bus.health.extra["frame_truncated"] == 1 and bus.health.extra["frame_wrong_type"] == 1
        assert bus.health.extra["frame_oversized"] == 1
        # write twice without reading: the first cycle is lost
        bus.write({}, 0.0)
        fake.recv()
        bus.write({}, 0.0)
        dg, addr = fake.recv()
        assert bus.health.lost_cycles == 2
        fake.s.sendto(reply(dg), addr)
        bus.read(0.0)
        assert bus.health.lost_cycles == 2
    finally:
        bus.close()
        fake.close()


def test_not_available_inputs_are_not_taken():
    img = _image()
    fake = _FakeSlave()
    bus = EcatUdpBus(img, port=fake.port, timeout_ms=300)
    try:
        ins = [0] * len(img.inputs)
        ins[img.in_index("statusword")] = 0x0250
        ins[img.in_index("position")] = 12345
        ins[img.in_index("velocity")] = -0x80000000  # not available
        bus.write({}, 0.0)
        dg, addr = fake.recv()
        fake.s.sendto(
            encode_frame(
                [Datagram(LRW, dg.idx, dg.address, dg.data[: img.out_size] + img.pack_inputs(ins), wkc=3)]
            ),
            addr,
        )
        got = bus.read(0.0)
        assert got["position"].value == pytest.approx(12345e-7)
        assert "velocity" not in got
    finally:
        bus.close()
        fake.close()


@pytest.fixture
def threaded_valve():
    """A valve slave serving from its own thread, a master enabled against it, and the
    slave's sensors set."""
    dev = EcatUdpSlave(_image("cia402_valve.yaml"), port=0, watchdog_ms=5000)
    dev.start()
    bus = open_bus(f"ecat-udp:port={dev.address[1]},timeout_ms=500", "hydraulic_valve")
    try:
        bus.enable(timeout_s=10.0)
        dev.write_sensors({"p_a": 1.5e6, "position": 0.01}, 0.0)
        yield bus, dev
    finally:
        bus.close()
        dev.close()


def test_thread_mode_slave_serves_a_separate_master(threaded_valve):
    bus, dev = threaded_valve
    for _ in range(10):
        bus.write({"valve": 2.5}, 0.0)
        got = bus.read(0.0)
    assert got["p_a"].value == 1.5e6
    assert dev.read_commands(0.0)["valve"].value == pytest.approx(2.5)
    assert bus.health.lost_cycles == 0


def test_enable_fails_clearly_without_a_slave():
    img = _image()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))  # a port nobody answers on
    bus = EcatUdpBus(img, port=s.getsockname()[1], timeout_ms=5)
    try:
        with pytest.raises(InputError, match="did not reach Operation enabled"):
            bus.enable(timeout_s=0.05)
        assert bus.health.lost_cycles >= 1
    finally:
        bus.close()
        s.close()


def test_bad_image_files_are_config_errors(tmp_path):
    p = tmp_path / "img.yaml"
    p.write_text(
        "outputs: [{object: 0x6040, name: controlword, type: u16}]\n"
        "inputs: [{object: 0x6041, name: statusword, type: u12}]\n"
    )
    with pytest.raises(ConfigError, match=r"inputs\[0\].type"):
        load_image(str(p))
    p.write_text(
        "outputs: [{object: 0x2000, signal: valve, type: i16}]\ninputs: [{object: 0x6041, name: statusword, type: u16}]\n"
    )
    with pytest.raises(ConfigError, match="controlword"):
        load_image(str(p))


# -- independent check of the wire format ------------------------------------------------


def _pcap(path, payloads, dport=34980):
    """Raw-IP pcap (link type 101) of UDP datagrams to `dport`."""
    with open(path, "wb") as f:
        f.write(struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 65535, 101))
        for i, p in enumerate(payloads):
            udp = struct.pack("!HHHH", 40000, dport, 8 + len(p), 0) + p
            ip = struct.pack(
                "!BBHHHBBH4s4s",
                0x45,
                0,
                20 + len(udp),
                i,
                0,
                64,
                17,
                0,
                socket.inet_aton("127.0.0.1"),
                socket.inet_aton("127.0.0.1"),
            )
            c = sum(struct.unpack("!10H", ip))
            c = (c & 0xFFFF) + (c >> 16)
            c = (c & 0xFFFF) + (c >> 16)
            ip = ip[:10] + struct.pack("!H", ~c & 0xFFFF) + ip[12:]
            f.write(struct.pack("<IIII", i, 0, len(ip + udp), len(ip + udp)) + ip + udp)


@pytest.mark.slow
def test_tshark_decodes_the_frames_of_a_real_exchange(tmp_path):
    if shutil.which("tshark") is None:
        pytest.skip("tshark not installed (apt-get install tshark) - wire format not cross-checked")
    img = _image()
    dev = EcatUdpSlave(img, port=0)
    bus = EcatUdpBus(img, port=dev.address[1], timeout_ms=500, service=dev.serve_pending)
    frames = []
    for obj in (bus, dev):
        real = obj._sock.sendto

        def rec(data, addr, _real=real):
            frames.append(bytes(data))
            return _real(data, addr)

        obj._sock = _Wrap(obj._sock, rec)
    try:
        bus.enable(timeout_s=5.0)
    finally:
        bus.close()
        dev.close()
    path = str(tmp_path / "ecat.pcap")
    _pcap(path, frames)
    out = subprocess.run(
        [
            "tshark",
            "-r",
            path,
            "-T",
            "fields",
            "-E",
            "separator=;",
            "-e",
            "ecatf.type",
            "-e",
            "ecatf.length",
            "-e",
            "ecat.cmd",
            "-e",
            "ecat.idx",
            "-e",
            "ecat.lad",
            "-e",
            "ecat.subframe.length",
            "-e",
            "ecat.cnt",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    rows = [ln.split(";") for ln in out.stdout.strip().splitlines()]
    assert len(rows) == len(frames) >= 6  # shutdown, switch on, enable operation
    for i, (ftype, flen, cmd, idx, lad, dlen, cnt) in enumerate(rows):
        assert int(ftype, 0) == 1 and int(flen, 0) == 10 + img.size + 2
        assert int(cmd, 0) == 12 and int(lad, 0) == img.logical_address and int(dlen, 0) == img.size
        assert int(idx, 0) == decode_frame(frames[i])[0].idx
        assert int(cnt, 0) == (0 if i % 2 == 0 else 3)  # request 0, reply 3


class _Wrap:
    def __init__(self, sock, sendto):
        self._s, self.sendto = sock, sendto

    def __getattr__(self, k):
        return getattr(self._s, k)


def test_thread_mode_watchdog_faults_when_the_master_goes_quiet():
    dev = open_bus("ecat-udp:port=0,watchdog_ms=50", "electric_drive", "device")  # serve=thread
    bus = open_bus(f"ecat-udp:port={dev.address[1]},timeout_ms=500", "electric_drive")
    try:
        bus.enable(timeout_s=10.0)
        assert dev.sm.state == cia402.OPERATION_ENABLED
        import time

        t_end = time.monotonic() + 10.0
        while dev.sm.state != cia402.FAULT and time.monotonic() < t_end:
            time.sleep(0.02)  # no frames: the watchdog must trip
        assert dev.sm.state == cia402.FAULT and dev.health.extra["watchdog_trips"] == 1
        assert all(s.value == 0.0 for s in dev.read_commands(time.monotonic()).values())
        bus.write({"u_q": 5.0}, 0.0)
        bus.read(0.0)
        assert bus.health.extra["drive_state"] == cia402.FAULT
        bus.enable(timeout_s=10.0)  # fault reset, then back up
        assert dev.sm.state == cia402.OPERATION_ENABLED
    finally:
        bus.close()
        dev.close()


_EMULATOR = r"""
import sys, time
from grc_hil.bus import open_bus
dev = open_bus("ecat-udp:port=0,watchdog_ms=2000", "hydraulic_valve", "device")
print(dev.address[1], flush=True)
t_end = time.monotonic() + 20
while time.monotonic() < t_end:
    now = time.monotonic()
    c = dev.read_commands(now).get("valve")
    dev.write_sensors({"position": 0.01, "p_a": 2.0e6, "spool": (c.value if c else 0.0) * 1e-4}, now)
    print("cycle", flush=True)
    if sys.stdin.readline() == "":  # the test closed stdin: stop
        break
dev.close()
"""


@pytest.mark.slow
def test_slave_in_a_separate_process():
    import subprocess
    import sys

    p = subprocess.Popen(
        [sys.executable, "-c", _EMULATOR], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        port = int(p.stdout.readline())
        assert p.stdout.readline() == "cycle\n"
        bus = open_bus(f"ecat-udp:port={port},timeout_ms=1000", "hydraulic_valve")
        bus.enable(timeout_s=20.0)
        for _ in range(20):
            bus.write({"valve": 4.0}, 0.0)
            got = bus.read(0.0)
            p.stdin.write("\n")
            p.stdin.flush()  # one emulator cycle ...
            assert p.stdout.readline() == "cycle\n"  # ... done
        assert got["p_a"].value == 2.0e6 and got["position"].value == pytest.approx(0.01)
        assert got["spool"].value == pytest.approx(4.0e-4, abs=1e-9)
        assert bus.health.wkc_errors == 0 and bus.health.decode_errors == 0
        bus.close()
    finally:
        p.stdin.close()
        p.wait(timeout=30)


def test_samples_carry_the_send_time_of_their_request(threaded_valve):
    """A reply that waited in the socket (the master stalled between write and read) is as
    old as its request: the samples are stamped with the write's `now`, so the loop's max
    age check sees the stall."""
    bus, _ = threaded_valve
    bus.write({"valve": 1.0}, 10.0)
    got = bus.read(10.4)  # 400 ms later
    assert got["p_a"].stamp == 10.0
    got = bus.read(11.0)  # nothing in flight: exchanged now
    assert got["p_a"].stamp == 11.0


def test_master_and_slave_reuse_their_mappings_and_raise_nothing_inside(lockstep):
    import sys

    bus, dev, service = lockstep

    def raised_inside(fn):
        seen = []

        def tracer(frame, event, arg):
            if event == "exception":
                seen.append(arg[0].__name__)
            return tracer

        sys.settrace(tracer)
        try:
            fn()
        finally:
            sys.settrace(None)
        return seen

    dev.write_sensors({"position": 0.25, "i_a": 3.0}, 0.0)
    service()
    first = bus.read(0.0)
    pos = first["position"]
    bus.write({"u_d": 0.0, "u_q": 1.0}, 1.0)
    service()
    cmd = dev.read_commands(1.0)
    dev.write_sensors({"position": -0.5, "i_a": 3.0}, 1.0)
    service()
    # the reply is waiting: the master takes it without an exception; the slave's empty
    # socket is seen without one too
    assert raised_inside(lambda: bus.read(1.0)) == []
    assert raised_inside(dev.serve_pending) == []
    assert bus.read(1.0) is first and first["position"] is pos
    assert pos.value == pytest.approx(-0.5) and pos.stamp == 1.0
    bus.write({"u_d": 0.0, "u_q": 2.0}, 2.0)
    service()
    assert dev.read_commands(2.0) is cmd and cmd["u_q"].value == pytest.approx(2.0)
    h = bus.health
    assert (h.lost_cycles, h.stale_replies, h.wkc_errors, h.decode_errors) == (0, 0, 0, 0)
