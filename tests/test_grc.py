"""GRC, eqs. 19–22: closed-form checks and the bounded-ball property of the proof."""

import math

import numpy as np
import pytest

from grc_hil.config.profile import parse_profile
from grc_hil.control import make_controller
from grc_hil.control.grc import chi_hat_step
from grc_hil.control.saturation import sat, sat_coefficients


def chain_profile(
    kind="hda_cylinder", k=10.0, eps=1.0, gamma=0.001, delta=0.01, rate=1000.0, limits=1e9, chi0=0.0
):
    n = 4 if kind in ("pmsm_linear", "pmsm_rotary", "hda_motor_valve", "pda_valve") else 3
    real = {"pmsm_linear": (2, 3), "pmsm_rotary": (2, 3), "hda_motor_valve": (3,), "pda_valve": (3,)}.get(
        kind, (2,)
    )
    controls = {}
    ks = list(k) if isinstance(k, (list, tuple)) else [k] * n
    for v in range(n):
        c = {
            "u_min": -limits,
            "u_max": limits,
            "k": ks[v],
            "eps": eps,
            "gamma": gamma,
            "delta": delta,
            "unit": "-",
            "chi_hat0": chi0,
        }
        if v in real:
            c.update(command=f"c{v}", safe=0.0)
        controls[f"u{v}"] = c
    raw = {
        "name": "test",
        "kind": kind,
        "rate_hz": rate,
        "signals": {f"s{j}": {"unit": "-", "max_age_ms": 10} for j in range(1, n + 1)},
        "states": {f"x{j}": {"name": f"x{j}", "unit": "-", "signal": f"s{j}"} for j in range(1, n + 1)},
        "controls": controls,
        "reference": {"kind": "quintic", "q0": 0.0, "q1": 1.0, "duration": 1.0},
    }
    return parse_profile(raw, "test.yaml")


def test_adaptive_law_exact_solution_for_constant_z():
    eps, gamma, delta, z, chi0 = 1.0, 0.5, 0.2, 3.0, 0.4
    a, b = gamma * delta, 0.5 * eps * gamma * z * z
    for t in (0.01, 0.5, 3.0, 40.0):
        want = chi0 * math.exp(-a * t) + b / a * (1 - math.exp(-a * t))
        assert chi_hat_step(chi0, z, eps, gamma, delta, t) == pytest.approx(want, rel=1e-12)
    # the controller integrates it the same way step after step (z1 held by a constant error)
    p = chain_profile(k=2.0, eps=eps, gamma=gamma, delta=delta, rate=100.0, chi0=chi0)
    c = make_controller("grc", p.control)
    steps = 250
    for _ in range(steps):
        c.update([z, 0.0, 0.0], (0.0, 0.0, 0.0))  # x1 − x_d = z
    t = steps / 100.0
    want = chi0 * math.exp(-a * t) + b / a * (1 - math.exp(-a * t))
    assert c.chi_hat[0] == pytest.approx(want, rel=1e-9)
    # the stationary value is ε z² / (2 δ)
    assert chi_hat_step(0.0, z, eps, gamma, delta, 1e6) == pytest.approx(eps * z * z / (2 * delta))


def test_control_signals_for_given_z():
    k, eps, chi0 = 4.0, 0.5, 2.0
    p = chain_profile(k=k, eps=eps, chi0=chi0, gamma=1e-9, delta=1e-9)
    c = make_controller("grc", p.control)
    x, ref = [0.3, -0.1, 0.7], (0.1, 0.2, 0.0)
    out = c.update(x, ref)
    g = 0.5 * (k + eps * chi0)
    z1 = 0.3 - 0.1
    u0 = -g * z1
    z2 = -0.1 - 0.2 - u0
    u1 = -g * z2 - z1  # eq. 21, v = 1
    z3 = 0.7 - u1  # x3d = Sat(u1)
    u2 = -g * z3
    assert c.z == pytest.approx([z1, z2, z3])
    assert c.u == pytest.approx([u0, u1, u2])
    assert out == pytest.approx([u2])


def test_pmsm_d_axis_tracks_zero_through_its_own_input():
    p = chain_profile(kind="pmsm_linear", k=6.0, gamma=1e-9, delta=1e-9)
    c = make_controller("grc", p.control)
    uq, ud = c.update([0.0, 0.0, 0.0, 2.0], (0.0, 0.0, 0.0))
    assert ud == pytest.approx(-3.0 * 2.0)  # z4 = i_d − 0
    assert uq == pytest.approx(0.0)
    assert p.control.commands == ("c2", "c3")


