"""CAN drivers on python-can's virtual bus: both sides in one process, real frames."""

import itertools
import math
import os

import can
import pytest

from grc_hil.bus import drivers_dir, open_bus
from grc_hil.bus.can import CanBus, CanDevice, e2e_crc, load_dbc

_ch = itertools.count()


def _pair(kind="electric_drive", extra=""):
    ch = f"test-can-{os.getpid()}-{next(_ch)}"
    spec = f"virtual:channel={ch}" + extra
    dev = open_bus(spec, kind, "device")
    bus = open_bus(spec, kind, "controller")
    raw = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    return bus, dev, raw


@pytest.fixture
def drive():
    bus, dev, raw = _pair()
    yield bus, dev, raw
    bus.close()
    dev.close()
    raw.shutdown()


SENSORS = {
    "position": 0.1234567,
    "velocity": -1.234567,
    "torque": 12.345,
    "i_a": 310.25,
    "i_b": -150.125,
    "i_c": -160.125,
    "theta_e": 1.2345,
    "i_d": -0.5,
    "i_q": 401.0,
    "current": 0.0,
}


def test_values_flow_with_canonical_names_and_dbc_resolution(drive):
    bus, dev, _ = drive
    dev.write_sensors(SENSORS, 0.0)
    got = bus.read(5.0)
    for k, v in SENSORS.items():
        assert got[k].value == pytest.approx(v, abs=1e-7 if k == "position" else 1e-3), k
        assert got[k].stamp == 5.0  # arrival stamp is the reader's now
    bus.write({"u_d": -12.5, "u_q": 299.999}, 5.0)
    cmd = dev.read_commands(6.0)
    assert cmd["u_d"].value == pytest.approx(-12.5) and cmd["u_q"].value == pytest.approx(299.999)
    assert "voltage" not in cmd  # its message was not sent
    assert bus.health.decode_errors == dev.health.decode_errors == 0


@pytest.mark.parametrize(
    "kind, sensors, command",
    [
        (
            "hydraulic_valve",
            {"position": -0.05, "velocity": 0.2, "p_a": 12.5e6, "p_b": 3.4e6, "p_s": 20e6, "spool": 0.00045},
            {"valve": -9.876},
        ),
        (
            "pneumatic_valve",
            {
                "position": 0.3,
                "velocity": -0.1,
                "acceleration": 12.5,
                "p_a": 6.0e5,
                "p_b": 2.1e5,
                "spool": -0.0011,
            },
            {"valve": 7.5},
        ),
    ],
)
def test_valve_dbcs_round_trip(kind, sensors, command):
    bus, dev, raw = _pair(kind)
    try:
        dev.write_sensors(sensors, 0.0)
        got = bus.read(0.0)
        for k, v in sensors.items():
            tol = 10 if k.startswith("p_") else 1e-6
            assert got[k].value == pytest.approx(v, abs=tol), k
        bus.write(command, 0.0)
        ((name, v),) = command.items()
        assert dev.read_commands(0.0)[name].value == pytest.approx(v, abs=1e-3)
    finally:
        bus.close()
        dev.close()
        raw.shutdown()


def test_lockstep_without_sleeps(drive):
    bus, dev, _ = drive
    for k in range(200):
        t = k * 1e-3
        bus.write({"u_d": 0.0, "u_q": k * 0.5}, t)
        assert dev.read_commands(t)["u_q"].value == pytest.approx(k * 0.5)
        dev.write_sensors(
            {
                "position": k * 1e-4,
                "velocity": 0.1,
                "i_a": 1.0,
                "i_b": 0.0,
                "i_c": -1.0,
                "theta_e": k * 0.1,
                "i_d": 0.0,
                "i_q": 1.0,
            },
            t,
        )
        got = bus.read(t)
        assert got["position"].value == pytest.approx(k * 1e-4, abs=1e-7)
        assert got["position"].stamp == t
    assert bus.health.extra["counter_skips"] == bus.health.extra["counter_repeats"] == 0
    assert dev.health.extra["counter_skips"] == 0


