"""`grc-hil advise`: scales from bounded step tests, margins that hold, rates it refuses."""

import dataclasses
import json
import re
from types import MappingProxyType

import numpy as np
import pytest

from grc_hil.analysis import advise as adv
from grc_hil.analysis import sim
from grc_hil.cli import main
from grc_hil.config.profile import PROFILE_DIR, load_profile
from grc_hil.emulation.probe import EmulatedDevice


def _heavy_auto_profile(tmp_path):
    """Experiment 1's actuator in cascade form with twice the lifted mass, the scales left
    to advise, limits and reference in SI units."""
    text = open(f"{PROFILE_DIR}/pmsm_linear_eda_cst.yaml", encoding="utf-8").read()
    text = re.sub(r"scale: [0-9.]+\}", "scale: auto}", text)
    text = text.replace("unit: 0.2 mm/s, u_min: -400.0, u_max: 400.0", "unit: m/s, u_min: -0.08, u_max: 0.08")
    text = text.replace("q1: 500.0", "q1: 0.1")
    text = text.replace("params: {current_loop: true,", "params: {J_load: 14880.0, current_loop: true,")
    assert text.count("scale: auto") == 2 and "J_load: 14880.0" in text and "u_max: 0.08" in text
    path = tmp_path / "heavy.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def test_advice_spaces_the_layers_under_the_sampling_limit():
    p = load_profile("pmsm_linear_eda")
    a = adv.advise(p)
    j = a.as_json()
    assert set(j) >= {"scales", "layer_gains", "bandwidths", "margins", "rate_ok"}
    assert j["rate_ok"], j["reason"]
    s = j["scales"]
    assert s["x1"] == s["x2"]  # x1 and x2 on one scale
    m = j["margins"]
    assert min(m["spacing_ratios"]) >= adv.MIN_RATIO
    assert m["inner_g_dt"] <= m["inner_limit_g_dt"] / adv.INNER_MARGIN * 1.0001
    # the constant-holding i_d layer is the stiffest: faster than every chained layer
    assert j["bandwidths"][3] > max(j["bandwidths"][:3])
    assert m["zero_holding_g_dt"]["x4"] * adv.ZERO_MARGIN <= m["inner_limit_g_dt"] * 1.0001
    assert m["closed_loop_radius"] < 1.0
    for name, d in m["layers"].items():
        lo, hi = d["alpha_factor_range"]
        assert lo <= 1 / d["asked"] and hi >= d["asked"], name


def test_measured_gains_are_the_plants_within_the_fit_band():
    """The step test finds the motors' 1/L (the test may read the plant; the advisor does
    not) within 25 %, with no delay on the in-process seam: the universal motor's armature
    and field, the PMSM's d axis (its q axis comes out 30 % high on the salient motor, the
    back-EMF and coupling bending the response; the margins are stated for that)."""
    from grc_hil.emulation.plants import build_plant

    u = load_profile("universal_motor_eda")
    layers = adv.identify(u, adv.measure(u, EmulatedDevice(u)))
    plant = build_plant(dict(u.plant), u.source, seed=0)
    assert layers[2].alpha == pytest.approx(1.0 / (plant.p["L_a"] + plant.p["L_f"]), rel=0.25)
    assert layers[2].delay == 0
    p = load_profile("pmsm_linear_eda")
    p = dataclasses.replace(p, control=dataclasses.replace(p.control, rate_hz=1000.0))
    layers = adv.identify(p, adv.measure(p, EmulatedDevice(p)))
    plant = build_plant(dict(p.plant), p.source, seed=0)
    assert layers[3].alpha == pytest.approx(1.0 / plant.Ldt, rel=0.25)
    assert layers[3].delay == 0


def test_the_advisor_works_without_the_plant_section():
    """Model-free: the choice uses the device's answers only; a profile with no plant
    section, paired with a device, gets the same advice."""
    p = load_profile("universal_motor_eda")
    blind = dataclasses.replace(p, plant=MappingProxyType({}))
    a1 = adv.advise(p, EmulatedDevice(p, seed=3))
    a2 = adv.advise(blind, EmulatedDevice(p, seed=3))
    assert a1.scales == a2.scales and a1.bandwidths == a2.bandwidths


def test_a_rate_where_the_layers_cannot_fit_is_refused_with_the_reason(capsys):
    assert main(["advise", "pmsm_linear_eda", "--rate", "100", "--json"]) == 2
    cap = capsys.readouterr()
    j = json.loads(cap.out)
    assert j["rate_ok"] is False and j["lowest_rate_hz"] > 100
    assert "do not fit" in cap.err and "lowest rate" in cap.err
    assert len(cap.err.strip().splitlines()) == 1


@pytest.mark.slow
def test_advise_on_a_new_actuator_size_writes_a_profile_that_tracks(tmp_path, capsys):
    heavy = _heavy_auto_profile(tmp_path)
    assert main(["check", str(heavy)]) == 0
    assert "grc-hil advise" in capsys.readouterr().out  # check says to run advise
    out = tmp_path / "heavy_advised.yaml"
    assert main(["advise", str(heavy), "--out", str(out)]) == 0
    text = out.read_text(encoding="utf-8")
    assert "measured layer gains" in text and "margins" in text
    q = load_profile(str(out))
    assert not any(s.auto for s in q.control.states)
    res = sim.run(q, bus="inproc")
    m = res.metrics()
    scale = q.control.states[0].scale  # x1 units per metre
    assert np.isfinite(res.x).all()
    assert m["max_error"] / scale < 1e-4  # under 0.1 mm on a 10 cm stroke with twice the mass
    assert m["saturated_fraction"] < 0.25
    # the reference was rescaled into the new units: still a 10 cm stroke
    assert res.desired[-1, 0] / scale == pytest.approx(0.1, rel=1e-3)
    # the unscaled profile does not track: the scales matter
    bad = sim.run(load_profile(str(heavy)), bus="inproc").metrics()
    assert not (bad["max_error"] < 1e-4)
