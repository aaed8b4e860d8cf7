"""pysoem backend without hardware: PDO mapping from the image, cycle logic on a fake master."""

import os
import struct

import pytest

from grc_hil.bus import cia402, drivers_dir
from grc_hil.bus.image import load_image
from grc_hil.bus.soem import RXPDO, SM2_ASSIGN, SM3_ASSIGN, TXPDO, SoemBus, pdo_mapping_sdos
from grc_hil.errors import BusOpenError, InputError


def _image():
    return load_image(os.path.join(drivers_dir(), "cia402_drive.yaml"))


def test_pdo_mapping_follows_the_image():
    img = _image()
    sdos = pdo_mapping_sdos(img)
    rx = [struct.unpack("<I", d)[0] for i, s, d in sdos if i == RXPDO and s > 0]
    tx = [struct.unpack("<I", d)[0] for i, s, d in sdos if i == TXPDO and s > 0]
    assert rx[0] == 0x60400010 and rx[1] == 0x60600008 and rx[2] == 0x60710010
    assert [e >> 16 for e in rx] == [e.index for e in img.outputs]
    assert tx[0] == 0x60410010 and 0x60640020 in tx and 0x606C0020 in tx and 0x60770010 in tx
    assert sum(e & 0xFF for e in rx) == 8 * img.out_size
    assert sum(e & 0xFF for e in tx) == 8 * img.in_size
    # ETG.1020 order: unassign, clear, entries, count, assign
    sm2 = [(i, s, d) for i, s, d in sdos if i in (SM2_ASSIGN, RXPDO)]
    assert sm2[0] == (SM2_ASSIGN, 0, b"\x00") and sm2[-1] == (SM2_ASSIGN, 0, b"\x01")
    assert (RXPDO, 0, bytes([len(img.outputs)])) in sm2
    assert (SM3_ASSIGN, 1, struct.pack("<H", TXPDO)) in sdos


class _FakeSlave:
    def __init__(self):
        self.output = b""
        self.input = b""
        self.sdo = []
        self.config_func = None
        self.state, self.al_status = 8, 0
        self.written = []
        self.recovered = 0

    def write_state(self):
        self.written.append(self.state)

    def sdo_write(self, index, sub, data):
        self.sdo.append((index, sub, data))

    def recover(self, timeout):
        self.recovered += 1
        return 1


class _FakeMaster:
    """Stands in for pysoem.Master: n CiA 402 drives behind send/receive_processdata, one
    process-data frame per send. ``states``: what read_state finds (AL state, code)."""

    def __init__(self, img, n=1):
        self.img = img
        self.slaves = [_FakeSlave() for _ in range(n)]
        self.sms = [cia402.DriveStateMachine() for _ in range(n)]
        self.sm = self.sms[0]
        self.expected_wkc = 3 * n
        self.wkc = self.expected_wkc
        self.states = [(0x14, 0x001B)] * n
        self.sent = self.received = self.state_reads = 0
        self.closed = False

    def send_processdata(self):
        self.sent += 1
        for k, (s, sm) in enumerate(zip(self.slaves, self.sms)):
            out = self.img.unpack_outputs(s.output)
            sm.process(out[self.img.out_index("controlword")])
            raw = [0] * len(self.img.inputs)
            raw[self.img.in_index("statusword")] = sm.statusword()
            raw[self.img.in_index("position")] = 5000 * (k + 1)
            s.input = self.img.pack_inputs(raw)

    def receive_processdata(self, timeout, release_gil=None):
        self.received += 1
        return self.wkc

    def read_state(self):
        self.state_reads += 1
        for s, (st, code) in zip(self.slaves, self.states):
            s.state, s.al_status = st, code
        return min(st for st, _ in self.states)

    def close(self):
        self.closed = True


def test_soem_bus_sequences_the_drive_and_counts_wkc():
    img = _image()
    fake = _FakeMaster(img)
    bus = SoemBus(img, "fake0", master=fake)
    fake.slaves[0].config_func()
    assert fake.slaves[0].sdo == pdo_mapping_sdos(img)
    bus.enable(timeout_s=5.0)
    assert fake.sm.state == cia402.OPERATION_ENABLED
    bus.write({"u_q": 12.0}, 0.0)
    got = bus.read(0.0)
    assert got["position"].value == pytest.approx(5000e-7)
    out = img.unpack_outputs(fake.slaves[0].output)
    assert out[img.out_index("u_q")] == 120000
    fake.wkc = 1
    bus.write({}, 0.0)
    bus.read(0.0)
    fake.wkc = 0
    bus.write({}, 0.0)
    bus.read(0.0)
    assert bus.health.wkc_errors == 1 and bus.health.lost_cycles == 1
    # the first wrong count read the AL states: the code is in the fault text, the error
    # acknowledged (ecatcheck), and no second check within CHECK_EVERY cycles
    assert "SAFE-OP + ERROR, AL status code 0x001b (sync manager watchdog)" in bus.health.extra["drive_fault"]
    assert fake.slaves[0].written == [0x14] and bus.health.extra["al_checks"] == 1


def _two_axes(img, ifname):
    fake = _FakeMaster(img, n=2)
    a = SoemBus(img, ifname, slave=0, master=fake)
    b = SoemBus(img, ifname, slave=1, master=fake)
    for s in fake.slaves:
        s.config_func()
    a.start()
    b.start()
    return fake, a, b


def cycle(buses, now):
    got = [bus.read(now) for bus in buses]
    for bus in buses:
        bus.write({"u_q": 1.0}, now)
    return got


