"""J1939 BJM1 joystick over python-can's virtual bus (and SocketCAN vcan0 in the rig)."""

import itertools
import os

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from grc_hil.errors import ConfigError
from grc_hil.inputs.j1939 import PGN_BJM1, Bjm1Codec, J1939JoystickSource, can_id, parse_bus_spec, pgn_of
from grc_hil.inputs.reference import JoystickReference, build_joystick_reference
from grc_hil.inputs.shaping import ShaperParams

DT = 0.001
_chan = itertools.count()
CODEC = Bjm1Codec()


@pytest.fixture
def channel():
    return f"grc-joy-test-{os.getpid()}-{next(_chan)}"


@pytest.fixture
def tx(channel):
    bus = can.Bus(interface="virtual", channel=channel)
    yield bus
    bus.shutdown()


def frame(data, sa=0x13, pgn=PGN_BJM1, extended=True):
    return can.Message(
        arbitration_id=can_id(pgn, sa) if extended else 0x123, data=data, is_extended_id=extended
    )


def test_codec_layout_against_hand_packed_bytes():
    # X: right/positive, 50.0 % (500 counts); Y: back/negative, 25.0 %; button 1 pressed
    x = 0b01 << 4 | (500 & 0b11) << 6
    y = 0b01 << 2 | (250 & 0b11) << 6
    data = bytes([x, 500 >> 2, y, 250 >> 2, 0xFF, 0b01 << 6 | 0x3F, 0xFF, 0xFF])
    d = CODEC.decode(data)
    assert d.axes == (0.5, -0.25) and d.axis_status == ("ok", "ok")
    assert d.buttons[0] is True and d.buttons[1:] == (None,) * 11
    assert CODEC.decode(CODEC.encode(0.5, -0.25, [True])) == d


@pytest.mark.parametrize(
    "raw,status",
    [
        ({"X_Axis_Position": 0x3FE}, "error"),
        ({"X_Axis_Position": 0x3FF}, "not_available"),
        ({"X_Lever_Right_Pos_Pos_Status": 2}, "error"),
        ({"X_Axis_Neutral_Pos_Status": 3}, "not_available"),
        ({"X_Axis_Position": 1010}, "error"),  # reserved range
        ({"X_Lever_Left_Neg_Pos_Status": 1}, "error"),  # both sides at once
        ({"X_Lever_Right_Pos_Pos_Status": 0}, "error"),  # deflected, no side
    ],
)
def test_codec_error_codes(raw, status):
    d = CODEC.decode(CODEC.encode(0.7, 0.0, raw=raw))
    assert d.axis_status[0] == status and d.axes[0] == 0.0
    assert d.axis_status[1] == "ok"


def test_pgn_and_filter_helpers():
    assert pgn_of(0x0CFDD613) == 0xFDD6 and pgn_of(0x18FDD6A0) == 0xFDD6
    assert pgn_of(0x18EF1322) == 0xEF00  # PDU1: the PS byte is a destination
    assert parse_bus_spec("virtual:channel=joy,bitrate=250000") == {
        "interface": "virtual",
        "channel": "joy",
        "bitrate": 250000,
    }
    with pytest.raises(ConfigError, match="udp_multicast"):
        parse_bus_spec("udp_multicast:channel=239.0.0.1")
    with pytest.raises(ConfigError, match="key=value"):
        parse_bus_spec("virtual:joy")


def test_source_filters_pgn_and_source_address(tx, channel):
    src = J1939JoystickSource(f"virtual:channel={channel}", source_address=0x13)
    assert src.poll(0.0) is None
    tx.send(frame(CODEC.encode(0.9), sa=0x22))  # another joystick
    tx.send(frame(CODEC.encode(0.9), pgn=0xFDD8))  # BJM2
    tx.send(frame(b"\x00" * 8, extended=False))  # 11-bit frame
    tx.send(frame(CODEC.encode(0.9)[:5]))  # short payload
    assert src.poll(0.01) is None
    tx.send(frame(CODEC.encode(-0.3, 0.2, [False, True])))
    s = src.poll(0.02)
    assert s.axes == (-0.3, 0.2) and s.buttons[:2] == (False, True) and s.stamp == 0.02
    h = src.health
    assert h.events == 1 and h.garbage == 1
    assert h.extra["other_sources"] + h.extra["other_frames"] == 3
    src.close()


def _drive(ref, tx, payload_at, n, t0=0.0, period=10):
    """Send BJM1 every `period` cycles (10 ms), sample every cycle; return (t, x, v, a) list."""
    out = []
    for k in range(n):
        t = t0 + k * DT
        p = payload_at(t)
        if k % period == 0 and p is not None:
            tx.send(frame(p))
        out.append((t, *ref.sample(t)))
    return out


