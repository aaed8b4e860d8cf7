"""Multi-turn positions: the device wraps a 32-bit count, the controller side unwraps it, so
a wheel that turns for hours keeps a continuous angle on both buses."""

import math

import pytest

from grc_hil.bus import open_lockstep_pair
from grc_hil.bus.base import MultiTurn


def test_unwrap_is_continuous_across_many_wraps_both_ways():
    span = 10.0
    u = MultiTurn(-5.0, span)
    true = [0.37 * k for k in range(200)] + [74.0 - 0.53 * k for k in range(400)]
    out = [u(((x + 5.0) % span) - 5.0) for x in true]
    assert out == pytest.approx(true)


def test_a_corrupt_value_mid_range_is_not_taken_for_a_wrap():
    u = MultiTurn(-5.0, 10.0)
    assert u(4.0) == 4.0
    assert u(-0.5) == -0.5  # a jump inside the range stays a jump, never a turn
    assert u(4.5) == 4.5
    assert u(-4.8) == pytest.approx(5.2)  # top quarter → bottom quarter: one turn


@pytest.mark.parametrize(
    "bus,kind",
    [
        ("virtual", "hda_motor_valve"),
        ("ecat-udp", "hda_motor_valve"),
        ("virtual", "pmsm_rotary"),
        ("ecat-udp", "pmsm_rotary"),
    ],
)
def test_position_beyond_the_32_bit_range_stays_continuous(bus, kind):
    class P:  # what open_lockstep_pair reads of a profile
        pass

    p = P()
    p.bus = None
    ctl, dev, service = open_lockstep_pair(p, bus, kind)
    try:
        seen = []
        # 1500 rad ≈ 7 wraps of the ±214.7 rad count, in steps of 0.9 rad (< half a span)
        for k in range(1700):
            x = 0.9 * k - 30.0
            dev.write_sensors({"position": x, "velocity": 0.9}, k * 1e-3)
            if service:
                service()
            ctl.write({}, k * 1e-3)
            if service:
                service()
            dev.read_commands(k * 1e-3)
            s = ctl.read(k * 1e-3).get("position")
            if s is not None:
                seen.append((x, s.value))
        assert len(seen) > 1600
        assert max(abs(a - b) for a, b in seen) < 1e-6
        assert seen[-1][1] > 1400 and math.isfinite(seen[-1][1])
    finally:
        ctl.close()
        dev.close()
