"""CAN trusts no node: forged frames with a skipped counter or a failing E2E CRC are
discarded and counted, never taken as sensor values or applied as commands; a fault code is
believed only from a frame whose counter and CRC hold."""

from __future__ import annotations

import itertools
import os
import random

import can
import pytest

from grc_hil.bus import drivers_dir, open_bus
from grc_hil.bus.can import e2e_crc, load_dbc
from grc_hil.runtime.safety import AxisSafety, SafetyConfig

_ch = itertools.count()
DBC = load_dbc(os.path.join(drivers_dir(), "electric_drive.dbc"))
SENSORS = {
    "position": 0.01,
    "theta_e": 1.0,
    "velocity": 0.2,
    "torque": 1.0,
    "i_a": 1.0,
    "i_b": -0.5,
    "i_c": -0.5,
}


@pytest.fixture
def pair():
    ch = f"test-can-trust-{os.getpid()}-{next(_ch)}"
    bus = open_bus(f"virtual:channel={ch}", "electric_drive", "controller")
    dev = open_bus(f"virtual:channel={ch}", "electric_drive", "device")
    rogue = can.Bus(interface="virtual", channel=ch)
    yield bus, dev, rogue
    bus.close()
    dev.close()
    rogue.shutdown()


def _send(bus, arb, data):
    bus.send(can.Message(arbitration_id=arb, data=bytes(data), is_extended_id=False))


def test_forged_velocity_frames_with_skipped_counters_are_never_taken(pair):
    bus, dev, rogue = pair
    m = DBC.get_message_by_name("DRIVE_VELOCITY")
    taken = []
    for cycle in range(100):
        dev.write_sensors(SENSORS, float(cycle))
        # the rogue node guesses a counter: any value but the next one is a skip or a repeat
        _send(rogue, 0x181, m.encode({"velocity": 5.0, "torque": 0.0, "velocity_counter": (cycle * 7) % 16}))
        got = bus.read(float(cycle))
        if "velocity" in got:
            taken.append(got["velocity"].value)
    assert 5.0 not in [round(v, 6) for v in taken], taken
    x = bus.health.extra
    assert x["counter_skips"] + x["counter_repeats"] >= 100


def test_random_data_on_the_status_id_is_no_fault_code_but_a_bad_frame(pair):
    bus, dev, rogue = pair
    rng = random.Random(7)
    safety = AxisSafety("x", {}, SafetyConfig(error_burst=10, error_window=100))
    faults = []
    sent = 0
    for cycle in range(40):
        dev.write_sensors(SENSORS, float(cycle))
        data = bytes(rng.randrange(256) for _ in range(8))
        if data[4] == e2e_crc(0x18F, data, 4):
            continue  # a 1-in-256 chance of a valid CRC: not the case this test is about
        _send(rogue, 0x18F, data)
        sent += 1
        bus.read(float(cycle))
        assert bus.health.extra["drive_fault"] == 0, bus.health.extra["drive_fault"]
        f = safety.check_bus(bus.health, float(cycle))
        if f:
            faults.append(f.code)
    assert bus.health.extra["crc_errors"] == sent
    # the reason given is the bad frames, not a drive fault
    assert faults and set(faults) == {"bus_errors"}, faults


def test_a_real_fault_code_is_believed(pair):
    bus, dev, _ = pair
    for cycle in range(3):
        dev.write_sensors({**SENSORS, "fault_code": 0x2310}, float(cycle))
        bus.read(float(cycle))
    assert bus.health.extra["drive_fault"] == "fault_code 0x2310"
    assert bus.health.extra["crc_errors"] == 0 and bus.health.extra["counter_skips"] == 0


def test_forged_commands_are_not_applied(pair):
    bus, dev, rogue = pair
    m = DBC.get_message_by_name("CMD_DQ")
    bus.write({"u_d": 0.0, "u_q": 1.0}, 0.0)
    assert dev.read_commands(0.0)["u_q"].value == pytest.approx(1.0)
    # wrong CRC (a node that does not know the E2E scheme)
    data = bytearray(m.encode({"u_d": 0.0, "u_q": 10.0, "dq_counter": 1, "dq_crc": 0}))
    data[7] = e2e_crc(0x100, bytes(data), 7) ^ 0x5A
    _send(rogue, 0x100, data)
    # right CRC, skipped counter
    data = bytearray(m.encode({"u_d": 0.0, "u_q": 10.0, "dq_counter": 9, "dq_crc": 0}))
    data[7] = e2e_crc(0x100, bytes(data), 7)
    _send(rogue, 0x100, data)
    got = dev.read_commands(1.0)
    assert got["u_q"].value == pytest.approx(1.0) and got["u_q"].stamp == 0.0
    assert dev.health.extra["crc_errors"] == 1 and dev.health.extra["counter_skips"] == 1


def test_e2e_crc_covers_the_id():
    data = bytes(8)
    assert e2e_crc(0x100, data, 7) != e2e_crc(0x110, data, 7)  # a frame copied to another axis fails


def test_crc_signal_must_be_one_aligned_byte(tmp_path):
    text = open(os.path.join(drivers_dir(), "electric_drive.dbc"), encoding="utf-8").read()
    bad = text.replace(" SG_ dq_crc : 56|8@1+", " SG_ dq_crc : 52|8@1+")
    assert bad != text
    p = tmp_path / "bad.dbc"
    p.write_text(bad)
    with pytest.raises(Exception, match="byte-aligned"):
        open_bus(f"virtual:channel=crc-{os.getpid()},dbc={p}", "electric_drive", "controller")
