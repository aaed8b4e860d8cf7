"""The robustness harness: seeded plant sets, the verdict, the adversarial search and the
variations, on real runs of the emulator."""

import dataclasses
import math
import re

import numpy as np
import pytest

from grc_hil.analysis import robustness as rb
from grc_hil.config.profile import PROFILE_DIR, load_profile, shipped_profiles

#: shipped profiles whose own control section passes the whole harness (see results.md for
#: the others and why they fail)
PASSING = (
    "universal_motor_eda",
    "hda_cylinder",
    "pda_cylinder",
    "pda_cylinder_valve",
    "pda_cylinder_valve_spool",
    "pmsm_rotary_eda",
    "pmsm_linear_eda",
    "pmsm_linear_eda_cst",
    "hda_wheel_motor",
    "hda_wheel_motor_spool",
)


def test_plant_sets_are_seeded_and_inside_the_stated_box():
    p = load_profile("hda_wheel_motor")
    a, b = rb.plant_set(p, 32, seed=0), rb.plant_set(p, 32, seed=0)
    assert a == b and len(a) == 32
    assert rb.plant_set(p, 32, seed=1) != a
    names = set(rb.UNCERTAIN["hydraulic_motor"])
    for s in a:
        assert set(s) == names | {"load"}
        assert all(0.7 <= s[k] <= 1.3 for k in names)
        assert 0.3 <= s["load"] <= 1.5
    # the factors spread over the box, not a few corners
    vals = np.array([[s[k] for k in sorted(names)] for s in a])
    assert vals.std() > 0.1 and len(np.unique(vals.round(3))) > 100


def _nominal():
    return {"finite": True, "rms_error": 1.0, "max_error": 2.0}


def _m(**kw):
    m = {
        "finite": True,
        "rms_error": 1.0,
        "max_error": 2.0,
        "real_saturated": {"u": 0.0},
        "real_switches": {"u": 0},
        "virtual_saturated": {"u0": 0.0},
        "virtual_switches": {"u0": 0},
    }
    m.update(kw)
    return m


def test_the_verdict_applies_each_stated_bound():
    nom = _nominal()
    assert rb.verdict(_m(rms_error=2.9, max_error=9.9), nom)["ok"]
    assert not rb.verdict(_m(rms_error=3.1), nom)["ok"]
    assert not rb.verdict(_m(max_error=10.1), nom)["ok"]
    assert rb.verdict(_m(real_saturated={"u": 0.25}), nom)["ok"]
    assert not rb.verdict(_m(real_saturated={"u": 0.26}), nom)["ok"]
    v = rb.verdict(_m(virtual_saturated={"u0": 0.3}), nom)
    assert not v["ok"] and "virtual u0" in v["reasons"][0]
    v = rb.verdict(_m(virtual_switches={"u0": 11}), nom)
    assert not v["ok"] and "limit-cycles" in v["reasons"][0]
    assert not rb.verdict({"finite": False, "faults": ["non-finite state"]}, nom)["ok"]
    # the score orders cases for the adversarial search: > 1 exactly when a bound fails
    assert rb.verdict(_m(rms_error=2.0), nom)["score"] == pytest.approx(2.0 / 3.0)


def _pmsm_with_id_scale(tmp_path, scale):
    """Experiment 1's profile at 1 kHz on a non-salient motor (L_d = L_q), its i_d layer the
    proportional one of eq. 21 (the integral layers removed), i_d scale given."""
    text = open(PROFILE_DIR + "/pmsm_linear_eda.yaml", encoding="utf-8").read()
    assert "\nrate_hz: 1000\n" in text
    text = text.replace(
        "  preset: pmsm_linear_eda    #", "  params: {L_d: 1.2e-3}\n  preset: pmsm_linear_eda    #"
    )
    text, n_int = re.subn(r",\s*integral: [0-9.e-]+\}", "}", text)
    text, n_law = re.subn(r"\n  ui[34]: \{[^}]*\}", "", text)
    assert "L_d: 1.2e-3" in text and n_int == n_law == 2
    text = text.replace(
        "u1: {unit: 33.3 A, u_min: -7.2, u_max: 7.2,", "u1: {unit: 33.3 A, u_min: -12.0, u_max: 12.0,"
    )
    assert "u_max: 12.0," in text  # the 400 A limit this case was measured with
    text, n = re.subn(
        r"(x4: \{name: i_d, unit: )[^,]+, (.*)scale: [0-9.e-]+\}", rf"\g<1>A, \g<2>scale: {scale}}}", text
    )
    assert n == 1
    path = tmp_path / f"pmsm_id_{scale}.yaml"
    path.write_text(text, encoding="utf-8")
    p = load_profile(str(path))
    assert all(s.integral is None for s in p.control.states)
    return p


