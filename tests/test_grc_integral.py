"""GRC's integral layers (`integral: C` on x_j, law `ui<j>`): the paper's subsystem 1-2
pair reused outside a layer (eqs. 20–22), its anti-windup and reset, the literal form
without it, the profile's errors, and Experiment 1's salient motor on real runs."""

import dataclasses
import json

import numpy as np
import pytest

from grc_hil.analysis import robustness as rb
from grc_hil.analysis import sim
from grc_hil.cli import main
from grc_hil.config.profile import PROFILE_DIR, load_profile, parse_profile
from grc_hil.control import make_controller


def pmsm_profile(c_d=5.0, k=6.0, limits=1e9, u_lim=1e9, literal=False, integral=True, gamma=1e-9, delta=1e-9):
    """A bare pmsm_linear spec (unit scales) with an integral layer on x4 (i_d)."""
    law = {"k": k, "eps": 1.0, "gamma": gamma, "delta": delta, "unit": "-"}
    controls = {f"u{v}": {"u_min": -u_lim, "u_max": u_lim, **law} for v in range(4)}
    for v in (2, 3):
        controls[f"u{v}"].update(command=f"c{v}", safe=0.0)
    states = {f"x{j}": {"name": f"x{j}", "unit": "-", "signal": f"s{j}"} for j in range(1, 5)}
    if integral:
        states["x4"]["integral"] = c_d
        controls["ui4"] = {"u_min": -limits, "u_max": limits, **law}
    raw = {
        "name": "t",
        "kind": "pmsm_linear",
        "rate_hz": 1000.0,
        "literal": literal,
        "signals": {f"s{j}": {"unit": "-", "max_age_ms": 10} for j in range(1, 5)},
        "states": states,
        "controls": controls,
        "reference": {"kind": "quintic", "q0": 0.0, "q1": 1.0, "duration": 1.0},
    }
    return parse_profile(raw, "t.yaml")


def test_the_integral_layer_is_the_1_2_pair_form():
    """Two steps by hand: z_I = C·∫x4 dt, u_I = −½k z_I, z4 = x4 − Sat(u_I),
    u_d = −½k z4 − z_I (χ̂ ≈ 0 with γ, δ ≈ 0)."""
    c = make_controller("grc", pmsm_profile(c_d=5.0, k=6.0).control)
    x4, dt, g = 0.4, 1e-3, 3.0
    _, ud = c.update([0.0, 0.0, 0.0, x4], (0.0, 0.0, 0.0))
    assert ud == pytest.approx(-g * x4)  # z_I = 0 at the first step
    assert c.z_I[3] == pytest.approx(5.0 * x4 * dt)  # advanced after use
    _, ud = c.update([0.0, 0.0, 0.0, x4], (0.0, 0.0, 0.0))
    z_i = 5.0 * x4 * dt
    u_i = -g * z_i
    assert c.u_I[3] == pytest.approx(u_i) and c.u_I_sat[3] == pytest.approx(u_i)
    assert c.z[3] == pytest.approx(x4 - u_i)
    assert ud == pytest.approx(-g * (x4 - u_i) - z_i)
    d = c.diagnostics()["integral"]["ui4"]
    assert d["z"] == pytest.approx(2 * z_i) and d["u_sat"] == pytest.approx(u_i)


def _coupled_d_axis(spec, steps=4000, coupling=2.0, alpha=200.0):
    """x4' = α·u_d + d (a d axis pushed by a constant coupling d), Euler at the spec's rate;
    the controller sees x4 only. Returns x4 at the end."""
    c = make_controller("grc", spec)
    dt = 1.0 / spec.rate_hz
    x4 = 0.0
    for _ in range(steps):
        _, ud = c.update([0.0, 0.0, 0.0, x4], (0.0, 0.0, 0.0))
        x4 += dt * (alpha * ud + coupling)
    return x4