def test_theta_e_is_wrapped_by_the_device(drive):
    bus, dev, _ = drive
    dev.write_sensors({"theta_e": 7.0}, 0.0)
    assert bus.read(0.0)["theta_e"].value == pytest.approx(7.0 - 2 * math.pi, abs=1e-4)
    dev.write_sensors({"theta_e": -0.5}, 0.0)
    assert bus.read(0.0)["theta_e"].value == pytest.approx(2 * math.pi - 0.5, abs=1e-4)


def test_can_fd_single_frame(tmp_path):
    bus, dev, raw = _pair("electric_drive", ",fd=true")
    try:
        dev.write_sensors(SENSORS, 0.0)
        assert dev.health.frames_out == 2  # 32-byte sensor frame + heartbeat
        got = bus.read(0.0)
        assert got["i_q"].value == pytest.approx(401.0)
        assert got["velocity"].value == pytest.approx(-1.234567, abs=1e-6)
    finally:
        bus.close()
        dev.close()
        raw.shutdown()


def test_multi_axis_id_offset_keeps_axes_apart():
    ch = f"test-can-{os.getpid()}-{next(_ch)}"
    d0 = open_bus(f"virtual:channel={ch}", "electric_drive", "device")
    d1 = open_bus(f"virtual:channel={ch},id_offset=0x10", "electric_drive", "device")
    b0 = open_bus(f"virtual:channel={ch}", "electric_drive", "controller")
    b1 = open_bus(f"virtual:channel={ch},id_offset=0x10", "electric_drive", "controller")
    try:
        d0.write_sensors({"position": 0.1}, 0.0)
        d1.write_sensors({"position": 0.2}, 0.0)
        assert b0.read(0.0)["position"].value == pytest.approx(0.1)
        assert b1.read(0.0)["position"].value == pytest.approx(0.2)
        assert b0.health.unknown_ids > 0  # the other axis' frames: counted only
        b1.write({"u_d": 0.0, "u_q": 5.0}, 0.0)
        assert "u_q" not in d0.read_commands(0.0)
        assert d1.read_commands(0.0)["u_q"].value == 5.0
    finally:
        for x in (d0, d1, b0, b1):
            x.close()


def test_id_offset_outside_the_id_range_is_a_config_error():
    from grc_hil.errors import ConfigError

    with pytest.raises(ConfigError, match="id_offset"):
        open_bus("virtual:channel=x,id_offset=0x700", "electric_drive")


# -- bad input -------------------------------------------------------------------------


def _send(raw, arb, data, **kw):
    raw.send(can.Message(arbitration_id=arb, data=bytes(data), is_extended_id=False, **kw))


def _sealed(m, values: dict, arb: int | None = None) -> bytes:
    """A frame of message `m` as its sender puts it on the wire: with its E2E CRC byte."""
    crc = [s for s in m.signals if s.name.endswith("_crc")]
    if not crc:
        return m.encode(values, strict=False)
    data = bytearray(m.encode({**values, crc[0].name: 0}, strict=False))
    cb = crc[0].start // 8
    data[cb] = e2e_crc(m.frame_id if arb is None else arb, bytes(data), cb)
    return bytes(data)


def test_wrong_dlc_unknown_id_error_and_remote_frames_are_counted(drive):
    bus, dev, raw = drive
    dev.write_sensors({"position": 0.5}, 0.0)
    bus.read(0.0)
    _send(raw, 0x180, b"\x01\x02\x03")  # DRIVE_POSITION with DLC 3
    _send(raw, 0x555, b"\x00" * 8)  # nobody's ID
    raw.send(can.Message(arbitration_id=0x180, is_error_frame=True, is_extended_id=False))
    raw.send(can.Message(arbitration_id=0x180, is_remote_frame=True, dlc=8, is_extended_id=False))
    got = bus.read(1.0)
    h = bus.health
    assert (h.decode_errors, h.unknown_ids, h.error_frames, h.extra["remote_frames"]) == (1, 1, 1, 1)
    assert got["position"].value == pytest.approx(0.5) and got["position"].stamp == 0.0