def test_two_axes_on_one_segment_share_one_master_and_one_frame_per_cycle():
    img = _image()
    fake, a, b = _two_axes(img, "fake-two")
    assert a.segment is b.segment and a.expected_wkc == b.expected_wkc == 6
    assert [s.sdo for s in fake.slaves] == [pdo_mapping_sdos(img)] * 2
    cycle([a, b], 0.0)
    sent, received = fake.sent, fake.received
    for k in range(1, 40):
        cycle([a, b], float(k))
    # one frame out and one in per cycle for both axes, not one per axis
    assert fake.sent - sent == 39 and fake.received - received == 39
    assert [sm.state for sm in fake.sms] == [cia402.OPERATION_ENABLED] * 2
    got = cycle([a, b], 40.0)
    # each axis reads its own slave's inputs of the same frame
    assert got[0]["position"].value == pytest.approx(5000e-7)
    assert got[1]["position"].value == pytest.approx(10000e-7)
    assert a.health.frames_in == b.health.frames_in == 41 and a.health.errors == b.health.errors == 0
    a.close()
    assert not fake.closed  # b still uses the master
    b.close()
    assert fake.closed


def test_a_wrong_wkc_goes_to_the_axis_whose_slave_the_al_check_finds_out_of_op():
    img = _image()
    fake, a, b = _two_axes(img, "fake-wkc")
    for k in range(5):
        cycle([a, b], float(k))
    # slave 2 dropped to SAFE-OP + ERROR: its outputs no longer count (3 + 1)
    fake.wkc, fake.states = 4, [(0x08, 0), (0x14, 0x001B)]
    got = cycle([a, b], 5.0)
    assert fake.state_reads == 1
    assert (a.health.wkc_errors, b.health.wkc_errors) == (0, 1)
    assert got[0]["position"].stamp == 5.0  # axis 1's inputs of the same frame are taken
    assert got[1]["position"].stamp == 4.0
    assert "slave 2 in SAFE-OP + ERROR, AL status code 0x001b" in b.health.extra["drive_fault"]
    assert not a.health.extra["drive_fault"]
    assert fake.slaves[1].written == [0x14] and fake.slaves[0].written == []  # ack, slave 2 only
    for k in range(6, 10):  # the same episode: no new check, the same attribution
        cycle([a, b], float(k))
    assert fake.state_reads == 1 and (a.health.wkc_errors, b.health.wkc_errors) == (0, 5)
    # every slave in OP and still a wrong count: the check cannot tell, both axes count it
    fake.wkc, fake.states = 6, [(0x08, 0)] * 2
    cycle([a, b], 10.0)
    fake.wkc = 5
    cycle([a, b], 11.0)
    assert fake.state_reads == 2 and (a.health.wkc_errors, b.health.wkc_errors) == (1, 6)
    # no frame at all: a lost cycle of both; slaves that do not answer the AL check are a
    # diagnosis for the fault text, not a device fault (a transient loss stays in budget)
    fake.wkc, fake.states = 6, [(0x08, 0)] * 2
    cycle([a, b], 12.0)
    assert not a.health.extra["diagnosis"] and not b.health.extra["diagnosis"]
    fake.wkc, fake.states = -1, [(0, 0)] * 2
    a.segment.CHECK_EVERY = 3
    cycle([a, b], 13.0)
    assert a.health.lost_cycles == b.health.lost_cycles == 1
    # a silent segment: the lost-cycle budget first, the AL check (and recovery) only when
    # the silence goes on
    assert fake.state_reads == 2 and not a.health.extra["diagnosis"]
    for k in range(14, 17):
        cycle([a, b], float(k))
    assert fake.state_reads == 3 and a.health.lost_cycles == b.health.lost_cycles == 4
    assert a.health.extra["diagnosis"] == "slave 1 lost (no answer to the AL status read)"
    assert b.health.extra["diagnosis"] == "slave 2 lost (no answer to the AL status read)"
    # ecatcheck's recovery of each lost slave (found again at its position)
    assert [sl.recovered for sl in fake.slaves] == [1, 1]
    assert a.health.extra["recoveries"] == b.health.extra["recoveries"] == 1
    assert not a.health.extra["drive_fault"] and not b.health.extra["drive_fault"]
    a.close()
    b.close()


def test_axes_on_one_segment_must_agree_and_claim_distinct_slaves():
    img = _image()
    fake = _FakeMaster(img, n=2)
    a = SoemBus(img, "fake-agree", slave=0, master=fake)
    with pytest.raises(InputError, match="slave 1 is already another axis"):
        SoemBus(img, "fake-agree", slave=0, master=fake)
    with pytest.raises(InputError, match="must give the same dc"):
        SoemBus(img, "fake-agree", slave=1, master=fake, dc=True)
    with pytest.raises(BusOpenError, match="no EtherCAT slave 3 found \\(2 on the segment\\)"):
        SoemBus(img, "fake-agree", slave=2, master=fake)
    a.start()
    with pytest.raises(BusOpenError, match="already running"):
        SoemBus(img, "fake-agree", slave=1, master=fake)
    a.close()
    assert fake.closed


def test_pysoem_errors_become_one_line_each():
    pysoem = pytest.importorskip("pysoem")
    from grc_hil.bus.soem import soem_error_text

    sdo = pysoem.SdoError(2, 0x1C12, 1, 0x06010002, "Attempt to write a read only object")
    assert soem_error_text(sdo) == (
        "SDO abort 0x06010002 (Attempt to write a read only object) at 0x1c12:1 of slave 2"
    )
    mbx = pysoem.MailboxError(1, 5, "Mailbox protocol not supported")
    assert soem_error_text(pysoem.ConfigMapError([sdo, mbx])) == (
        soem_error_text(sdo) + "; MailboxError 5 of slave 1 (Mailbox protocol not supported)"
    )
    assert soem_error_text(OSError(19, "No such device")) == "OSError: [Errno 19] No such device"
