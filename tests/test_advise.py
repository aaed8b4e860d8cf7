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
    text = text.replace("unit: 0.1 mm/s, u_min: -800.0, u_max: 800.0", "unit: m/s, u_min: -0.08, u_max: 0.08")
    text = text.replace("q1: 1000.0", "q1: 0.1")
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


def test_advice_for_another_rate_writes_that_rate(tmp_path):
    """Scales chosen for --rate belong to that rate: the written profile runs at it (the
    step tests' advice; the closed-loop check at another rate has its own test)."""
    p = load_profile("universal_motor_eda")
    rate = 2.0 * p.control.rate_hz
    out = tmp_path / "motor_faster.yaml"
    assert (
        main(["advise", "universal_motor_eda", "--no-refine", "--rate", f"{rate:g}", "--out", str(out)]) == 0
    )
    assert load_profile(str(out)).control.rate_hz == rate
    same = tmp_path / "motor_same.yaml"
    assert main(["advise", "universal_motor_eda", "--no-refine", "--out", str(same)]) == 0
    assert load_profile(str(same)).control.rate_hz == p.control.rate_hz


@pytest.mark.slow
def test_the_closed_loop_check_at_another_rate_runs_and_writes_that_rate(tmp_path, capsys):
    """With the closed-loop check (the default), --rate switches the device to that rate
    before the runs: the check ran, and the written profile runs at the rate asked."""
    p = load_profile("universal_motor_eda")
    rate = 2.0 * p.control.rate_hz
    out = tmp_path / "motor_faster.yaml"
    argv = ["advise", "universal_motor_eda", "--rate", f"{rate:g}", "--out", str(out), "--json"]
    assert main(argv) == 0
    j = json.loads(capsys.readouterr().out)
    assert j["refinement"]["runs"] >= 1 and j["refinement"]["chosen"]["ok"]
    assert load_profile(str(out)).control.rate_hz == rate


@pytest.mark.slow
def test_advise_on_a_new_actuator_size_writes_a_profile_that_tracks(tmp_path, capsys):
    heavy = _heavy_auto_profile(tmp_path)
    assert main(["check", str(heavy)]) == 0
    assert "grc-hil advise" in capsys.readouterr().out  # check says to run advise
    out = tmp_path / "heavy_advised.yaml"
    assert main(["advise", str(heavy), "--out", str(out)]) == 0
    text = out.read_text(encoding="utf-8")
    assert "measured layer gains" in text and "margins" in text
    assert "closed-loop check" in text and "chosen:" in text  # verified in closed loop too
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


def _hda_in_hand_set_units(tmp_path):
    """hda_cylinder's control section as it was before it was advised: cm, 4 MPa, the
    velocity offset u0 limited to ±0.3 m/s (its k0 as shipped)."""
    text = open(f"{PROFILE_DIR}/hda_cylinder.yaml", encoding="utf-8").read()
    for a, b in (
        ("unit: 0.05 m, signal: position, scale: 20.0", "unit: cm, signal: position, scale: 100.0"),
        ("unit: 0.05 m/s, signal: velocity, scale: 20.0", "unit: cm/s, signal: velocity, scale: 100.0"),
        (
            "unit: 8.33e+05 Pa, signal: {difference: [p_a, p_b]}, scale: 1.2e-6",
            "unit: 4 MPa, signal: {difference: [p_a, p_b]}, scale: 2.5e-7",
        ),
        ("unit: 0.05 m/s, u_min: -15.0, u_max: 15.0", "unit: cm/s, u_min: -30.0, u_max: 30.0"),
        ("unit: 8.33e+05 Pa, u_min: -21.6, u_max: 21.6", "unit: 4 MPa, u_min: -4.5, u_max: 4.5"),
        ("q1: 2.0", "q1: 10.0"),
    ):
        assert a in text, a
        text = text.replace(a, b)
    path = tmp_path / "hda_hand.yaml"
    path.write_text(text, encoding="utf-8")
    return load_profile(str(path))