def test_a_limit_cycling_zero_holding_layer_fails_although_position_tracks(tmp_path):
    """The i_d layer at twice the stiffness its sampling allows on a plant with L_d
    × 0.7: u_d switches between its limits, the position error stays small; the
    verdict fails it on the layer, not on the position."""
    p = _pmsm_with_id_scale(tmp_path, 0.2)
    nom = rb.run_metrics(p, "grc", {}, None)
    m = rb.run_metrics(p, "grc", {}, {"L_d": 0.7})
    v = rb.verdict(m, nom)
    assert m["finite"] and v["rms_ratio"] < rb.RMS_FACTOR  # a position-only check passes
    assert not v["ok"]
    assert any("u_d limit-cycles" in r for r in v["reasons"]), v["reasons"]
    # the stiffness the sampling allows (advise's choice for this layer) holds
    q = _pmsm_with_id_scale(tmp_path, 0.07)
    assert rb.verdict(rb.run_metrics(q, "grc", {}, {"L_d": 0.7}), rb.run_metrics(q, "grc", {}, None))["ok"]


@pytest.mark.slow
def test_the_adversarial_search_never_returns_a_better_plant():
    p = load_profile("universal_motor_eda")
    nom = rb.run_metrics(p, "grc", {}, None)
    start = rb.plant_set(p, 1, seed=5)[0]
    v0 = rb.verdict(rb.run_metrics(p, "grc", {}, start), nom)
    adv = rb.coordinate_search(p, "grc", {}, start, nom)
    assert adv["verdict"]["score"] >= v0["score"]
    assert adv["evaluations"] == 1 + 2 * len(start)
    for k, f in adv["scale"].items():
        lo, hi = rb.LOAD_RANGE if k == "load" else (0.7, 1.3)
        assert lo <= f <= hi


def test_variations_cover_size_noise_and_rate():
    p = load_profile("hda_wheel_motor")
    nom = rb.run_metrics(p, "grc", {}, None, duration=2.0, keep_x=True)
    names = [v[0] for v in rb.variations(p, nom["_x"])]
    assert names[:3] == ["inertia ×2", "bore/displacement ×2", "larger actuator (both ×2)"]
    assert names[3].startswith("noise") and names[4].startswith("half rate")
    noisy = rb.variations(p, nom["_x"])[3][1]
    sensors = noisy.plant["sensors"]
    base = rb.noisy_profile  # the 16-bit quantum and ×3 noise reach the plant's sensors
    assert sensors["velocity"]["noise_std"] == pytest.approx(3 * 0.05)
    assert sensors["spool"]["quantum"] > 0 and base is not None
    # the controller side of the noisy profile is untouched
    assert noisy.control == p.control


@pytest.mark.slow
@pytest.mark.parametrize("name", PASSING)
def test_shipped_profile_passes_a_seeded_sample(name):
    """CI's share of the harness: 6 seeded plants, every variation, no search (the full
    32 plants and the search run in `test_shipped_profile_passes_the_full_harness`)."""
    p = load_profile(name)
    res = rb.harness(p, "grc", n=6, search=False)
    bad = [(r["plant"], r["verdict"]["reasons"]) for r in res["plants"] if not r["verdict"]["ok"]]
    bad += [
        (v["name"], v["verdict"]["reasons"])
        for v in res["variations"]
        if "verdict" in v and not v["verdict"]["ok"]
    ]
    assert res["ok"], bad
    assert math.isfinite(res["nominal"]["rms_error"])


@pytest.mark.slow
@pytest.mark.parametrize("name", PASSING)
def test_shipped_profile_passes_the_full_harness(name):
    p = load_profile(name)
    res = rb.harness(p, "grc", n=32, search=True, jobs=2)
    assert res["n"] == 32
    assert res["ok"], rb.summary_row(res)


def _valve_profile_with_spool_unit(tmp_path, scale, u2_limit):
    """pda_cylinder_valve with another spool unit (x4 scale) and u2 limit, all else shipped."""
    text = open(PROFILE_DIR + "/pda_cylinder_valve.yaml", encoding="utf-8").read()
    text, n = re.subn(
        r"(x4: \{name: W_x_v, unit: )[^,]+, (.*)scale: [0-9.e+-]+\}", rf"\g<1>u, \g<2>scale: {scale}}}", text
    )
    text, m = re.subn(
        r"(u2: \{unit: )[^,]+, u_min: [0-9.e+-]+, u_max: [0-9.e+-]+,",
        rf"\g<1>u, u_min: {-u2_limit}, u_max: {u2_limit},",
        text,
    )
    assert n == 1 and m == 1
    path = tmp_path / f"pda_valve_x4_{scale}.yaml"
    path.write_text(text, encoding="utf-8")
    return load_profile(str(path))