def test_out_of_range_and_not_available_codes_are_never_taken(drive):
    bus, dev, raw = drive
    db = load_dbc(os.path.join(drivers_dir(), "electric_drive.dbc"))
    m = db.get_message_by_name("DRIVE_POSITION")
    dev.write_sensors({"position": 0.5, "theta_e": 1.0}, 0.0)
    bus.read(0.0)
    # theta_e raw 65000 = 6.5 rad > max 6.2832; position is the not-available code
    _send(raw, 0x180, _sealed(m, {"position": -214.7483648, "theta_e": 6.5, "position_counter": 1}))
    got = bus.read(1.0)
    assert bus.health.out_of_range == 1
    assert bus.health.extra["not_available"] >= 1
    assert got["position"].value == pytest.approx(0.5) and got["theta_e"].value == pytest.approx(1.0)
    assert got["theta_e"].stamp == 0.0  # last good value keeps its age


def test_counter_repeat_and_skip_frames_are_discarded_and_counted(drive):
    bus, _dev, raw = drive
    m = load_dbc(os.path.join(drivers_dir(), "electric_drive.dbc")).get_message_by_name("DRIVE_POSITION")
    enc = lambda p, c: _sealed(m, {"position": p, "theta_e": 0.0, "position_counter": c})
    _send(raw, 0x180, enc(0.1, 3))
    assert bus.read(1.0)["position"].value == pytest.approx(0.1)
    _send(raw, 0x180, enc(0.2, 3))  # same counter: stale
    assert bus.read(2.0)["position"].stamp == 1.0
    assert bus.health.extra["counter_repeats"] == 1
    _send(raw, 0x180, enc(0.3, 6))  # two frames missing: this one is not used
    got = bus.read(3.0)
    assert got["position"].value == pytest.approx(0.1) and got["position"].stamp == 1.0
    assert bus.health.extra["counter_skips"] == 1
    _send(raw, 0x180, enc(0.4, 7))  # in sequence again
    assert bus.read(4.0)["position"].value == pytest.approx(0.4)


def test_garbage_burst_is_drained_bounded_and_counted():
    ch = f"test-can-{os.getpid()}-{next(_ch)}"
    bus = open_bus(f"virtual:channel={ch},max_frames=100", "electric_drive", "controller")
    raw = can.Bus(interface="virtual", channel=ch)
    try:
        for i in range(250):
            _send(raw, (i * 37) % 0x800, bytes((i * 7 + j) % 256 for j in range(i % 9)))
        bus.read(0.0)
        assert bus.health.frames_in == 100 and bus.health.extra["drain_limit_hits"] == 1
        bus.read(0.0)
        bus.read(0.0)
        assert bus.health.frames_in == 250
    finally:
        bus.close()
        raw.shutdown()


def test_device_clamps_out_of_range_commands_and_counts():
    bus, dev, raw = _pair("hydraulic_valve")
    try:
        m = load_dbc(os.path.join(drivers_dir(), "hydraulic_valve.dbc")).get_message_by_name("CMD_VALVE")
        _send(raw, 0x200, _sealed(m, {"valve": 25.0, "valve_counter": 0}))
        assert dev.read_commands(0.0)["valve"].value == 10.0
        assert dev.health.out_of_range == 1
        _send(raw, 0x200, _sealed(m, {"valve": -32.768, "valve_counter": 1}))  # n/a code
        assert dev.read_commands(1.0)["valve"].value == 10.0
        assert dev.health.extra["not_available"] == 1
    finally:
        bus.close()
        dev.close()
        raw.shutdown()


