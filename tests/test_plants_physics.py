"""Physical sanity of the plant emulators: statics, steady states, energy, bounds."""

from __future__ import annotations

import math
import random

import pytest

from grc_hil.emulation.plants import build_plant, load_preset

QUIET = {"supply": {}, "sensors": {}}


def preset(name: str, **over) -> dict:
    sec = load_preset(name)
    sec.update(QUIET)
    for k, v in over.items():
        if k == "params":
            sec["params"] = {**sec["params"], **v}
        else:
            sec[k] = v
    return sec


def run(plant, cmd, seconds, dt=1e-3):
    for _ in range(int(round(seconds / dt))):
        plant.step(cmd, dt)
    return plant.truth()


# --- statics ----------------------------------------------------------------------------


@pytest.mark.parametrize("F", [5000.0, 20000.0, -15000.0])
def test_stalled_cylinder_load_pressure_is_force_over_area(F):
    # closed valve, no leakage: the oil springs compress until A·P_l carries the load
    sec = preset(
        "hda_cylinder", load=[{"kind": "constant", "value": F}], initial={}, params={"C_t": 0.0, "F_c": 0.0}
    )
    p = build_plant(sec, "t")
    tr = run(p, {"valve": 0.0}, 4.0)
    A = sec["params"]["A"]
    assert abs(tr["velocity"]) < 1e-6
    assert tr["p_l"] == pytest.approx(F / A, rel=2e-3)
    assert tr["p_a"] - tr["p_b"] == pytest.approx(tr["p_l"])


def test_stalled_hydraulic_motor_load_pressure_is_torque_over_displacement():
    sec = preset(
        "hda_wheel_motor",
        load=[{"kind": "constant", "value": 60.0}],
        params={"C_t": 0.0, "tau_c": 0.0, "rolling_coeff": 0.0, "b": 20.0},
    )
    p = build_plant(sec, "t")
    tr = run(p, {"valve": 0.0}, 8.0)
    assert abs(tr["velocity"]) < 1e-4
    assert tr["p_l"] == pytest.approx(60.0 / sec["params"]["D"], rel=2e-3)
    assert tr["p_a"] - tr["p_b"] == pytest.approx(tr["p_l"])
    assert tr["p_a"] + tr["p_b"] == pytest.approx(sec["params"]["P_s"] + sec["params"]["P_r"])


def test_pneumatic_cylinder_holds_force_balance_at_rest():
    F = 150.0
    sec = preset("pda_cylinder", load=[{"kind": "constant", "value": F}], params={"F_c": 0.0})
    p = build_plant(sec, "t")
    tr = run(p, {"valve": 5.0}, 2.0)  # neutral: both chambers closed
    A1 = math.pi * 0.032**2 / 4
    A2 = A1 - math.pi * 0.012**2 / 4
    net = tr["p_a"] * A1 - tr["p_b"] * A2 - 101325.0 * (A1 - A2)
    assert abs(tr["velocity"]) < 1e-4
    assert net == pytest.approx(F, rel=1e-3)


# --- motors -------------------------------------------------------------------------------


def _series_steady_state(p: dict, V: float, tau_load: float) -> tuple[float, float]:
    """Solve V = R i + ω φ(i), φ(i)·i = b ω + τ_fs tanh(ω/ω_s) + τ_L/(η N) for (i, ω)."""
    R = p["R_a"] + p["R_f"]
    N, eta = p["gear_ratio"], p["efficiency"]
    b = p["b_m"] + p["b_load"] / (eta * N * N)
    phi = lambda i: p["phi_sat"] * math.tanh(p["k_phi"] * i / p["phi_sat"])

    def torque_gap(i):  # motor torque minus resistance at the speed the voltage gives
        w = (V - R * i) / phi(i)
        return phi(i) * i - (b * w + p["tau_fs"] * math.tanh(w / p["omega_s"]) + tau_load / (eta * N))

    lo, hi = 1e-3, V / R * 0.999
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if torque_gap(mid) > 0:
            hi = mid
        else:
            lo = mid
    i = 0.5 * (lo + hi)
    return i, (V - R * i) / phi(i)