def test_hda_valve_chain_uses_u2_as_spool_reference():
    p = chain_profile(kind="hda_motor_valve", k=2.0, gamma=1e-9, delta=1e-9)
    c = make_controller("grc", p.control)
    (u3,) = c.update([0.0, 0.0, 0.0, 0.5], (0.0, 0.0, 0.0))
    assert c.z[3] == pytest.approx(0.5 - c.u_sat[2])
    assert u3 == pytest.approx(-1.0 * c.z[3])


@pytest.mark.parametrize("u", [-1e6, -3.0, -2.0, -1.999, 0.0, 1.0, 2.5, 2.5001, 7.0, 1e6])
def test_sat_is_a_clip_and_matches_s1_u_plus_s2(u):
    lo, hi = -2.0, 2.5
    s1, s2 = sat_coefficients(u, lo, hi)
    assert s1 * u + s2 == pytest.approx(sat(u, lo, hi), abs=1e-9)
    assert sat(u, lo, hi) == min(max(u, lo), hi)
    if lo <= u <= hi:
        assert (s1, s2) == (1.0, 0.0)
    else:
        assert s1 == pytest.approx(1.0 / (abs(u) + 1.0)) and 0 < s1 < 1


def test_every_control_signal_stays_within_its_limits():
    p = chain_profile(kind="hda_motor_valve", k=50.0, limits=0.3)
    c = make_controller("grc", p.control)
    rng = np.random.default_rng(1)
    for _ in range(2000):
        out = c.update(list(rng.normal(0, 100, 4)), tuple(rng.normal(0, 100, 3)))
        assert all(-0.3 <= v <= 0.3 for v in c.u_sat)
        assert -0.3 <= out[0] <= 0.3


def _chain_sup_error(k, seed=0, T=6.0, rate=2000.0):
    """Chain of integrators with unknown positive gains α and a bounded disturbance:
    ẋ1 = α1 x2 + D1, ẋ2 = α2 x3 + D2, ẋ3 = α3 u + D3; GRC tracks a sine.

    The layers get k·(1, 3, 9): GRC drops the derivative of each virtual control, so an
    inner layer must be faster than the one it serves. For unit α the linearised loop is
    s³ + g2 s² + g2 g1 s + g2 (g0 g1 + 1) and Routh asks g2 > g0 + 1/g1; with equal gains
    it is never met. Profiles scale their states so that the energy-conversion layers
    are the fast ones, as they are physically."""
    rng = np.random.default_rng(seed)
    a1, a2, a3 = rng.uniform(0.5, 2.0, 3)
    p = chain_profile(k=(k, 3 * k, 9 * k), rate=rate, gamma=0.001, delta=0.01)
    c = make_controller("grc", p.control)
    dt = 1.0 / rate
    sub = 10
    h = dt / sub
    x = np.zeros(3)
    errs = []
    for i in range(int(T * rate)):
        t = i * dt
        ref = (0.5 * math.sin(t), 0.5 * math.cos(t), -0.5 * math.sin(t))
        (u,) = c.update(list(x), ref)
        for s in range(sub):
            ts = t + s * h
            d = 0.3 * np.array([math.sin(3 * ts), math.cos(2 * ts), 1.0])
            dx = np.array([a1 * x[1], a2 * x[2], a3 * u]) + d
            x = x + h * dx
        if t > T / 2:
            errs.append(abs(x[0] - 0.5 * math.sin(t + dt)))
    return max(errs)


@pytest.mark.slow
def test_tracking_error_ball_shrinks_as_k_grows():
    for seed in (0, 1, 2):
        sups = [_chain_sup_error(k, seed=seed) for k in (2.0, 4.0, 8.0)]
        assert all(math.isfinite(s) for s in sups)
        assert sups[0] > sups[1] > sups[2], (seed, sups)
        assert sups[2] < 0.5 * sups[0], (seed, sups)


def test_equal_layer_gains_violate_the_routh_condition():
    """The reason for the layered gains above, shown by the same plant."""
    g = 8.0
    poly = [1.0, g, g * g, g * (g * g + 1)]
    assert np.max(np.roots(poly).real) > 0