def test_advised_limits_keep_a_virtual_control_able_to_drive_the_next_one(tmp_path):
    """Stiffer pressure units make the same pressure demand need a larger velocity offset:
    u0's ±0.3 m/s, copied unit for unit, could no longer ask for u1's ±18 MPa. The advice
    widens it to what does (u1's limit / h1); u1's own limit, a physical one, is only
    converted; a current limit that never covered its voltage layer stays as it is."""
    p = _hda_in_hand_set_units(tmp_path)
    a = adv.advise(p)
    raw = adv.advised_profile(p, a)
    u0, u1 = raw["controls"]["u0"], raw["controls"]["u1"]
    h1 = 0.5 * p.control.controls[1].k
    s3_old, s3 = p.control.states[2].scale, a.scales["x3"]
    assert u1["u_max"] == pytest.approx(4.5 / s3_old * s3, rel=1e-3)  # ±18 MPa, converted
    copied = 30.0 / p.control.states[1].scale * a.scales["x2"]  # ±0.3 m/s in the new unit
    assert copied * h1 < u1["u_max"]  # unit for unit it would not reach u1's limit
    assert u0["u_max"] * h1 >= u1["u_max"] and u0["u_min"] * h1 <= u1["u_min"]
    assert u0["u_max"] <= 1.1 * u1["u_max"] / h1  # widened to what is needed, no more
    # and the advice says so, in the signal's unit (±0.3 → ±0.75 m/s)
    widened = [w for w in a.warnings if "limits widen to" in w]
    assert len(widened) == 1 and widened[0].startswith("u0:") and "0.75" in widened[0] and "0.3" in widened[0]
    # the universal motor's ±150 A current limit is below what its voltage layer could ask
    # (0.525 · h2 < 60 V): a bound of its own, left as the profile has it
    um = load_profile("universal_motor_eda")
    a_um = adv.advise(um)
    raw = adv.advised_profile(um, a_um)
    assert raw["controls"]["u1"]["u_max"] == um.control.controls[1].u_max
    assert not [w for w in a_um.warnings if "limits widen to" in w]


def test_advise_reproduces_the_advised_profiles():
    """`advise` on a profile that took its advice gives the same scales and limits back
    (the wheel keeps its own x1/x2 unit, one of the two the spacing allows)."""
    for name in ("hda_cylinder", "hda_wheel_motor"):
        p = load_profile(name)
        a = adv.advise(p)
        assert a.rate_ok, (name, a.reason)
        assert a.scales == {f"x{j + 1}": s.scale for j, s in enumerate(p.control.states)}, name
        raw = adv.advised_profile(p, a)
        for v, c in enumerate(p.control.controls):
            if v not in p.control.real_inputs:
                got = (raw["controls"][f"u{v}"]["u_min"], raw["controls"][f"u{v}"]["u_max"])
                assert got == pytest.approx((c.u_min, c.u_max)), (name, v)
    assert not adv.advise(load_profile("hda_cylinder")).warnings


def test_the_spacing_bounds_the_position_gain_and_the_shipped_k0_keeps_it():
    p = load_profile("hda_cylinder")
    m = adv.advise(p).margins
    bw = adv.advise(p).bandwidths
    assert m["k0_max"] == pytest.approx(2.0 * bw[1] / adv.MIN_RATIO)
    k0 = p.control.controls[0].k
    assert k0 > 3 and k0 <= m["k0_max"]  # its own k0, inside the spacing
    assert min(m["spacing_ratios"]) >= adv.MIN_RATIO