@pytest.mark.parametrize("V,tau", [(60.0, 50.0), (30.0, 20.0), (48.0, 10.0)])
def test_series_motor_steady_state_follows_the_equations(V, tau):
    sec = preset("universal_motor_eda", load=[{"kind": "constant", "value": tau}])
    p = build_plant(sec, "t")
    tr = run(p, {"voltage": V}, 15.0)  # mechanical time constant of seconds at light load
    i, w = _series_steady_state(sec["params"], V, tau)
    assert tr["current"] == pytest.approx(i, rel=2e-3)
    assert tr["motor_velocity"] == pytest.approx(w, rel=2e-3)
    assert tr["velocity"] == pytest.approx(w / sec["params"]["gear_ratio"], rel=2e-3)
    # back-EMF law: speed = (V − R i)/φ(i)
    prm = sec["params"]
    phi = prm["phi_sat"] * math.tanh(prm["k_phi"] * tr["current"] / prm["phi_sat"])
    assert tr["motor_velocity"] == pytest.approx(
        (V - (prm["R_a"] + prm["R_f"]) * tr["current"]) / phi, rel=1e-3
    )


def test_series_motor_speed_rises_as_load_falls():
    speeds = []
    for tau in (80.0, 40.0, 10.0):
        p = build_plant(preset("universal_motor_eda", load=[{"kind": "constant", "value": tau}]), "t")
        speeds.append(run(p, {"voltage": 40.0}, 6.0)["velocity"])
    assert speeds[0] < speeds[1] < speeds[2]


def test_universal_motor_torque_sign_does_not_follow_voltage_without_field_bridge():
    for rect, expect_reverse in ((True, True), (False, False)):
        sec = preset("universal_motor_eda", load=[], params={"field_rectified": rect})
        p = build_plant(sec, "t")
        tr = run(p, {"voltage": -20.0}, 0.5)
        assert (tr["velocity"] < 0) is expect_reverse
        assert (tr["torque"] < 0) is expect_reverse


def _pmsm(name="pmsm_rotary_eda", **params):
    sec = preset(name, load=[], params={"dR_s": 0.0, "dL_d": 0.0, "dL_q": 0.0, "dpsi": 0.0, **params})
    return build_plant(sec, "t"), sec["params"]


@pytest.mark.parametrize("i_d_ref,i_q_ref", [(0.0, 20.0), (0.0, -35.0), (-20.0, 30.0)])
def test_pmsm_torque_matches_eq4_with_decoupling_voltages(i_d_ref, i_q_ref):
    plant, prm = _pmsm(F_c=0.0)
    R, Ld, Lq, psi, npp = prm["R_s"], prm["L_d"], prm["L_q"], prm["psi"], prm["n_p"]
    dt = 1e-4
    for _ in range(4000):  # steady-state d-q voltages for the wanted currents at the present speed
        we = npp * plant.truth()["motor_velocity"]
        u_d = R * i_d_ref - we * Lq * i_q_ref
        u_q = R * i_q_ref + we * (Ld * i_d_ref + psi)
        plant.step({"u_d": u_d, "u_q": u_q}, dt)
    tr = plant.truth()
    assert tr["i_d"] == pytest.approx(i_d_ref, abs=0.05 * abs(i_q_ref))
    assert tr["i_q"] == pytest.approx(i_q_ref, rel=0.02)
    eq4 = 1.5 * npp * tr["i_q"] * (psi + (Ld - Lq) * tr["i_d"])
    assert tr["torque"] == pytest.approx(eq4, rel=1e-9)
    assert tr["torque"] == pytest.approx(1.5 * npp * i_q_ref * (psi + (Ld - Lq) * i_d_ref), rel=0.03)
    assert (tr["velocity"] > 0) == (i_q_ref > 0)  # the motor accelerates the way it pushes