def test_a_constant_coupling_is_driven_to_zero_where_the_proportional_layer_lets_it_through():
    prop = _coupled_d_axis(pmsm_profile(integral=False).control)
    assert prop == pytest.approx(2.0 / (200.0 * 3.0), rel=1e-3)  # d / g: the proportional offset
    held = _coupled_d_axis(pmsm_profile(c_d=20.0).control)
    assert abs(held) < 1e-3 * abs(prop)


def test_a_clipped_command_does_not_wind_the_integral_up():
    """u_d at its limit while x4 stays off zero: z_I does not grow in the direction that
    drives u_d further into its limit; once x4 changes sign it integrates again."""
    c = make_controller("grc", pmsm_profile(c_d=50.0, u_lim=0.5).control)
    for _ in range(500):
        _, ud = c.update([0.0, 0.0, 0.0, -1.0], (0.0, 0.0, 0.0))  # asks u_d ≈ +3 > 0.5
        assert ud == 0.5
    assert c.z_I[3] == 0.0  # frozen from the first clipped step on
    free = make_controller("grc", pmsm_profile(c_d=50.0).control)
    for _ in range(500):
        free.update([0.0, 0.0, 0.0, -1.0], (0.0, 0.0, 0.0))
    assert free.z_I[3] < -20.0  # without the limit it would have wound up
    # clipped at the other limit the same holds; inside the limits it integrates again
    c.update([0.0, 0.0, 0.0, 1.0], (0.0, 0.0, 0.0))  # u_d ≈ −3, clipped at −0.5
    assert c.z_I[3] == 0.0
    _, ud = c.update([0.0, 0.0, 0.0, 0.1], (0.0, 0.0, 0.0))
    assert -0.5 < ud < 0.0 and c.z_I[3] == pytest.approx(50.0 * 0.1 * 1e-3)


def test_reset_clears_the_integral_and_its_adaptive_gain():
    spec = pmsm_profile(c_d=50.0, gamma=0.5, delta=0.2).control
    c = make_controller("grc", spec)
    fresh = make_controller("grc", spec)
    for _ in range(200):
        c.update([0.0, 0.0, 0.0, 0.7], (0.0, 0.0, 0.0))
    assert c.z_I[3] != 0.0 and c.chi_I[3] > 0.0
    c.reset()
    assert c.z_I == [0.0] * 4 and c.chi_I == [0.0] * 4 and c.u_I == [0.0] * 4
    x = [0.1, -0.2, 0.3, 0.7]
    assert c.update(x, (0.0, 0.0, 0.0)) == fresh.update(x, (0.0, 0.0, 0.0))


def test_the_literal_form_runs_no_integral_layer():
    """`literal: true` on a profile declaring integral layers gives, bit for bit, the
    literal controller of the same profile without them."""
    with_layer = make_controller("grc", pmsm_profile(c_d=50.0, literal=True).control)
    without = make_controller("grc", pmsm_profile(integral=False, literal=True).control)
    rng = np.random.default_rng(3)
    for _ in range(300):
        x = list(rng.normal(size=4))
        ref = tuple(rng.normal(size=3))
        assert with_layer.update(x, ref) == without.update(x, ref)
    assert "integral" not in with_layer.diagnostics()
    # and the tuning {"literal": true} on the shipped Exp. 1 profile does the same
    spec = load_profile("pmsm_linear_eda").control
    bare = dataclasses.replace(spec, states=tuple(dataclasses.replace(s, integral=None) for s in spec.states))
    a = make_controller("grc", spec, {"literal": True})
    b = make_controller("grc", bare, {"literal": True})
    for _ in range(100):
        x = list(rng.normal(size=4))
        assert a.update(x, (0.0, 0.0, 0.0)) == b.update(x, (0.0, 0.0, 0.0))