def test_controller_refuses_non_finite_and_unencodable_commands(drive):
    bus, dev, _ = drive
    bus.write({"u_d": math.nan, "u_q": 1.0}, 0.0)
    bus.write({"u_d": 0.0, "u_q": 5000.0}, 0.0)  # beyond what CMD_DQ carries
    bus.write({"voltage": math.inf}, 0.0)
    assert bus.health.extra["refused_commands"] == 3 and bus.health.frames_out == 0
    assert dev.read_commands(0.0) == {}


class _FailingBus(can.BusABC):
    def __init__(self):
        super().__init__(channel="x")

    def send(self, msg, timeout=None):
        raise can.CanOperationError("Transmit buffer full")

    def _recv_internal(self, timeout):
        raise can.CanOperationError("bus off")


def test_send_errors_never_raise_out_of_write():
    db = load_dbc(os.path.join(drivers_dir(), "electric_drive.dbc"))
    bus = CanBus(_FailingBus(), db)
    bus.write({"u_d": 1.0, "u_q": 1.0}, 0.0)
    bus.read(0.0)
    assert bus.health.send_errors == 1 and bus.health.frames_out == 0
    assert bus.health.error_frames >= 1
    dev = CanDevice(_FailingBus(), db)
    dev.write_sensors(SENSORS, 0.0)
    assert dev.health.send_errors == 5


def test_device_puts_not_available_for_values_it_cannot_carry(drive):
    bus, dev, _ = drive
    # velocity: a bounded signal (position is multi-turn and wraps instead)
    dev.write_sensors({"velocity": 0.5}, 0.0)
    bus.read(0.0)
    dev.write_sensors({"velocity": 1e9}, 1.0)
    dev.write_sensors({"velocity": math.nan}, 2.0)
    got = bus.read(2.0)
    assert dev.health.extra["sensor_not_available"] == 2
    assert got["velocity"].value == pytest.approx(0.5) and got["velocity"].stamp == 0.0


def test_joystick_dbc_if_shipped():
    path = os.path.join(drivers_dir(), "j1939_joystick.dbc")
    if not os.path.exists(path):
        pytest.skip("drivers/j1939_joystick.dbc not shipped")
    db = load_dbc(path)
    assert any((m.frame_id >> 8) & 0x3FFFF == 0xFDD6 for m in db.messages)
    bus, dev, raw = _pair("joystick")  # its node is spelt "Controller"
    try:
        name = next(n for n in dev.signals_out if "X_Axis_Position" in n)
        sig = next(sg for m in db.messages for sg in m.signals if sg.name == name)
        v = (sig.minimum + sig.maximum) / 2
        dev.write_sensors({name: v}, 0.0)
        assert bus.read(0.0)[name].value == pytest.approx(v, abs=sig.scale)
    finally:
        bus.close()
        dev.close()
        raw.shutdown()


def _raised_inside(fn):
    """Exceptions raised (and caught) anywhere inside fn(), as trace events see them."""
    import sys

    seen = []

    def tracer(frame, event, arg):
        if event == "exception":
            seen.append(arg[0].__name__)
        return tracer

    sys.settrace(tracer)
    try:
        out = fn()
    finally:
        sys.settrace(None)
    return out, seen


def test_read_returns_one_mapping_with_samples_updated_in_place(drive):
    bus, dev, _ = drive
    dev.write_sensors(SENSORS, 0.0)
    first = bus.read(1.0)
    pos = first["position"]
    dev.write_sensors({**SENSORS, "position": -0.5}, 0.0)
    second = bus.read(2.0)
    assert second is first and second["position"] is pos
    assert pos.value == pytest.approx(-0.5) and pos.stamp == 2.0
    assert bus.read(3.0)["position"].stamp == 2.0  # nothing new: the value keeps its age
    dev.write_sensors({"u_d": 0.0}, 0.0)
    bus.write({"u_d": 1.5, "u_q": -2.0}, 3.0)
    c1 = dev.read_commands(3.0)
    bus.write({"u_d": 2.5, "u_q": -2.0}, 4.0)
    c2 = dev.read_commands(4.0)
    assert c1 is c2 and c2["u_d"].value == pytest.approx(2.5) and c2["u_d"].stamp == 4.0