def test_pmsm_inverse_park_phase_currents():
    plant, _prm = _pmsm()
    for k in range(600):
        plant.step({"u_d": 5.0 * math.sin(k * 0.01), "u_q": 20.0}, 1e-3)
        tr = plant.truth()
        ia, ib, ic, th = tr["i_a"], tr["i_b"], tr["i_c"], tr["theta_e"]
        assert ia + ib + ic == pytest.approx(0.0, abs=1e-9 * (1 + abs(ia)))
        assert 0.0 <= th < 2 * math.pi
        # Park transform back (amplitude invariant) recovers i_d, i_q
        i_d = (
            2
            / 3
            * (ia * math.cos(th) + ib * math.cos(th - 2 * math.pi / 3) + ic * math.cos(th + 2 * math.pi / 3))
        )
        i_q = (
            -2
            / 3
            * (ia * math.sin(th) + ib * math.sin(th - 2 * math.pi / 3) + ic * math.sin(th + 2 * math.pi / 3))
        )
        assert i_d == pytest.approx(tr["i_d"], abs=1e-9 * (1 + abs(i_d)))
        assert i_q == pytest.approx(tr["i_q"], abs=1e-9 * (1 + abs(i_q)))
    # the electrical angle is n_p times the motor angle
    assert tr["motor_velocity"] > 1.0


def test_pmsm_ball_screw_force_capacity_against_73kN():
    _plant, _prm = _pmsm("pmsm_linear_eda")
    sec = preset("pmsm_linear_eda")
    p = build_plant(sec, "t")
    r = 0.01 / (2 * math.pi * 5)
    iq_hold = 73000.0 * r / (0.9 * 1.5 * 3 * 0.066)
    assert iq_hold == pytest.approx(86.9, abs=0.5)
    # hold the load with the steady voltage for that current: the nut barely moves
    true_R = sec["params"]["R_s"] + sec["params"]["dR_s"]
    true_psi = sec["params"]["psi"] + sec["params"]["dpsi"]
    iq = 73000.0 * r / (0.9 * 1.5 * 3 * true_psi) + 500.0 * r / (0.9 * 1.5 * 3 * true_psi)
    run(p, {"u_d": 0.0, "u_q": true_R * iq}, 0.6)
    tr = p.truth()
    assert abs(tr["velocity"]) < 1e-3
    assert tr["i_q"] == pytest.approx(iq, rel=0.02)


def test_pmsm_voltage_vector_is_limited_by_the_dc_link():
    plant, prm = _pmsm()
    plant.step({"u_d": 1000.0, "u_q": 1000.0}, 1e-3)
    lim = prm["u_dc"] / math.sqrt(3)
    assert math.hypot(plant.ud, plant.uq) == pytest.approx(lim)
    assert plant.ud == pytest.approx(plant.uq)


# --- energy -------------------------------------------------------------------------------


def test_passive_pmsm_energy_balance():
    # windings shorted (u = 0), spring, viscous + Coulomb friction: the stored energy
    # (kinetic + spring + magnetic) falls by exactly what R, b and F_c dissipate
    plant, prm = _pmsm(k_eq=2000.0, b_load=0.2, F_c=0.5, efficiency=1.0)
    plant._set_initial({"position": 0.0, "velocity": 8.0, "i_d": 0.0, "i_q": 0.0, "theta_m": 0.0})
    M, B, k = plant.M, plant.B, prm["k_eq"]
    R, Ld, Lq = prm["R_s"], prm["L_d"], prm["L_q"]
    Fc, vs = prm["F_c"], prm["v_s"]

    def stored(tr):
        return (
            0.5 * M * tr["velocity"] ** 2
            + 0.5 * k * tr["position"] ** 2
            + 0.75 * (Ld * tr["i_d"] ** 2 + Lq * tr["i_q"] ** 2)
        )

    def loss_rate(tr):
        v = tr["velocity"]
        return 1.5 * R * (tr["i_d"] ** 2 + tr["i_q"] ** 2) + B * v * v + Fc * v * math.tanh(v / vs)

    dt = 2e-5
    tr = plant.truth()
    E0, lost, lr = stored(tr), 0.0, loss_rate(tr)
    for _ in range(25000):
        plant.step({"u_d": 0.0, "u_q": 0.0}, dt)
        tr = plant.truth()
        lr2 = loss_rate(tr)
        lost += 0.5 * (lr + lr2) * dt
        lr = lr2
    E1 = stored(tr)
    assert E1 < 0.5 * E0  # it really dissipated
    assert E0 - E1 == pytest.approx(lost, rel=0.01)