def test_a_layer_the_first_order_fit_does_not_explain_is_flagged():
    """The PDA's acceleration does not integrate the valve below the pneumatic natural
    frequency (the valve sets the velocity): the fit says so, and the advice warns."""
    a = adv.advise(load_profile("pda_cylinder"))
    fit = [w for w in a.warnings if "first-order fit" in w]  # (x3 has a delay warning too)
    flagged = [w.split(" ", 1)[0] for w in fit]
    assert "x3" in flagged
    for w in fit:
        assert "R²" in w and "unreliable" in w
    assert "warnings" in a.as_json()
    assert "# warning: x3" in adv.comment_block(a, "grc-hil advise pda_cylinder")


def test_a_delay_beyond_the_modelled_one_is_flagged_with_the_limit_it_implies(tmp_path):
    """The cascade PDA's acceleration answers the valve's spool set-point only after the
    spool loop and the chamber pressure have moved: the response leaves its noise later
    than the MAX_DELAY samples the margins model. The advice says so, with the sampling
    limit at the delay seen, which its own x3 exceeds; and that x3 does limit-cycle the
    valve. A layer answering within the modelled delay is not flagged."""
    from grc_hil.analysis import robustness as rb

    p = load_profile("pda_cylinder_valve_spool")
    a = adv.advise(p)
    x3 = a.layers[2]
    assert x3.delay == adv.MAX_DELAY and x3.delay_seen > adv.MAX_DELAY
    flagged = [w for w in a.warnings if "samples of delay the margins model" in w]
    assert len(flagged) == 1 and flagged[0].startswith("x3"), a.warnings
    dt = 1.0 / p.control.rate_hz
    lim = adv.first_order_limit(x3.lam, x3.delay_seen, dt)
    assert lim < a.margins["inner_limit_g_dt"] <= 2.0 * adv.first_order_limit(x3.lam, x3.delay, dt)
    assert a.margins["inner_g_dt"] >= lim and "expect a limit-cycle" in flagged[0]
    assert a.as_json()["layer_gains"][2]["delay_seen_samples"] == x3.delay_seen
    out = tmp_path / "advised.yaml"
    adv.write_profile(p, a, str(out), "grc-hil advise pda_cylinder_valve_spool")
    m = rb.run_metrics(load_profile(str(out)), "grc", {}, None)
    assert m["real_switches"]["valve"] > rb.SWITCHES
    # the full decomposition: the spool answers its voltage within a sample, no flag
    b = adv.advise(load_profile("pda_cylinder_valve"))
    assert b.layers[3].delay == b.layers[3].delay_seen == 0
    assert not [w for w in b.warnings if "margins model" in w]


