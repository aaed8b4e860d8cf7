"""pysoem backend without hardware: PDO mapping from the image, cycle logic on a fake master."""

import os
import struct

import pytest

from grc_hil.bus import cia402, drivers_dir
from grc_hil.bus.image import load_image
from grc_hil.bus.soem import RXPDO, SM2_ASSIGN, SM3_ASSIGN, TXPDO, SoemBus, pdo_mapping_sdos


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

    def write_state(self):
        self.written.append(self.state)

    def sdo_write(self, index, sub, data):
        self.sdo.append((index, sub, data))


class _FakeMaster:
    """Stands in for pysoem.Master: a CiA 402 drive behind send/receive_processdata."""

    def __init__(self, img):
        self.img = img
        self.slaves = [_FakeSlave()]
        self.sm = cia402.DriveStateMachine()
        self.wkc = 3
        self.expected_wkc = 3

    def send_processdata(self):
        out = self.img.unpack_outputs(self.slaves[0].output)
        self.sm.process(out[self.img.out_index("controlword")])
        raw = [0] * len(self.img.inputs)
        raw[self.img.in_index("statusword")] = self.sm.statusword()
        raw[self.img.in_index("position")] = 5000
        self.slaves[0].input = self.img.pack_inputs(raw)

    def receive_processdata(self, timeout):
        return self.wkc

    def read_state(self):
        self.slaves[0].state, self.slaves[0].al_status = 0x14, 0x001B
        return 0x14

    def close(self):
        pass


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