def test_passive_hydraulic_cylinder_energy_balance():
    # closed valve, no leakage: the oil columns are springs with P(V) = P0 − β ln(V/V0);
    # kinetic + compression energy falls by the viscous + Coulomb losses
    sec = preset(
        "hda_cylinder", load=[], initial={"velocity": 0.3}, step_s=1e-5, params={"C_t": 0.0, "F_c": 100.0}
    )
    plant = build_plant(sec, "t")
    prm = sec["params"]
    A, V0, beta, m, b, vs = prm["A"], prm["V0"], prm["beta_e"], prm["m"], prm["b"], prm["v_s"]
    P0 = 0.5 * (prm["P_s"] + prm["P_r"])

    def U(V):  # −∫ P dV from V0 (the constant P0 part cancels between the chambers)
        return -P0 * (V - V0) + beta * (V * math.log(V / V0) - V + V0)

    def stored(tr):
        x = tr["position"]
        return 0.5 * m * tr["velocity"] ** 2 + U(V0 + A * x) + U(V0 - A * x)

    def loss_rate(tr):
        v = tr["velocity"]
        return b * v * v + prm["F_c"] * v * math.tanh(v / vs)

    dt = 1e-4
    tr = plant.truth()
    E0, lost, lr = stored(tr), 0.0, loss_rate(tr)
    for _ in range(3000):
        plant.step({"valve": 0.0}, dt)
        tr = plant.truth()
        lr2 = loss_rate(tr)
        lost += 0.5 * (lr + lr2) * dt
        lr = lr2
        assert prm["p_min"] < tr["p_a"] < 1.1 * prm["P_s"]
    E1 = stored(tr)
    assert E1 < 0.5 * E0
    assert E0 - E1 == pytest.approx(lost, rel=0.02)


# --- pressure bounds ------------------------------------------------------------------------


def _random_valve(rng, lo, hi, k):
    return lo + (hi - lo) * rng.random() if k % 50 == 0 else None


@pytest.mark.parametrize("name", ["pda_cylinder", "pda_cylinder_valve"])
def test_pneumatic_pressures_stay_between_atmosphere_and_supply(name):
    # random valve commands, moderate: the chambers fill towards P_s and empty towards
    # p_atm; only dynamic compression by the moving piston could take them outside
    rng = random.Random(3)
    sec = preset(name)
    p = build_plant(sec, "t")
    lo, hi = sec["params"]["p_atm"], sec["params"]["P_s"]
    u = 5.0
    seen_lo, seen_hi = math.inf, -math.inf
    for k in range(6000):
        if k % 100 == 0:
            u = rng.uniform(4.5, 5.5)
        p.step({"valve": u}, 1e-3)
        tr = p.truth()
        seen_lo = min(seen_lo, tr["p_a"], tr["p_b"])
        seen_hi = max(seen_hi, tr["p_a"], tr["p_b"])
    assert seen_lo >= lo * 0.99
    assert seen_hi <= hi * 1.01
    assert seen_hi - seen_lo > 0.5 * (hi - lo)  # the test exercised the range


def test_pneumatic_pressures_stay_positive_and_finite_under_hard_commands():
    rng = random.Random(4)
    p = build_plant(preset("pda_cylinder"), "t")
    for k in range(4000):
        p.step({"valve": rng.choice((0.0, 10.0)) if k % 30 == 0 else p.u}, 1e-3)
        tr = p.truth()
        assert all(math.isfinite(v) for v in tr.values())
        assert tr["p_a"] > 0.5 * 101325.0 and tr["p_b"] > 0.5 * 101325.0
        assert abs(tr["position"]) <= 0.1


def test_hydraulic_pressures_stay_within_return_and_supply():
    # smooth valve commands: the chamber pressures stay in [P_r, P_s] (approximately)
    sec = preset("hda_cylinder", load=[{"kind": "sine", "amplitude": 15000.0, "freq_hz": 0.7}])
    p = build_plant(sec, "t")
    prm = sec["params"]
    lo_seen, hi_seen = math.inf, -math.inf
    for k in range(6000):
        u = 4.0 * math.sin(2 * math.pi * 0.5 * k * 1e-3)
        p.step({"valve": u}, 1e-3)
        tr = p.truth()
        lo_seen = min(lo_seen, tr["p_a"], tr["p_b"])
        hi_seen = max(hi_seen, tr["p_a"], tr["p_b"])
    assert lo_seen >= prm["P_r"] * 0.9 and hi_seen <= prm["P_s"] * 1.02
    assert hi_seen - lo_seen > 0.25 * prm["P_s"]


