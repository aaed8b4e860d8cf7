"""PID, MFAC and BSMC against known responses on small test plants."""

import math

import numpy as np
import pytest

from grc_hil.config.profile import parse_profile
from grc_hil.control import make_controller
from grc_hil.control.baseline import TuningError
from grc_hil.errors import ConfigError


def spec_for(kind="hda_cylinder", error_state="x1", rate=1000.0, limits=1e9, u_limits=None):
    """A ControlSpec of `kind` with wide limits (u_limits: {v: (lo, hi)} overrides)."""
    n = 4 if kind in ("pmsm_linear", "pmsm_rotary", "hda_motor_valve", "pda_valve") else 3
    real = {"pmsm_linear": (2, 3), "pmsm_rotary": (2, 3), "hda_motor_valve": (3,), "pda_valve": (3,)}.get(
        kind, (2,)
    )
    controls = {}
    for v in range(n):
        lo, hi = (u_limits or {}).get(v, (-limits, limits))
        c = {"u_min": lo, "u_max": hi, "k": 1.0, "eps": 1.0, "gamma": 0.001, "delta": 0.01, "unit": "-"}
        if v in real:
            c.update(command=f"c{v}", safe=0.0 if lo <= 0.0 <= hi else lo)
        controls[f"u{v}"] = c
    raw = {
        "name": "test",
        "kind": kind,
        "rate_hz": rate,
        "signals": {f"s{j}": {"unit": "-", "max_age_ms": 10} for j in range(1, n + 1)},
        "states": {f"x{j}": {"name": f"x{j}", "unit": "-", "signal": f"s{j}"} for j in range(1, n + 1)},
        "controls": controls,
        "reference": {"kind": "quintic", "q0": 0.0, "q1": 1.0, "duration": 1.0, "error_state": error_state},
    }
    return parse_profile(raw, "test.yaml").control


# --- PID --------------------------------------------------------------------------------


def _first_order(ctrl, a, b, r, steps, h, y0=0.0, sub=1):
    """ẏ = −a y + b u with u held over each period (exact ZOH), y fed as x2 of a
    velocity-error spec; returns y(k) before each update and u(k)."""
    y = y0
    ys, us = [], []
    e = math.exp(-a * h)
    for _ in range(steps):
        (u,) = ctrl.update([0.0, y, 0.0], (0.0, r, 0.0))
        ys.append(y)
        us.append(u)
        y = e * y + (1 - e) * b / a * u
    return np.array(ys), np.array(us)


def test_p_step_response_matches_the_closed_form():
    a, b, K, h, r = 2.0, 3.0, 1.5, 1e-3, 1.0
    spec = spec_for(error_state="x2")
    pid = make_controller("pid", spec, {"k": K, "ti": None})
    ys, _us = _first_order(pid, a, b, r, 3000, h)
    # discrete closed loop: y(k+1) = φ y(k) + (1 − φ)(b/a) K (r − y(k)), φ = e^{−a h}
    phi = math.exp(-a * h)
    g = (1 - phi) * b / a
    pole = phi - g * K
    y_inf = g * K * r / (1 - pole)
    k = np.arange(3000)
    want = y_inf * (1 - pole**k)
    assert ys == pytest.approx(want, abs=1e-9)
    # and it has the steady-state error of P control: r − y∞ = r / (1 + K b / a)
    assert r - ys[-1] == pytest.approx(r / (1 + K * b / a), rel=1e-3)