@pytest.mark.parametrize(
    "bad,reason",
    [
        ({"X_Axis_Position": 0x3FE}, "error"),
        ({"X_Axis_Position": 0x3FF}, "not_available"),
        ({"X_Lever_Right_Pos_Pos_Status": 3}, "not_available"),
        ({"X_Axis_Neutral_Pos_Status": 2}, "error"),
        (None, "stale"),
    ],
)
def test_deadman_paths_over_the_bus(tx, channel, bad, reason):
    """error / not-available codes and silence (None) each ramp ẋ_d to zero at a_max."""
    ref = build_joystick_reference(
        {
            "kind": "joystick",
            "source": {"kind": "j1939", "bus": f"virtual:channel={channel}", "source_address": "0x13"},
            "axis": "x",
            "dead_band": 0.05,
            "v_max": 1.5,
            "a_max": 6.0,
            "deadman_ms": 100,
            "enable_button": 0,
        }
    )
    ref.start(0.0)
    good = _drive(ref, tx, lambda t: CODEC.encode(0.0 if t < 0.05 else 1.0, 0, [True]), 600)
    assert good[-1][2] == pytest.approx(1.5) and ref.deadman is None
    payload = (lambda t: None) if bad is None else (lambda t: CODEC.encode(1.0, 0, [True], raw=bad))
    out = _drive(ref, tx, payload, 600, t0=0.6)
    vs = [o[2] for o in out]
    assert vs[-1] == 0.0
    assert all(b <= a + 1e-12 and a - b <= 6.0 * DT + 1e-9 for a, b in zip(vs, vs[1:]))
    assert ref.deadman == reason
    ref.close()


def test_enable_button_released_over_the_bus(tx, channel):
    ref = JoystickReference(
        J1939JoystickSource(f"virtual:channel={channel}"),
        ShaperParams(axis=1, v_max=1.0, a_max=4.0, enable_button=2),
    )
    ref.start(0.0)
    _drive(ref, tx, lambda t: CODEC.encode(0, 0.0 if t < 0.05 else -1.0, [False, False, True]), 500)
    assert ref.sample(0.5)[1] == pytest.approx(-1.0)
    out = _drive(ref, tx, lambda t: CODEC.encode(0, -1.0, [False, False, False]), 400, t0=0.5)
    assert out[-1][2] == 0.0 and ref.deadman == "enable_released"
    ref.close()


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=8, max_size=8))
def test_fuzz_bjm1_decoder(data):
    """Any payload decodes to axes in range; anything but OK reports 0.0."""
    d = CODEC.decode(data)
    for v, s in zip(d.axes, d.axis_status):
        assert s in ("ok", "error", "not_available")
        assert -1.0 <= v <= 1.0
        if s != "ok":
            assert v == 0.0
    assert all(b in (True, False, None) for b in d.buttons) and len(d.buttons) == 12


@settings(max_examples=100, deadline=None)
@given(st.floats(-1, 1), st.floats(-1, 1), st.lists(st.booleans(), max_size=12))
def test_fuzz_bjm1_roundtrip(x, y, buttons):
    d = CODEC.decode(CODEC.encode(x, y, buttons))
    assert d.axes[0] == pytest.approx(round(abs(x) * 1000) / 1000 * (1 if x >= 0 else -1), abs=1e-12)
    assert d.axes[1] == pytest.approx(round(abs(y) * 1000) / 1000 * (1 if y >= 0 else -1), abs=1e-12)
    assert d.buttons[: len(buttons)] == tuple(buttons)


@pytest.mark.vcan
def test_bjm1_on_socketcan_vcan0():
    """Inside tools/vcan-rig: a real SocketCAN bus, kernel filters on the PGN and address."""
    tx = can.Bus(interface="socketcan", channel="vcan0")
    src = J1939JoystickSource("socketcan:channel=vcan0", source_address=0x13)
    try:
        tx.send(frame(CODEC.encode(0.9), sa=0x22))
        tx.send(frame(CODEC.encode(-0.4, 0.1, [True])))
        state = None
        for _ in range(2000):  # frames arrive asynchronously; poll never blocks
            state = src.poll(1.0) or state
            if state is not None:
                break
            os.sched_yield()
        assert state is not None and state.axes == (-0.4, 0.1) and state.buttons[0] is True
        assert src.health.extra["other_sources"] == 0  # the kernel filter dropped SA 0x22
    finally:
        src.close()
        tx.shutdown()