def test_hydraulic_pressures_guarded_under_bang_bang_valve():
    # full reversals with 500 kg moving: the meter-in side may cavitate and the meter-out
    # side spike; the floor and the relief valve bound them and nothing goes NaN
    rng = random.Random(5)
    sec = preset("hda_cylinder")
    p = build_plant(sec, "t")
    prm = sec["params"]
    for k in range(4000):
        if k % 60 == 0:
            u = rng.choice((-10.0, 10.0))
        p.step({"valve": u}, 1e-3)
        tr = p.truth()
        assert all(math.isfinite(v) for v in tr.values())
        for key in ("p_a", "p_b"):
            assert prm["p_min"] <= tr[key] <= prm["p_relief"]


def test_hydraulic_overrunning_load_never_gives_nan():
    # a load far above the capacity drives a chamber past P_s: signed root, relief valve
    sec = preset("hda_cylinder", load=[{"kind": "constant", "value": 150000.0}], initial={})
    p = build_plant(sec, "t")
    top = 0.0
    for _k in range(2000):
        p.step({"valve": 10.0}, 1e-3)  # the valve pushes up, the load wins
        tr = p.truth()
        assert all(math.isfinite(v) for v in tr.values())
        assert tr["p_a"] <= 22.0e6 + 1.0 and tr["p_b"] >= sec["params"]["p_min"]
        top = max(top, tr["p_a"])
    assert top > sec["params"]["P_s"]  # above supply while driven back
    assert tr["p_a"] == pytest.approx(sec["params"]["P_s"], rel=1e-3)  # at rest on the stop
    assert tr["position"] == pytest.approx(-0.25)  # pushed back onto the end stop


def test_hydraulic_motor_spool_lag_and_travel_limit():
    sec = preset("hda_wheel_motor")
    p = build_plant(sec, "t")
    tau = sec["params"]["tau_v"]
    p.step({"valve": 4.0}, tau)
    x_ss = sec["params"]["K_v"] * 4.0 / sec["params"]["W"]
    assert p.truth()["spool"] == pytest.approx(x_ss * (1 - math.exp(-1)), rel=1e-9)
    run(p, {"valve": 10.0}, 0.05)
    assert p.truth()["spool"] == pytest.approx(sec["params"]["x_v_max"])
    run(p, {"valve": 50.0}, 0.05)  # clipped to ±u_max
    assert p.truth()["spool"] <= sec["params"]["x_v_max"]


def test_wheel_reflected_inertia_and_rolling_resistance():
    sec = preset("hda_wheel_motor")
    p = build_plant(sec, "t")
    prm = sec["params"]
    assert p.Jeq == pytest.approx(0.05 + 5500 / 4 * 0.85**2 / 17.7**2, rel=1e-9)
    assert p.tauc == pytest.approx(5.0 + 0.03 * 5500 / 4 * 9.80665 * 0.85 / 17.7, rel=1e-9)
    tr = run(p, {"valve": 5.0}, 4.0)
    assert tr["wheel_velocity"] == pytest.approx(tr["velocity"] / prm["gear_ratio"])
    assert tr["velocity"] > 1.0


def test_supply_fluctuation_shows_on_p_s_and_moves_the_plant():
    sec = preset("hda_cylinder", supply={"kind": "sine", "amplitude_frac": 0.1, "freq_hz": 5.0})
    p = build_plant(sec, "t")
    ps = []
    for _ in range(200):
        p.step({"valve": 0.0}, 1e-3)
        ps.append(p.truth()["p_s"])
    assert max(ps) == pytest.approx(22e6, rel=2e-3) and min(ps) == pytest.approx(18e6, rel=2e-3)