def test_pi_step_response_matches_the_closed_form():
    """PI with b = 1 on the ZOH first-order plant is a second-order linear recursion;
    compare with its solution by z-transform (computed through numpy's matrix power)."""
    a, b, K, Ti, h, r = 2.0, 3.0, 1.5, 0.2, 1e-3, 1.0
    spec = spec_for(error_state="x2")
    pid = make_controller("pid", spec, {"k": K, "ti": Ti})
    steps = 4000
    ys, _ = _first_order(pid, a, b, r, steps, h)
    phi = math.exp(-a * h)
    g = (1 - phi) * b / a
    # state [y, I]: u = K(r − y) + I; y+ = φ y + g u; I+ = I + (K h/Ti)(r − y)
    A = np.array([[phi - g * K, g], [-K * h / Ti, 1.0]])
    B = np.array([g * K * r, K * h / Ti * r])
    # closed form: s(k) = A^k s0 + (I − A)^{-1}(I − A^k) B
    inv = np.linalg.inv(np.eye(2) - A)
    for k in (1, 10, 100, 1000, 3999):
        Ak = np.linalg.matrix_power(A, k)
        s = inv @ (np.eye(2) - Ak) @ B
        assert ys[k] == pytest.approx(s[0], abs=1e-9)
    assert ys[-1] == pytest.approx(r, abs=1e-3)  # integral action removes the offset


def _windup_run(anti_windup):
    a, b, h = 1.0, 1.0, 1e-3
    spec = spec_for(error_state="x2", u_limits={2: (-1.0, 1.0)})
    pid = make_controller("pid", spec, {"k": 2.0, "ti": 0.5, "anti_windup": anti_windup})
    # a set-point the saturated plant cannot reach (y∞ = b/a·u_max = 1) for 10 s,
    # then one it can: 0.5
    e = math.exp(-a * h)
    y, ys, integ = 0.0, [], []
    for k in range(20000):
        r = 3.0 if k < 10000 else 0.5
        (u,) = pid.update([0.0, y, 0.0], (0.0, r, 0.0))
        assert -1.0 <= u <= 1.0
        integ.append(pid.diagnostics()["integral"])
        y = e * y + (1 - e) * b / a * u
        ys.append(y)
    return np.array(ys), np.array(integ)


def test_back_calculation_keeps_the_integrator_bounded_under_saturation():
    ys_aw, i_aw = _windup_run(True)
    ys_no, i_no = _windup_run(False)
    # during the long saturation the plain integrator grows without bound, the
    # back-calculated one settles where v is just beyond the limit
    assert np.max(np.abs(i_no[:10000])) > 20 * np.max(np.abs(i_aw[:10000]))
    assert np.max(np.abs(i_aw)) < 5.0
    # after release: target 0.5; the wound-up PID stays at the limit for seconds and
    # overshoots far more
    after_aw, after_no = ys_aw[10000:], ys_no[10000:]
    overshoot_aw = max(0.0, np.max(after_aw[2000:]) - 0.5)
    undershoot_no = 0.5 - np.min(after_no)
    assert np.mean(np.abs(after_aw[3000:6000] - 0.5)) < 0.02
    assert np.mean(np.abs(after_no[3000:6000] - 0.5)) > 5 * np.mean(np.abs(after_aw[3000:6000] - 0.5))
    assert overshoot_aw < 0.05
    assert undershoot_no > 0.2 or np.max(after_no[:3000]) > 0.9


def test_derivative_acts_on_the_measurement_only_with_c_zero():
    spec = spec_for(error_state="x2")
    pid = make_controller("pid", spec, {"k": 1.0, "ti": None, "td": 0.1, "n": 10, "b": 1.0})
    pid.update([0.0, 0.0, 0.0], (0.0, 0.0, 0.0))
    (u,) = pid.update([0.0, 0.0, 0.0], (0.0, 1.0, 0.0))  # set-point step, y still 0
    assert u == pytest.approx(1.0)  # only P = K·b·r: no derivative kick
    (u,) = pid.update([0.0, 0.1, 0.0], (0.0, 1.0, 0.0))  # measurement moves
    Td, N, h = 0.1, 10.0, 1e-3
    bd = Td * N / (Td + N * h)
    assert u == pytest.approx(0.9 - bd * 0.1)