@pytest.mark.parametrize("refine", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_the_advise_audit_row_is_consistent_with_the_advice_and_the_harness(tmp_path, refine):
    """tools/advise_audit.py on one cheap profile and one plant: the scale ratios are the
    advisor's over the profile's, the error figures are in the error state's signal unit on
    both sides (the step tests' advice halves this profile's x1 scale), and the verdict
    follows from the figures by the stated rules; with the closed-loop check (what
    `grc-hil advise` runs, the slow case) and without it (`--no-refine`)."""
    import sys
    from pathlib import Path

    from grc_hil.analysis import robustness as rb

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    import advise_audit as aa

    p = load_profile("universal_motor_eda")
    row = aa.compare(p.source, plants=1, search=False, jobs=1, refine=refine)
    a = adv.advise(p, EmulatedDevice(p, seed=0), refine=refine)  # what the audit's advise runs
    assert (row["check"] == "not run") == (not refine)
    assert row["profile"] == p.name and row["rate_hz"] == p.control.rate_hz
    assert row["warnings"] == a.warnings and row["refinement"] == a.refinement
    for j, st in enumerate(p.control.states):
        s = row["scales"][f"x{j + 1}"]
        assert s["shipped"] == st.scale and s["advised"] == a.scales[f"x{j + 1}"]
        assert s["ratio"] == pytest.approx(s["advised"] / s["shipped"])
    assert row["reproduced"] == all(abs(s["ratio"] - 1) <= aa.TOL for s in row["scales"].values())
    # the nominal figures, re-run here, in the signal's unit on both sides
    out = tmp_path / "advised.yaml"
    adv.write_profile(p, a, str(out), "grc-hil advise universal_motor_eda")
    for side, prof in (("shipped", p), ("advised", load_profile(str(out)))):
        h = row[side]
        spec = prof.control
        nominal = rb.run_metrics(prof, "grc", {})["rms_error"] / spec.states[spec.error_state].scale
        assert h["nominal_rms"] == pytest.approx(nominal, rel=1e-9), side
        assert h["nominal_rms"] <= h["worst_rms"] and h["passed"].endswith("/1")
    sh, ad = row["shipped"], row["advised"]
    no_worse = all(ad[k] <= sh[k] * (1 + aa.TOL) for k in ("nominal_rms", "worst_rms"))
    if row["reproduced"]:
        assert row["verdict"] == "reproduced"
    elif ad["ok"] and no_worse:
        assert row["verdict"] == "advised better or equal"
    elif ad["ok"] and not sh["ok"]:  # and tracks coarser
        assert row["verdict"] == "advised passes, shipped fails"
    elif (sh["ok"] and not ad["ok"]) or not no_worse:
        assert row["verdict"] == "advised worse" and row["why"]
    else:
        assert row["verdict"] == "neither passes"
    assert f"`{p.name}`" in aa.markdown([row]) and row["verdict"] in aa.markdown([row])


@pytest.mark.parametrize(
    "shipped_ok, advised_ok, advised_rms, verdict",
    [
        (False, True, 2.0, "advised passes, shipped fails"),  # coarser, but it passes
        (False, True, 0.5, "advised better or equal"),
        (True, True, 2.0, "advised worse"),
        (True, False, 0.5, "advised worse"),
        (False, False, 1.0, "neither passes"),
        (False, False, 2.0, "advised worse"),
    ],
)
def test_the_advise_audit_verdict_follows_the_harness_on_both_sides(
    monkeypatch, shipped_ok, advised_ok, advised_rms, verdict
):
    """The verdict from the two harness summaries (shipped first, then advised), by the
    rules of the tool's docstring; RMS relative to the shipped profile's 1.0."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    import advise_audit as aa

    def summary(ok, rms):
        return {
            "ok": ok,
            "nominal_rms": rms,
            "worst_rms": 2 * rms,
            "worst_case": "bore ×2",
            "worst_reasons": ["x"],
        }

    sides = iter([summary(shipped_ok, 1.0), summary(advised_ok, advised_rms)])
    monkeypatch.setattr(aa, "judge", lambda *a, **k: next(sides))
    monkeypatch.setattr(aa, "TOL", 0.01)
    row = aa.compare("universal_motor_eda", plants=1, jobs=1, refine=False)
    # the step tests alone halve this profile's x1 scale: a comparison, not `reproduced`
    assert not row["reproduced"], row["scales"]
    assert row["verdict"] == verdict, row["why"]


def test_the_advise_audit_reports_a_refused_rate_as_a_row(tmp_path):
    """A profile the advisor refuses (Experiment 1 at 100 Hz: the layers cannot fit) is a
    row with the advisor's reason, and no harness run."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    import advise_audit as aa

    text = open(f"{PROFILE_DIR}/pmsm_linear_eda.yaml", encoding="utf-8").read()
    assert "\nrate_hz: 1000\n" in text
    path = tmp_path / "slow_rate.yaml"
    path.write_text(text.replace("\nrate_hz: 1000\n", "\nrate_hz: 100\n"), encoding="utf-8")
    p = load_profile(str(path))
    a = adv.advise(p, EmulatedDevice(p, seed=0))
    row = aa.compare(str(path), plants=1, jobs=1)
    assert not a.rate_ok and row["verdict"] == "refused" and row["why"] == a.reason
    assert "shipped" not in row and "advised" not in row
    assert "**refused**" in aa.markdown([row])
