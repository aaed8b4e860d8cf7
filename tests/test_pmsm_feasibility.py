"""tools/pmsm_feasibility.py: the emulator-side check that tells a PMSM profile's failing
harness case apart, the actuator's limits or GRC's at its rate (README "Robustness harness")."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from grc_hil.analysis import robustness as rb
from grc_hil.config.profile import PROFILE_DIR, load_profile

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import pmsm_feasibility as pf

#: the harness's adversarial plant of pmsm_linear_eda in its proportional form (below)
ADVERSARIAL = dict(R_s=0.7, L_d=0.7, L_q=1.3, psi=0.7, J_m=1.3, b_m=1.3, J_load=1.148, b_load=1.3)
ADVERSARIAL.update(F_c=1.3, load=1.5)


@pytest.fixture(scope="module")
def proportional(tmp_path_factory):
    """Experiment 1 as it shipped before its integral layers: the proportional i_d and i_q
    layers of eq. 21 at 6 kHz, i_d in 7.69 A (s_4 = 0.13), u1 at the motor's 400 A limit:
    the layer `--grc-d`'s bound is about."""
    text = open(f"{PROFILE_DIR}/pmsm_linear_eda.yaml", encoding="utf-8").read()
    text, n_int = re.subn(r",\s*integral: [0-9.e-]+\}", "}", text)
    text, n_law = re.subn(r"\n  ui[34]: \{[^}]*\}", "", text)
    text = text.replace("\nrate_hz: 1000\n", "\nrate_hz: 6000\n")
    text = text.replace(
        "unit: 45.5 A, signal: {park: d, a: i_a, b: i_b, angle: theta_e}, scale: 0.022}",
        "unit: 7.69 A, signal: {park: d, a: i_a, b: i_b, angle: theta_e}, scale: 0.13}",
    )
    text = text.replace(
        "u1: {unit: 33.3 A, u_min: -7.2, u_max: 7.2,", "u1: {unit: 33.3 A, u_min: -12.0, u_max: 12.0,"
    )
    assert (
        n_int == n_law == 2 and "rate_hz: 6000" in text and "scale: 0.13}" in text and "u_max: 12.0," in text
    )
    path = tmp_path_factory.mktemp("exp1") / "pmsm_linear_eda_proportional.yaml"
    path.write_text(text, encoding="utf-8")
    p = load_profile(str(path))
    assert all(s.integral is None for s in p.control.states)
    return p


def test_the_adversarial_plant_is_within_the_actuator_but_not_within_the_d_layer(proportional):
    p = proportional
    d = pf.demand(p, ADVERSARIAL)
    assert d["peak_iq"] < d["i_lim"] and d["peak_u"] < d["u_lim"]  # the actuator can
    g = pf.grc_d_layer(p, ADVERSARIAL, d)
    assert g["first_t"] is not None and g["stall_torque_ratio"] < 0.5
    assert g["fs_needed"] > 10_000.0  # beyond the highest rate_hz a profile may ask
    nominal = pf.grc_d_layer(p, {}, pf.demand(p, {}))
    assert nominal["first_t"] is None and nominal["fs_needed"] <= p.control.rate_hz


def test_an_ideal_drive_tracks_the_adversarial_plant_within_the_current_limit(proportional):
    p = proportional
    d = pf.demand(p, ADVERSARIAL)
    b = pf.best_effort(p, ADVERSARIAL, d["iq"], d["t"][1] - d["t"][0], d["i_lim"])
    assert b["max"] < 1e-4 and b["at_limit"] == 0.0  # under 0.1 mm, never at 400 A


@pytest.mark.slow  # real harness runs of a 6 kHz profile
def test_the_d_layer_bound_predicts_the_harness_verdict_on_real_runs(proportional):
    """A seeded plant the bound finds short fails the harness; one it finds enough passes."""
    p = proportional
    plants = rb.plant_set(p, 8)
    ratio = [pf.grc_d_layer(p, s, pf.demand(p, s))["stall_torque_ratio"] for s in plants]
    short = next(i for i, r in enumerate(ratio) if r < 0.9)
    enough = next(i for i, r in enumerate(ratio) if r > 1.1)
    nom = rb.run_metrics(p, "grc", {})
    v_short = rb.verdict(rb.run_metrics(p, "grc", {}, plants[short], seed=1 + short), nom)
    v_enough = rb.verdict(rb.run_metrics(p, "grc", {}, plants[enough], seed=1 + enough), nom)
    assert not v_short["ok"] and v_enough["ok"], (short, v_short["reasons"], enough, v_enough["reasons"])
