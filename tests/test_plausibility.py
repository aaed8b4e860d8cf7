"""Plausible sensors: a profile's per-signal bounds and max rate of change, and a position
that must agree with its integrated velocity. An implausible sample is discarded and
counted; `reject_streak` in a row, or a disagreement, fault the axis as `implausible`,
naming the signal and the value. Without declarations nothing changes."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from grc_hil.bus.base import Sample
from grc_hil.config.profile import load_profile
from grc_hil.errors import ConfigError
from grc_hil.runtime.safety import Agreement, AxisSafety, Bounds

ROOT = Path(__file__).resolve().parents[1]
WHEEL = (ROOT / "profiles" / "hda_wheel_motor.yaml").read_text(encoding="utf-8")


def _axis(**kw):
    return AxisSafety(
        "x", {"position": 1.0}, bounds=[Bounds("position", -0.1, 0.2, 1.0)], reject_streak=3, **kw
    )


def test_a_spike_is_discarded_and_counted_a_streak_faults():
    s = _axis()
    slot = Sample(0.01, 0.0)
    samples = {"position": slot}
    assert s.check_samples(samples, 0.0) is None
    slot.value, slot.stamp = 5.0, 0.001  # outside [-0.1, 0.2]
    assert s.check_samples(samples, 0.001) is None  # one: discarded, not yet a fault
    assert slot.value == 0.01 and slot.stamp == 0.0 and s.implausible == 1
    slot.value, slot.stamp = 0.0101, 0.002  # plausible again: the streak starts over
    assert s.check_samples(samples, 0.002) is None and slot.value == 0.0101
    f = None
    for k in range(3):
        slot.value, slot.stamp = 5.0, 0.003 + k * 1e-3
        f = s.check_samples(samples, slot.stamp)
    assert f is not None and f.code == "implausible"
    assert "position = 5.0" in f.text and "[-0.1, 0.2]" in f.text and "3 such samples in a row" in f.text
    assert s.implausible == 4


def test_a_jump_faster_than_max_rate_is_implausible():
    s = _axis()
    slot = Sample(0.01, 0.0)
    samples = {"position": slot}
    s.check_samples(samples, 0.0)
    slot.value, slot.stamp = 0.1, 0.001  # 90 m/s against 1 m/s
    s.check_samples(samples, 0.001)
    assert s.implausible == 1 and slot.value == 0.01
    slot.value, slot.stamp = 0.0105, 0.002  # 0.25 m/s from the last good sample: fine
    assert s.check_samples(samples, 0.002) is None and s.implausible == 1


def test_nan_and_first_sample_outside_bounds_are_never_taken():
    s = _axis()
    samples = {"position": Sample(math.nan, 0.0)}
    f = s.check_samples(samples, 0.0)
    assert samples["position"].stamp == -math.inf  # nothing plausible yet: infinitely old
    assert f is not None and f.code == "stale"  # waits in INIT, never uses the NaN


def test_position_disagreeing_with_integrated_velocity_faults():
    s = AxisSafety("x", {}, agreements=[Agreement("position", "velocity", 0.002, 0.05)])
    p, v = Sample(0.0, 0.0), Sample(1.0, 0.0)
    samples = {"position": p, "velocity": v}
    f = None
    for k in range(1, 100):  # velocity says 1 m/s, position does not move
        p.stamp = v.stamp = k * 1e-3
        f = s.check_samples(samples, p.stamp)
        if f:
            break
    assert f is not None and f.code == "implausible" and "velocity integrates to" in f.text
    assert p.stamp == pytest.approx(0.05, abs=2e-3)
    # a position that follows the velocity passes
    s = AxisSafety("x", {}, agreements=[Agreement("position", "velocity", 0.002, 0.05)])
    for k in range(1, 200):
        p.stamp = v.stamp = k * 1e-3
        p.value = k * 1e-3
        assert s.check_samples(samples, p.stamp) is None


def _wheel(tmp_path, signals_extra: str, plaus: str = "") -> str:
    pat = r"(\n  velocity: \{[^}]*)\}"
    assert re.search(pat, WHEEL), "the wheel profile's velocity signal moved"
    text = re.sub(pat, r"\1" + signals_extra + "}", WHEEL, count=1)
    path = tmp_path / "wheel.yaml"
    path.write_text(text + plaus, encoding="utf-8")
    return str(path)


def test_profile_declares_bounds_and_agreement(tmp_path):
    prof = load_profile(
        _wheel(
            tmp_path,
            ", min: -50, max: 50, max_rate: 500",
            "\nplausibility:\n  reject_streak: 5\n  position_velocity: "
            "{position: position, velocity: velocity, tolerance: 0.05, window_ms: 100}\n",
        )
    )
    v = prof.signals["velocity"]
    assert (v.lo, v.hi, v.max_rate) == (-50.0, 50.0, 500.0)
    assert prof.plausibility.reject_streak == 5
    assert prof.plausibility.position_velocity[0].window_s == pytest.approx(0.1)
    with pytest.raises(ConfigError, match=r"min \(5\) must be < max \(1\)"):
        load_profile(_wheel(tmp_path, ", min: 5, max: 1"))
    with pytest.raises(ConfigError, match="not declared"):
        load_profile(
            _wheel(
                tmp_path,
                "",
                "\nplausibility: {position_velocity: {position: nope, velocity: velocity, "
                "tolerance: 1, window_ms: 10}}\n",
            )
        )


def test_sim_faults_implausible_and_realistic_bounds_track_as_before(tmp_path):
    from grc_hil.analysis import sim

    base = sim.run(load_profile("hda_wheel_motor"), duration=3.0, bus="inproc")
    ok = sim.run(
        load_profile(_wheel(tmp_path, ", min: -100, max: 100, max_rate: 1000")), duration=3.0, bus="inproc"
    )
    assert base.final_state == ok.final_state == "RUNNING"
    assert ok.summary()["rms_error"] == pytest.approx(base.summary()["rms_error"], rel=1e-9)
    bad = sim.run(load_profile(_wheel(tmp_path, ", min: -0.001, max: 0.001")), duration=3.0, bus="inproc")
    assert bad.final_state == "FAULT"
    f = bad.faults[0]
    assert f["code"] == "implausible" and "velocity = " in f["text"], bad.faults