def test_an_empty_read_raises_nothing_inside(drive):
    bus, dev, _ = drive
    dev.write_sensors(SENSORS, 0.0)
    bus.read(0.0)
    got, raised = _raised_inside(lambda: bus.read(1.0))
    assert raised == [] and got["position"].stamp == 0.0
    _, raised = _raised_inside(lambda: dev.read_commands(1.0))
    assert raised == []


def test_selected_signals_only_but_counters_and_faults_still_checked(drive):
    bus, dev, raw = drive
    bus.select_signals(["position", "i_a"])
    dev.write_sensors({**SENSORS, "fault_code": 0x2310}, 0.0)
    got = bus.read(1.0)
    assert {"position", "i_a"} <= set(got) and "velocity" not in got and "i_b" not in got
    assert got["fault_code"].value == 0x2310  # fault codes are always decoded
    assert bus.health.extra["drive_fault"] == "fault_code 0x2310"
    bus.select_signals(["velocity"])  # another axis on the same bus: the union
    dev.write_sensors(SENSORS, 0.0)
    got = bus.read(2.0)
    assert got["velocity"].stamp == 2.0 and got["position"].stamp == 2.0 and "torque" not in got
    assert bus.health.extra["drive_fault"] == 0
    # the rolling counter of a message whose values are not all selected is still checked
    m = load_dbc(os.path.join(drivers_dir(), "electric_drive.dbc")).get_message_by_name("DRIVE_VELOCITY")
    enc = lambda v, c: m.encode({"velocity": v, "torque": 0.0, "velocity_counter": c})
    _send(raw, 0x181, enc(0.5, 9))
    _send(raw, 0x181, enc(0.7, 9))  # repeat: a frozen sender
    _send(raw, 0x181, enc(0.9, 12))  # two lost
    got = bus.read(3.0)
    assert got["velocity"].stamp == 2.0  # none of the three was in sequence: none taken
    assert bus.health.extra["counter_repeats"] == 1 and bus.health.extra["counter_skips"] >= 2


@pytest.mark.parametrize(
    "data,fd,remote",
    [(b"\x01\x02\x03", False, False), (bytearray(b"\x05" * 12), True, False), (b"", False, True)],
)
def test_the_lockstep_sender_delivers_what_the_virtual_bus_delivers(data, fd, remote):
    from grc_hil.bus.can import _lockstep_sender

    ch = f"lockstep-send-{next(_CH)}"
    tx, rx = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
    try:
        msg = can.Message(arbitration_id=0x123, data=data, is_fd=fd, is_remote_frame=remote, dlc=len(data))
        tx.send(msg)
        fast = _lockstep_sender(tx)
        assert fast is not None
        fast(msg)
        a, b = rx.recv(0), rx.recv(0)
        assert rx.recv(0) is None and tx.recv(0) is None  # not to itself
        fields = [s for s in can.Message.__slots__ if s not in ("timestamp", "__weakref__")]
        assert [getattr(b, f) for f in fields] == [getattr(a, f) for f in fields]
        assert type(b.data) is type(a.data) is bytearray and b.data is not msg.data
        assert abs(b.timestamp - a.timestamp) < 5.0  # both wall-clock stamps
    finally:
        tx.shutdown()
        rx.shutdown()


def test_a_lockstep_can_pair_sends_without_the_deepcopy():
    from grc_hil.bus import open_lockstep_pair
    from grc_hil.config.profile import load_profile

    bus, dev, _ = open_lockstep_pair(load_profile("pmsm_linear_eda_cst"), "virtual")
    try:
        assert bus._bus_send is not None and dev._bus_send is not None
        dev.write_sensors({"x": 0.25}, 0.0)
        bus.read(0.0)
        assert bus.health.frames_in > 0 and bus.health.decode_errors == 0
    finally:
        bus.close()
        dev.close()


_CH = itertools.count()