def test_pneumatic_linear_matches_its_steady_state():
    p = build_plant({"preset": "pda_linear", "sensors": {}}, "t")
    tr = run(p, {"valve": 6.0}, 1.0)
    # x''' = 0 at steady speed: a2 v + b (u + Δu) = 0
    assert tr["velocity"] == pytest.approx(2000.0 * 1.0 / 4000.0, rel=1e-6)
    assert tr["acceleration"] == pytest.approx(0.0, abs=1e-3)


def _cn_step(pl, h, ud, uq, ffl):
    """One sub-step of eqs. 3, 4, 6 as written (Crank–Nicolson on the currents with ω
    frozen, then the load speed implicit in damping, spring and Coulomb friction): the
    textbook form `_advance_v` rearranges for fewer operations."""
    Ld, Lq, R, psi, npp, r = pl.Ldt, pl.Lqt, pl.Rt, pl.psit, pl._npp, pl.r
    we = npp * pl.v / r
    A = [[-R / Ld, we * Lq / Ld], [-we * Ld / Lq, -R / Lq]]
    c = [ud / Ld, (uq - we * psi) / Lq]
    i = [pl.i_d, pl.i_q]
    rhs = [i[k] + 0.5 * h * (A[k][0] * i[0] + A[k][1] * i[1]) + h * c[k] for k in range(2)]
    M = [[(1.0 if k == m else 0.0) - 0.5 * h * A[k][m] for m in range(2)] for k in range(2)]
    det = M[0][0] * M[1][1] - M[0][1] * M[1][0]
    i_d = (rhs[0] * M[1][1] - M[0][1] * rhs[1]) / det
    i_q = (M[0][0] * rhs[1] - M[1][0] * rhs[0]) / det
    tau = 1.5 * npp * i_q * (psi + (Ld - Lq) * i_d)
    v, x = pl.v, pl.x
    s = math.tanh(v / pl._vs)
    f = (pl._eta_r * tau - pl.B * v - pl._keq * x - ffl - pl._Fc * s) / pl.M
    jac = (pl.B + pl._Fc * (1.0 - s * s) / pl._vs + h * pl._keq) / pl.M
    v += h * f / (1.0 + h * jac)
    return i_d, i_q, v, x + h * v


def test_the_pmsm_sub_step_is_crank_nicolson_as_written():
    """`_advance_v`'s coefficients, precomputed per sub-step length, give eqs. 3-6's
    Crank–Nicolson step to rounding, at speed and under load, salient motor included."""
    rng = random.Random(5)
    for trial in range(200):
        sec = preset("pmsm_linear_eda", params={"k_eq": 1e5 * (trial % 2)})
        pl = build_plant(sec, seed=0)
        pl.i_d, pl.i_q = rng.uniform(-200, 200), rng.uniform(-300, 300)
        pl.v, pl.x = rng.uniform(-0.2, 0.2), rng.uniform(-0.05, 0.05)
        pl.ud, pl.uq = rng.uniform(-150, 150), rng.uniform(-150, 150)
        h = rng.choice((2.5e-4, 1e-4, 6.25e-5))
        want = _cn_step(pl, h, pl.ud, pl.uq, pl._feq * pl.load_now)
        pl._advance_v(1, h, 1.0)
        got = (pl.i_d, pl.i_q, pl.v, pl.x)
        for g, w, scale in zip(got, want, (300.0, 300.0, 0.2, 0.05)):
            assert g == pytest.approx(w, rel=1e-12, abs=1e-12 * scale)


def test_the_park_transform_is_the_three_phase_sum():
    from grc_hil.control.mapping import park

    rng = random.Random(3)
    for _ in range(500):
        i_a, i_b, th = rng.uniform(-300, 300), rng.uniform(-300, 300), rng.uniform(0, 2 * math.pi)
        i_c = -i_a - i_b
        shift = 2 * math.pi / 3
        i_d = 2 / 3 * (i_a * math.cos(th) + i_b * math.cos(th - shift) + i_c * math.cos(th + shift))
        i_q = -2 / 3 * (i_a * math.sin(th) + i_b * math.sin(th - shift) + i_c * math.sin(th + shift))
        got = park(i_a, i_b, th)
        assert got[0] == pytest.approx(i_d, abs=1e-11)
        assert got[1] == pytest.approx(i_q, abs=1e-11)