def test_pid_on_pmsm_drives_u_q_and_holds_i_d_with_its_own_pi():
    spec = spec_for(kind="pmsm_linear", u_limits={2: (-300, 300), 3: (-300, 300)})
    pid = make_controller("pid", spec, {"k": 10.0, "ti": None, "aux_k": 2.0, "aux_ti": None})
    uq, ud = pid.update([0.5, 0.0, 7.0, 3.0], (1.0, 0.0, 0.0))
    assert uq == pytest.approx(10.0 * 0.5)  # position error only: ignores i_q
    assert ud == pytest.approx(-2.0 * 3.0)  # PI on i_d → 0
    with pytest.raises(TuningError, match="aux_k"):
        make_controller("pid", spec_for(), {"aux_k": 1.0})


@pytest.mark.parametrize(
    "name,tuning,key",
    [
        ("pid", {"kp": 1.0}, "kp"),
        ("pid", {"k": -1.0}, "k"),
        ("pid", {"k": "big"}, "k"),
        ("pid", {"b": 2.0}, "b"),
        ("pid", {"anti_windup": 1}, "anti_windup"),
        ("mfac", {"eta": 3.0}, "eta"),
        ("mfac", {"rho": 0.0}, "rho"),
        ("mfac", {"phi0": 0.0}, "phi0"),
        ("mfac", {"decimation": 1.5}, "decimation"),
        ("bsmc", {"c": [1.0, 2.0, 3.0]}, "c"),
        ("bsmc", {"phi": 0.0}, "phi"),
        ("bsmc", {"g": 0.0}, "g"),
        ("bsmc", {"tde": "yes"}, "tde"),
        ("bsmc", {"c": float("nan")}, "c"),
    ],
)
def test_bad_tuning_is_a_config_error_naming_the_key(name, tuning, key):
    spec = spec_for(error_state="x2")  # BSMC chain x2, x3: two levels
    with pytest.raises(ConfigError) as exc:
        make_controller(name, spec, tuning)
    assert exc.value.path == f"controllers.{name}.{key}"
    assert isinstance(exc.value, ValueError)
    assert exc.value.with_source("p.yaml").source == "p.yaml"


def test_every_baseline_stays_within_its_limits_on_random_input():
    rng = np.random.default_rng(3)
    for kind in ("hda_cylinder", "pmsm_linear", "hda_motor_valve"):
        spec = spec_for(kind=kind, limits=0.7)
        for name, t in (
            ("pid", {"k": 50.0, "ti": 0.01, "td": 0.01}),
            ("mfac", {"rho": 1.0}),
            ("bsmc", {"c": 50.0, "eta": 10.0, "tde": True}),
        ):
            c = make_controller(name, spec, t)
            for _ in range(500):
                out = c.update(list(rng.normal(0, 100, spec.n)), tuple(rng.normal(0, 100, 3)))
                assert len(out) == len(spec.real_inputs)
                assert all(-0.7 <= v <= 0.7 for v in out), (kind, name, out)
            c.reset()


# --- MFAC -------------------------------------------------------------------------------


def test_mfac_estimator_converges_to_the_gain_of_a_static_linear_plant():
    """y(k+1) = g·u(k) + noise: the pseudo-partial derivative is g exactly."""
    g = 2.5
    rng = np.random.default_rng(0)
    spec = spec_for(error_state="x2")
    m = make_controller(
        "mfac", spec, {"eta": 1.0, "mu": 0.01, "rho": 0.6, "lam": 1.0, "phi0": 0.5, "eps_r": 1e-6}
    )
    y, phis, errs = 0.0, [], []
    for k in range(3000):
        r = math.sin(2 * math.pi * k / 500.0) + 0.5 * math.copysign(1.0, math.sin(k / 90.0))
        (u,) = m.update([0.0, y, 0.0], (0.0, r, 0.0))
        y = g * u + 1e-4 * rng.normal()
        phis.append(m.diagnostics()["phi_hat"])
        errs.append(abs(y - r))
    phis = np.array(phis[1000:])
    assert np.median(np.abs(phis - g)) < 0.05
    assert m.diagnostics()["phi_hat"] == pytest.approx(g, rel=0.1)


