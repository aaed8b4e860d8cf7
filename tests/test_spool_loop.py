"""Proportional valves closing their own spool loop (`spool_loop: true`): the emulated
electronics follow a spool set-point with the declared bandwidth, within the set-point
range, the drive's force limit and the travel; bad values are one clear error; the
cascade profile (`closed_by_device: x4`) tracks with GRC on the outer three layers."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from grc_hil.analysis import sim
from grc_hil.cli import main
from grc_hil.config.profile import PROFILE_DIR, load_profile
from grc_hil.control import make_controller
from grc_hil.emulation.plants import build_plant
from grc_hil.emulation.plants.spool import MAX_WH, natural_frequency
from grc_hil.errors import ConfigError

CASCADE = "pda_cylinder_valve_spool"


def _pneumatic(**params):
    return {
        "preset": "pda_cylinder_valve",
        "step_s": 1.0e-4,
        "params": {"spool_loop": True, **params},
    }


def _hydraulic(**params):
    return {"preset": "hda_wheel_motor", "step_s": 1.0e-4, "params": {"spool_loop": True, **params}}


#: (plant section, valve command of a normalised set-point r in [-1, 1])
KINDS = {
    "pneumatic_cylinder_valve": (_pneumatic, lambda r: 5.0 + 5.0 * r),
    "hydraulic_motor": (_hydraulic, lambda r: 10.0 * r),
}


def _run(section, setpoint, seconds):
    """Drive the plant one electronics sample per call; spool position (normalised) per sample."""
    plant = build_plant(section, "test", seed=0)
    h, xvm = plant.step_s, plant.p["x_v_max"]
    n = int(round(seconds / h))
    t = np.arange(1, n + 1) * h
    y = np.empty(n)
    for k in range(n):
        plant.step({"valve": setpoint(k * h)}, h)
        y[k] = plant.truth()["spool"] / xvm
    return t, y, plant


def _gain(kind, f_hz, amp=0.1, **params):
    """|x_v/x_ref| at f_hz from a least-squares fit over 10 periods after 0.1 s."""
    mk, cmd = KINDS[kind]
    settle = 0.1
    t, y, _ = _run(mk(**params), lambda t: cmd(amp * math.sin(2 * math.pi * f_hz * t)), settle + 10 / f_hz)
    keep = t - 1e-4 >= settle  # the set-point of sample k acts from k·h on
    tk = t[keep] - 1e-4
    X = np.c_[np.sin(2 * math.pi * f_hz * tk), np.cos(2 * math.pi * f_hz * tk), np.ones_like(tk)]
    c = np.linalg.lstsq(X, y[keep], rcond=None)[0]
    return math.hypot(c[0], c[1]) / amp


@pytest.mark.parametrize("kind", sorted(KINDS))
@pytest.mark.parametrize("bw,zeta", [(60.0, 0.7071), (100.0, 0.7071), (100.0, 0.5)])
def test_the_spool_follows_a_sine_set_point_with_the_declared_bandwidth(kind, bw, zeta):
    """The −3 dB frequency, measured from runs (a bisection over sine set-points), is the
    declared one at either damping: the sampled electronics widen it by at most 4 %
    (spool.py)."""
    kw = {"spool_bandwidth_hz": bw, "spool_damping": zeta}
    assert _gain(kind, bw / 10, **kw) == pytest.approx(1.0, abs=0.01)
    lo, hi = 0.7 * bw, 1.3 * bw
    assert _gain(kind, lo, **kw) > 1 / math.sqrt(2) > _gain(kind, hi, **kw)
    for _ in range(7):
        mid = 0.5 * (lo + hi)
        if _gain(kind, mid, **kw) > 1 / math.sqrt(2):
            lo = mid
        else:
            hi = mid
    f3 = 0.5 * (lo + hi)
    assert bw * 0.99 < f3 < bw * 1.04, f3
    # well above the bandwidth the second-order loop rolls off at 40 dB/decade
    assert _gain(kind, 4 * bw, **kw) < 0.1


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_a_small_step_settles_on_the_set_point_with_the_declared_damping(kind):
    mk, cmd = KINDS[kind]
    t, y, _ = _run(mk(spool_bandwidth_hz=100.0), lambda t: cmd(0.2), 0.05)
    # ζ = 0.7071: 4.3 % overshoot, no standing error (the electronics hold the set-point)
    assert (y.max() / 0.2 - 1.0) == pytest.approx(
        math.exp(-math.pi / math.sqrt(1.0 / 0.7071**2 - 1.0)), abs=0.01
    )
    assert y[-1] == pytest.approx(0.2, rel=1e-3)
    # the time to the first peak of the second-order loop: π/(ω_n √(1 − ζ²))
    wn = natural_frequency(100.0, 0.7071)
    assert t[np.argmax(y)] == pytest.approx(math.pi / (wn * math.sqrt(1 - 0.7071**2)), rel=0.05)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_a_set_point_beyond_full_opening_is_held_at_full_opening(kind):
    """The set-point range is ±x_v_max, although the stops allow 10 % more: with a spool gain
    that asks for 1.5× (pneumatic) or 2× (hydraulic) the travel at the full command, the
    electronics hold the spool at full opening."""
    mk, cmd = KINDS[kind]
    over = {"pneumatic_cylinder_valve": 3.0e-4, "hydraulic_motor": 2.5e-6}[kind]
    t, y, plant = _run(mk(K_v=over), lambda t: cmd(1.0) if t < 0.05 else cmd(-1.0), 0.1)
    assert plant.spool_loop.x_stop == pytest.approx(1.1 * plant.p["x_v_max"])
    assert y[(t > 0.03) & (t < 0.05)] == pytest.approx(1.0, abs=1e-3)
    assert y[t > 0.08] == pytest.approx(-1.0, abs=1e-3)
    assert np.abs(y).max() < 1.1  # the 4 % overshoot of a full step stays off the stops


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_a_full_step_is_force_limited_and_the_stops_hold(kind):
    mk, cmd = KINDS[kind]
    # an underdamped loop (ζ = 0.2: 53 % overshoot) drives the spool into its stops
    t, y, plant = _run(
        mk(spool_damping=0.2, spool_force_max=1.0, spool_mass=0.01),
        lambda t: cmd(1.0 if t < 0.05 else -1.0),
        0.1,
    )
    xvm = plant.p["x_v_max"]
    assert y.max() == pytest.approx(1.1) and y.min() == pytest.approx(-1.1)
    assert np.abs(y).max() <= 1.1 + 1e-12
    # the drive's limit: spool acceleration at most F_max / m_s = 100 m/s²
    h = plant.step_s
    acc = np.diff(y * xvm, 2) / (h * h)
    free = (np.abs(y[1:-1]) < 1.1 - 1e-9) & (np.abs(y[:-2]) < 1.1 - 1e-9) & (np.abs(y[2:]) < 1.1 - 1e-9)
    assert np.abs(acc[free]).max() <= 100.0 * (1 + 1e-6)
    assert np.abs(acc[free]).max() > 99.0  # a full step does use the whole force
    # so the first full opening takes at least √(2 x_v_max / a_max)
    t_open = t[np.argmax(y >= 1.0)]
    assert t_open >= math.sqrt(2 * xvm / 100.0)


def test_the_default_step_keeps_the_declared_bandwidth():
    sec = _pneumatic(spool_bandwidth_hz=300.0)
    sec["step_s"] = None  # the model's default, not the preset's
    plant = build_plant(sec, "test", seed=0)
    assert plant.step_s * natural_frequency(300.0, 0.7071) == pytest.approx(MAX_WH)
    # off: the eq. 11 lag, whose step the spool loop does not shorten
    sec["params"]["spool_loop"] = False
    assert build_plant(sec, "test", seed=0).step_s > 4 * plant.step_s


@pytest.mark.parametrize(
    "params,key",
    [
        ({"spool_bandwidth_hz": -5.0}, "plant.params.spool_bandwidth_hz"),
        ({"spool_bandwidth_hz": 2000.0}, "plant.params.spool_bandwidth_hz"),  # faster than its rate
        ({"spool_loop": "yes"}, "plant.params.spool_loop"),
        ({"spool_damping": 1.5}, "plant.params.spool_damping"),
        ({"spool_mass": 0.0}, "plant.params.spool_mass"),
        ({"spool_force_max": "strong"}, "plant.params.spool_force_max"),
        ({"spool_overtravel": -0.1}, "plant.params.spool_overtravel"),
    ],
)
def test_bad_spool_parameters_are_one_clear_error_naming_the_key(tmp_path, capsys, params, key):
    for mk, _ in KINDS.values():
        sec = mk(**params)
        with pytest.raises(ConfigError) as e:
            build_plant(sec, "test", seed=0)
        assert key in str(e.value)
    # through `grc-hil check`: one line naming the key, exit 2
    raw = yaml.safe_load(open(f"{PROFILE_DIR}/{CASCADE}.yaml", encoding="utf-8"))
    raw["plant"]["params"].update(params)
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(raw, allow_unicode=True), encoding="utf-8")
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0], err


def test_a_too_slow_electronics_update_names_the_step_it_needs():
    with pytest.raises(ConfigError) as e:
        build_plant(_pneumatic(spool_bandwidth_hz=2000.0), "test", seed=0)
    msg = str(e.value)
    assert "plant.step_s" in msg and "lower the bandwidth or the step" in msg


# --- the cascade profile -------------------------------------------------------------------


def test_the_cascade_profile_gives_grc_three_layers_and_the_valve_the_spool():
    p = load_profile(CASCADE)
    spec = p.control
    assert spec.n == 3 and spec.closed_by_device == 3 and spec.real_inputs == (2,)
    assert spec.commands == ("valve",)
    assert "spool" not in spec.signals_used  # the device closes the spool; GRC never sees it
    c = make_controller("grc", spec)
    (u,) = c.update([0.0, 0.0, 0.0], (0.1, 0.0, 0.0))  # 2 cm behind the reference: the valve opens
    assert 0.0 < u < spec.controls[2].u_max
    c = make_controller("grc", spec)
    (u,) = c.update([0.0, 0.0, -4.0], (0.1, 0.0, 0.0))  # and braking hard as well: fully
    assert u == spec.controls[2].u_max
    plant = build_plant(dict(p.plant), p.source, seed=0)
    assert plant.LOOP and plant.step_s * plant.spool_loop.wn <= MAX_WH


def test_grc_tracks_the_cylinder_in_cascade_form():
    p = load_profile(CASCADE)
    rec = []
    res = sim.run(p, bus="inproc", sinks=[lambda k, t, x, r, u, cmd, diag: rec.append(cmd["valve"])])
    m = res.metrics()
    to_mm = 1000.0 / p.control.states[0].scale  # x1 units → mm
    assert np.isfinite(res.x).all() and not res.faults
    assert res.ref[-1, 0] * to_mm == pytest.approx(100.0)  # 0 → 10 cm
    assert abs(res.x[-1, 0] - res.ref[-1, 0]) * to_mm < 5.0  # and there at the end
    assert m["max_error"] * to_mm < 10.0
    assert m["rms_error"] * to_mm < 5.0
    assert m["saturated_fraction"] < 0.01
    # the valve works in the loop: its set-point moves, and moves off neutral while moving
    cmd = np.array(rec)
    assert np.ptp(cmd) > 0.1 and np.all((cmd >= 0.0) & (cmd <= 10.0))


def test_grc_drives_the_wheel_in_cascade_form():
    """Experiment 2's wheel motor with the valve closing its spool loop: the first 20 s of
    the program (two speed steps, the grade) as well tracked as with GRC's spool layer."""
    p = load_profile("hda_wheel_motor_spool")
    assert p.control.n == 3 and p.control.commands == ("valve",)
    plant = build_plant(dict(p.plant), p.source, seed=0)
    assert plant.loop and plant.step_s * plant.spool_loop.wn <= MAX_WH
    full_p = load_profile("hda_wheel_motor")
    m = sim.run(p, bus="inproc", duration=20.0).metrics()
    full = sim.run(full_p, bus="inproc", duration=20.0).metrics()
    assert math.isfinite(m["rms_error"]) and m["saturated_fraction"] == 0.0
    # the errors in cm/s: the cascade form's ground speed is in its own unit (2.5 cm/s)
    to_cm = full_p.control.states[1].scale / p.control.states[1].scale
    assert m["rms_error"] * to_cm < 0.6  # cm/s ground speed
    assert m["rms_error"] * to_cm < 1.1 * full["rms_error"]
    assert m["max_error"] * to_cm < 1.1 * full["max_error"]
