"""Inner loops closed by the device: GRC runs the outer layers and commands Sat(u_{j−1}) as
the device's set-point; the emulated drive closes its own PI current loops."""

import math
import os

import numpy as np
import pytest

from grc_hil.analysis import sim
from grc_hil.bus import drivers_dir
from grc_hil.cli import main
from grc_hil.config.profile import PROFILE_DIR, load_profile
from grc_hil.control import make_controller
from grc_hil.emulation.plants import build_plant


def test_a_cascade_profile_gives_grc_the_outer_layers_only():
    p = load_profile("pmsm_linear_eda_cst")
    spec = p.control
    assert spec.n == 2 and spec.real_inputs == (1,) and spec.closed_by_device == 2
    assert spec.commands == ("i_q_ref",)
    c = make_controller("grc", spec)
    (u,) = c.update([0.0, 0.0], (500.0, 0.0, 0.0))  # far from the reference: the set-point saturates
    assert u == spec.controls[1].u_max


def test_the_drive_holds_i_d_on_the_salient_motor_while_moving():
    p = load_profile("pmsm_linear_eda_cst")
    plant = build_plant(dict(p.plant), p.source, seed=0)
    assert plant.Ldt < plant.Lqt  # the preset's salient motor
    peak_id = 0.0
    for k in range(3000):  # 0.3 s at 100 A: the actuator lifts and speeds up
        plant.step({"i_q_ref": 150.0}, 1e-4)
        if k > 100:
            peak_id = max(peak_id, abs(plant.i_d))
    assert plant.v > 0.01  # moving up against 73 kN, back-EMF and the coupling present
    assert plant.i_q == pytest.approx(150.0, abs=5.0)
    assert peak_id < 2.0


def test_grc_tracks_experiment_1_at_1_khz_in_cascade_form():
    p = load_profile("pmsm_linear_eda_cst")
    res = sim.run(p, bus="inproc")
    m = res.metrics()
    to_mm = 1000.0 / p.control.states[0].scale
    assert np.isfinite(res.x).all() and not res.faults
    # the advised 0.1 mm units: max 0.04 mm (0.18 mm in 0.5 mm units)
    assert m["max_error"] * to_mm < 0.05
    assert m["saturated_fraction"] == 0.0


#: the robustness harness's adversarial plant for the cascade profile
ADVERSARIAL = dict(R_s=0.7, L_d=0.7, L_q=1.3, psi=0.7, J_m=0.7, b_m=1.3, J_load=0.872, b_load=1.3)
ADVERSARIAL.update(F_c=1.3, load=1.481)


def _held_set_points(decoupling: bool) -> tuple[dict, dict, object]:
    """Each set-point held for 3 s from rest on the adversarial plant: the final speed and
    the mean i_d over the last 1.5 s, and the last plant."""
    p = load_profile("pmsm_linear_eda_cst")
    section = dict(p.plant)
    section["params"] = {**section["params"], "current_decoupling": decoupling}
    speed, i_d = {}, {}
    for sp in (240.0, 300.0, 400.0):
        plant = build_plant(section, p.source, seed=0, scale=ADVERSARIAL)
        ids = []
        for k in range(3000):
            plant.step({"i_q_ref": sp}, 1e-3)
            if k >= 1500:
                ids.append(plant.i_d)
        speed[sp], i_d[sp] = plant.v, float(np.mean(ids))
    return speed, i_d, plant


def test_past_the_voltage_limit_plain_pi_loops_lift_slower_with_a_larger_set_point():
    """A drive without decoupling (`current_decoupling: false`) on the adversarial plant:
    at speed its voltage vector reaches u_dc/√3 and is scaled down, n_p ω L_q Δi_q pushes
    i_d aside, and eq. 4's (L_d − L_q)·i_d cancels magnet flux: 240 A held from rest
    outruns 300 A and 400 A."""
    speed, i_d, plant = _held_set_points(decoupling=False)
    assert plant.i_q == pytest.approx(400.0, rel=0.02)  # it does deliver the current
    assert math.hypot(plant.ud, plant.uq) > 0.95 * plant.u_lim  # at the inverter's limit
    assert speed[240.0] > speed[300.0] > speed[400.0]
    assert 0 < i_d[240.0] < i_d[300.0] < i_d[400.0]


def test_past_the_voltage_limit_a_decoupled_drive_holds_i_d_and_its_speed():
    """The default drive feeds the speed voltages forward and gives u_d the voltage first:
    at the same limit i_d stays at 0, and a larger set-point lifts no slower (the voltage
    sets the speed, faster than the quintic's top speed; the set-point is not reached)."""
    p = load_profile("pmsm_linear_eda_cst")
    speed, i_d, plant = _held_set_points(decoupling=True)
    assert math.hypot(plant.ud, plant.uq) == pytest.approx(plant.u_lim, rel=1e-6)
    assert plant.i_q < 0.9 * 400.0
    for sp in (240.0, 300.0, 400.0):
        assert abs(i_d[sp]) < 0.1
    assert speed[300.0] >= 0.999 * speed[240.0] and speed[400.0] >= 0.999 * speed[300.0]
    peak = p.reference.sample(0.5 + 2.0)[1] / p.control.states[0].scale  # the quintic's top speed
    assert speed[240.0] > 1.2 * peak


@pytest.mark.parametrize("decoupling", [True, False])
def test_the_drive_never_asks_more_than_the_inverter_gives(decoupling):
    """Whatever the set-points and the speed, |u_dq| <= u_dc/√3; decoupled, u_d first."""
    p = load_profile("pmsm_linear_eda_cst")
    section = dict(p.plant)
    section["params"] = {**section["params"], "current_decoupling": decoupling}
    rng = np.random.default_rng(4)
    for _ in range(40):
        plant = build_plant(section, p.source, seed=0)
        plant.v = float(rng.uniform(-0.15, 0.15))  # up to 3× the reference's top speed
        plant.i_d, plant.i_q = (float(v) for v in rng.uniform(-300.0, 300.0, 2))
        refs = {"i_q_ref": float(rng.uniform(-500, 500)), "i_d_ref": float(rng.uniform(-100, 100))}
        for _ in range(5):
            plant.step(refs, 1e-3)
            assert math.hypot(plant.ud, plant.uq) <= plant.u_lim * (1 + 1e-9)


def test_the_set_point_goes_over_can_and_ethercat_frames():
    p = load_profile("pmsm_linear_eda_cst")
    ref = sim.run(p, bus="inproc", duration=1.0).metrics()
    for bus in ("virtual", "ecat-udp"):
        m = sim.run(p, bus=bus, duration=1.0).metrics()
        assert m["max_error"] == pytest.approx(ref["max_error"], rel=0.05, abs=0.05), bus


def test_a_bus_that_cannot_carry_the_set_point_is_one_clear_error(capsys):
    dbc = os.path.join(drivers_dir(), "hydraulic_valve.dbc")
    assert main(["sim", "pmsm_linear_eda_cst", "--bus", f"virtual:dbc={dbc}", "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "i_q_ref" in err[0]


def test_closed_by_device_must_name_a_state_after_x2(tmp_path, capsys):
    text = open(f"{PROFILE_DIR}/pmsm_linear_eda_cst.yaml", encoding="utf-8").read()
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("closed_by_device: x3", "closed_by_device: x2"), encoding="utf-8")
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "closed_by_device" in err[0]