def test_mfac_resets_when_the_estimate_changes_sign():
    spec = spec_for(error_state="x2")
    m = make_controller("mfac", spec, {"eta": 2.0, "mu": 1e-6, "phi0": 1.0, "eps_r": 1e-9})
    m.update([0.0, 0.0, 0.0], (0.0, 1.0, 0.0))  # u(1) > 0
    # the plant answers the positive step by moving the wrong way: φ̂ would go negative
    m.update([0.0, -5.0, 0.0], (0.0, 1.0, 0.0))
    d = m.diagnostics()
    assert d["phi_hat"] == 1.0 and d["resets"] == 1


def test_mfac_tracks_a_first_order_plant_with_clipped_memory():
    spec = spec_for(error_state="x2", u_limits={2: (-1.0, 1.0)})
    m = make_controller("mfac", spec, {"eta": 0.5, "mu": 1.0, "rho": 0.5, "lam": 0.01, "phi0": 0.01})
    a, b, h = 1.0, 1.0, 1e-3
    ys, us = _first_order(m, a, b, 5.0, 3000, h)  # unreachable: saturates
    assert np.all(us <= 1.0) and m.u == 1.0
    # the remembered u is the clipped one: one step down the command leaves the limit
    _first_order(m, a, b, 0.0, 1, h, y0=ys[-1])
    assert m.u < 1.0


# --- BSMC -------------------------------------------------------------------------------


def test_bsmc_reaches_its_boundary_layer_on_a_double_integrator():
    """Chain x2 → x3 → u: ẋ2 = x3, ẋ3 = u + d(t), |d| ≤ 2; velocity reference a sine."""
    spec = spec_for(error_state="x2")
    Phi, eta = 0.05, 6.0
    c = make_controller("bsmc", spec, {"c": [4.0, 10.0], "g": 1.0, "eta": eta, "phi": Phi, "tau_f": 0.005})
    h, sub = 1e-3, 10
    x2, x3 = 1.0, -2.0  # start well outside the layer
    s_hist = []
    for k in range(8000):
        t = k * h
        ref = (0.0, math.sin(t), math.cos(t))
        (u,) = c.update([0.0, x2, x3], ref)
        s_hist.append(c.diagnostics()["s"])
        for i in range(sub):
            ts = t + i * h / sub
            d = 2.0 * math.sin(5 * ts) * math.copysign(1.0, math.cos(0.7 * ts))
            x2 += h / sub * x3
            x3 += h / sub * (u + d)
    s_hist = np.abs(np.array(s_hist))
    assert s_hist[0] > 10 * Phi
    inside = np.nonzero(s_hist <= Phi)[0]
    assert inside.size and inside[0] < 2000  # reached in finite time ...
    assert np.all(s_hist[inside[0] :] <= 1.05 * Phi)  # ... and stays there
    assert abs(x2 - math.sin(8.0)) < 0.05


def test_bsmc_tde_estimates_a_constant_disturbance():
    spec = spec_for(error_state="x2")
    c = make_controller("bsmc", spec, {"c": [4.0, 10.0], "eta": 0.0, "tde": True, "tde_tau": 0.01})
    h, x2, x3 = 1e-3, 0.0, 0.0
    for _k in range(3000):
        (u,) = c.update([0.0, x2, x3], (0.0, 0.0, 0.0))
        x2 += h * x3
        x3 += h * (u + 3.0)
    assert c.diagnostics()["f_hat"] == pytest.approx(3.0, rel=0.05)
    assert abs(x2) < 0.01


def test_bsmc_chain_on_a_pmsm_spans_position_to_i_q():
    spec = spec_for(kind="pmsm_linear")
    c = make_controller("bsmc", spec, {"c": [1.0, 2.0, 3.0]})
    assert c.levels == 3 and c.m == 2
    with pytest.raises(TuningError, match="one per level"):
        make_controller("bsmc", spec, {"c": [1.0, 2.0]})