BAD = [
    ("scale: 0.022,\n       integral: 40.0}", "scale: 0.022,\n       integral: -4.0}", "states.x4.integral"),
    ("scale: 0.022,\n       integral: 40.0}", "scale: 0.022,\n       integral: fast}", "states.x4.integral"),
    ("scale: 0.022,\n       integral: 40.0}", "scale: 0.022,\n       integral: 1.0e6}", "states.x4.integral"),
    ("scale: 0.022,\n       integral: 40.0}", "scale: 0.022}", "controls.ui4"),  # a law with no layer
    ("  ui4: {unit: 45.5 A, u_min: -9.7,", "  uiX: {unit: 45.5 A, u_min: -9.7,", "controls.uiX"),
    (
        "  ui4: {unit: 45.5 A, u_min: -9.7, u_max: 9.7,",
        "  ui4: {unit: 45.5 A, u_min: 9.7, u_max: 9.7,",
        "ui4",
    ),
    (
        "  ui4: {unit: 45.5 A, u_min: -9.7, u_max: 9.7, k: 35,",
        "  ui4: {unit: 45.5 A, u_min: -9.7, u_max: 9.7, k: -35,",
        "ui4.k",
    ),
    (
        "  x1: {name: x_L, unit: cm, signal: position, scale: 100.0}",
        "  x1: {name: x_L, unit: cm, signal: position, scale: 100.0, integral: 3.0}",
        "states.x1.integral",
    ),
]


@pytest.mark.parametrize("old,new,where", BAD)
def test_a_bad_integral_layer_is_one_clear_line(tmp_path, capsys, old, new, where):
    text = open(f"{PROFILE_DIR}/pmsm_linear_eda.yaml", encoding="utf-8").read()
    assert old in text
    path = tmp_path / "bad.yaml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and where in err[0] and "Traceback" not in err[0], err


def test_a_layer_declared_without_its_law_is_one_clear_line(tmp_path, capsys):
    text = open(f"{PROFILE_DIR}/pmsm_linear_eda.yaml", encoding="utf-8").read()
    line = next(ln for ln in text.splitlines(keepends=True) if ln.startswith("  ui4:"))
    path = tmp_path / "bad.yaml"
    path.write_text(text.replace(line, ""), encoding="utf-8")
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "controls.ui4" in err[0] and "missing" in err[0], err