@pytest.mark.slow
def test_a_spool_layer_slower_than_the_valves_own_decay_limit_cycles_u2(tmp_path):
    """pda_cylinder_valve's spool layer in mm (u2 ±1 mm, the profile's earlier unit):
    ½k·α·s4 is below the decay the step test measures for the spool (eq. 11's 1/τ_v), the
    spool follows u2 at g/(g + λ) ≈ 23 % behind a 2.4 ms lag, and u2 limit-cycles on the
    nominal plant and the seeded ones (the position layer's γ0 = 1e4 does not help). The
    advised unit (g·dt = its sampling limit / 2.5, u2's limit the full travel) does not."""
    from grc_hil.analysis import advise as adv
    from grc_hil.emulation.probe import EmulatedDevice

    shipped = load_profile("pda_cylinder_valve")
    spool = adv.identify(shipped, adv.measure(shipped, EmulatedDevice(shipped)))[3]
    half_k = 0.5 * shipped.control.controls[3].k
    assert spool.fit_r2 > 0.95 and spool.delay == 0
    assert half_k * spool.alpha * 1000.0 < spool.lam  # the mm unit: slower than the valve's decay
    assert half_k * spool.alpha * shipped.control.states[3].scale > 2.0 * spool.lam
    old = _valve_profile_with_spool_unit(tmp_path, 1000.0, 1.0)
    nom_old, nom = rb.run_metrics(old, "grc", {}, None), rb.run_metrics(shipped, "grc", {}, None)
    assert rb.verdict(nom_old, nom_old)["reasons"] and nom_old["virtual_switches"]["u2"] > rb.SWITCHES
    assert rb.verdict(nom, nom)["ok"]
    for i, s in enumerate(rb.plant_set(shipped, 2)):
        v_old = rb.verdict(rb.run_metrics(old, "grc", {}, s, seed=1 + i), nom_old)
        assert any("virtual u2 limit-cycles" in r for r in v_old["reasons"]), v_old["reasons"]
        v = rb.verdict(rb.run_metrics(shipped, "grc", {}, s, seed=1 + i), nom)
        assert v["ok"], v["reasons"]


@pytest.mark.slow
def test_the_valve_closing_its_spool_loop_has_no_eq11_lag_to_perturb():
    """pda_cylinder_valve_spool (the valve's electronics close the spool): its plant set
    spreads the spool loop's bandwidth instead of τ_v, and its seeded plants pass."""
    casc = load_profile("pda_cylinder_valve_spool")
    nom_c = rb.run_metrics(casc, "grc", {}, None)
    for i, s in enumerate(rb.plant_set(casc, 3)):
        assert "spool_bandwidth_hz" in s and "valve_tau" not in s  # no eq. 11 lag to perturb
        v = rb.verdict(rb.run_metrics(casc, "grc", {}, s, seed=1 + i), nom_c)
        assert v["ok"], v["reasons"]


def test_every_shipped_profile_with_a_plant_is_known_to_the_harness():
    for path in shipped_profiles():
        p = load_profile(path)
        if p.plant:
            assert rb.plant_model(p) in rb.UNCERTAIN
            assert dataclasses.replace(p).control is p.control


def test_a_plant_the_emulator_refuses_is_a_failed_case_with_the_reason():
    """A perturbation the emulator cannot run (here a spool loop too fast for its step) fails
    that case, naming why; it does not end the harness."""
    p = load_profile("pda_cylinder_valve_spool")
    m = rb.run_metrics(p, "grc", None, scale={"spool_bandwidth_hz": 10.0}, duration=0.2)
    v = rb.verdict(m, {"rms_error": 1.0, "max_error": 1.0})
    assert not v["ok"]
    assert any("emulator refused this plant" in r and "spool_bandwidth_hz" in r for r in v["reasons"])


def test_every_uncertain_parameter_is_one_its_plant_model_declares():
    """The harness and reproduce perturb these names; a renamed plant parameter must not drop
    out of the perturbation unnoticed."""
    from grc_hil.emulation.plants import describe

    for model, names in rb.UNCERTAIN.items():
        declared = {p["name"] for p in describe(model)["params"]}
        assert set(names) <= declared, (model, sorted(set(names) - declared))
    for model, (inertia, size) in rb.SIZE.items():
        declared = {p["name"] for p in describe(model)["params"]}
        assert set(inertia) | set(size) <= declared | set(rb.TIED), model