def test_check_explains_the_layer_and_lists_the_departure(capsys):
    assert main(["check", "pmsm_linear_eda"]) == 0
    out = capsys.readouterr().out
    assert "integral layer ui4: z_I = 40·∫(x4 − x4d) dt" in out
    assert "integral layer ui3: z_I = 8·∫(x3 − x3d) dt" in out
    assert "Integral layers, not in Table 1" in out
    assert main(["check", "pmsm_linear_eda", "--json"]) == 0
    layers = json.loads(capsys.readouterr().out)["profiles"][0]["integral_layers"]
    assert layers == {
        "x3": {"control": "ui3", "C": 8.0, "u_min": -9.7, "u_max": 9.7, "run": True},
        "x4": {"control": "ui4", "C": 40.0, "u_min": -9.7, "u_max": 9.7, "run": True},
    }
    assert main(["check", "hda_cylinder", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["profiles"][0]["integral_layers"] == {}


def _id_and_error(profile, duration=3.0):
    """A real run of Experiment 1 through the peak speed (t = 2.5 s): RMS and mean i_d [A]
    while moving (1.5–3 s) and the RMS position error [mm]."""
    res = sim.run(profile, "grc", duration=duration, seed=0, bus="inproc")
    s = profile.control.states
    rate = int(profile.control.rate_hz)
    i_d = res.x[int(1.5 * rate) : int(3.0 * rate), 3] / s[3].scale
    return float(np.sqrt(np.mean(i_d**2))), float(np.mean(i_d)), res.metrics()["rms_error"] * 10.0


def test_the_integral_layer_holds_the_salient_motors_i_d_where_the_proportional_one_does_not():
    """Experiment 1 at its 1 kHz on the preset's salient motor (L_d = 0.37 mH, L_q = 1.2 mH):
    the shipped profile holds i_d at 0 within the sensor noise and tracks to a tenth of a
    mm; the same profile with the integral layers removed (the proportional layers of
    eq. 21) lets i_d through at tens of amperes, the (L_q − L_d)·i_d flux loss stalls the
    lift and the error grows to centimetres."""
    p = load_profile("pmsm_linear_eda")
    assert p.control.rate_hz == 1000.0 and "params" not in p.plant  # the preset's own motor
    spec = p.control
    bare = dataclasses.replace(spec, states=tuple(dataclasses.replace(s, integral=None) for s in spec.states))
    rms_id, mean_id, err = _id_and_error(p)
    assert rms_id < 5.0 and abs(mean_id) < 1.0 and err < 0.2, (rms_id, mean_id, err)
    rms_id, mean_id, err = _id_and_error(dataclasses.replace(p, control=bare))
    assert rms_id > 30.0 and mean_id > 30.0 and err > 10.0, (rms_id, mean_id, err)


def test_the_harness_counts_an_integral_layer_as_a_virtual_control():
    p = load_profile("pmsm_linear_eda")
    m = rb.run_metrics(p, "grc", {}, None, duration=1.0)
    assert set(m["virtual_saturated"]) == {"u0", "u1", "ui3", "ui4"}
    tight = dataclasses.replace(
        p.control,
        states=tuple(
            dataclasses.replace(
                s,
                integral=dataclasses.replace(
                    s.integral, law=dataclasses.replace(s.integral.law, u_min=-1e-6, u_max=1e-6)
                ),
            )
            if s.integral is not None
            else s
            for s in p.control.states
        ),
    )
    m = rb.run_metrics(dataclasses.replace(p, control=tight), "grc", {}, None, duration=1.0)
    assert m["virtual_saturated"]["ui4"] > 0.5  # a layer held at a tiny limit is seen there


#: the adversarial plant `rb.harness(load_profile('pmsm_rotary_eda'), 'grc', n=32, search=True)`
#: finds (every factor at a bound of the box, the load at 1.5×)
ROTARY_ADVERSARIAL = {
    "R_s": 1.3,
    "L_d": 0.7,
    "L_q": 1.3,
    "psi": 0.7,
    "J_m": 1.3,
    "b_m": 1.3,
    "J_load": 1.3,
    "b_load": 1.3,
    "F_c": 1.3,
    "load": 1.5,
}


def _without_integral(profile, j):
    """The profile with x_j's integral layer removed (its proportional layer of eq. 21)."""
    spec = profile.control
    states = tuple(
        dataclasses.replace(s, integral=None) if i == j - 1 else s for i, s in enumerate(spec.states)
    )
    return dataclasses.replace(profile, control=dataclasses.replace(spec, states=states))


def test_the_rotary_pmsm_at_1khz_needs_both_integral_layers_on_the_adversarial_plant():
    """pmsm_rotary_eda at the paper's 1 kHz on its salient motor: with its integral layers
    on i_q and i_d the harness's adversarial plant passes (within the harness's bounds of
    the nominal run, no control at a limit) and tracks to a few mrad; without either one
    (the proportional layer of eq. 21 for that current) the same plant fails against that
    profile's own nominal run, and without both (the proportional layers that failed at
    1 kHz before) it fails by an order of magnitude."""
    p = load_profile("pmsm_rotary_eda")
    assert p.control.rate_hz == 1000.0 and "params" not in p.plant  # the preset's own motor
    assert [s.integral is not None for s in p.control.states] == [False, False, True, True]
    to_mrad = 1e3 / p.control.states[0].scale

    def adversarial(q):
        nominal = rb.run_metrics(q, "grc", {}, None)
        m = rb.run_metrics(q, "grc", {}, ROTARY_ADVERSARIAL)
        return rb.verdict(m, nominal), m["rms_error"] * to_mrad

    v, rms = adversarial(p)
    assert v["ok"] and rms < 5.0, (v, rms)
    for j in (3, 4):
        v, _ = adversarial(_without_integral(p, j))
        assert not v["ok"] and v["score"] > 1.5, (j, v)  # the verdict fails above 1
    v, _ = adversarial(_without_integral(_without_integral(p, 3), 4))
    assert not v["ok"] and v["score"] > 10.0, v
