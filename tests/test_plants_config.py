"""Plant sections: registry, presets, describe(), and clear errors for bad input."""

from __future__ import annotations

import pytest
import yaml

from grc_hil.emulation.plants import (
    MODELS,
    PRESET_DIR,
    build_plant,
    describe,
    describe_text,
    load_preset,
    presets,
)
from grc_hil.errors import ConfigError

SEVEN = [
    "universal_motor_eda",
    "pmsm_linear_eda",
    "pmsm_rotary_eda",
    "hda_cylinder",
    "hda_wheel_motor",
    "pda_cylinder",
    "pda_cylinder_valve",
]

CANONICAL = {
    "universal_motor": {"position", "velocity", "current"},
    "pmsm": {"position", "velocity", "i_a", "i_b", "i_c", "theta_e", "torque", "i_d", "i_q"},
    "hydraulic_cylinder": {"position", "velocity", "p_a", "p_b", "p_s"},
    "hydraulic_motor": {"position", "velocity", "wheel_velocity", "p_a", "p_b", "p_s", "spool"},
    "pneumatic_cylinder": {"position", "velocity", "acceleration", "p_a", "p_b"},
    "pneumatic_cylinder_valve": {"position", "velocity", "acceleration", "p_a", "p_b", "spool"},
    "pneumatic_linear": {"position", "velocity", "acceleration"},
}


def test_all_seven_presets_exist_and_build():
    assert set(SEVEN) <= set(presets())
    for name in presets():
        with open(PRESET_DIR / f"{name}.yaml") as fh:
            raw = yaml.safe_load(fh)
        assert list(raw) == ["plant"]
        plant = build_plant(raw["plant"], f"{name}.yaml", seed=0)
        assert CANONICAL[plant.model] <= set(plant.outputs)
        m = plant.measure()
        assert set(m) == set(plant.outputs)
        plant.step({}, 1e-3)  # no command yet: the device's idle input


def test_models_registry_and_describe():
    assert set(MODELS) == set(CANONICAL)
    for model in MODELS:
        d = describe(model)
        assert d["model"] == model and d["inputs"] and d["outputs"]
        for p in d["params"]:
            assert p["unit"] and p["meaning"]
        assert model in describe_text(model)
    names = {p["name"] for p in describe("pmsm")["params"]}
    assert {"n_p", "R_s", "L_d", "L_q", "psi", "dR_s", "lead", "gear_ratio", "u_dc"} <= names


def test_preset_reference_with_overrides():
    p = build_plant({"preset": "hda_cylinder", "params": {"m": 800.0}, "sensors": {}}, "prof.yaml")
    assert p.p["m"] == 800.0
    assert p.p["A"] == load_preset("hda_cylinder")["params"]["A"]


def _err(section, scale=None):
    with pytest.raises(ConfigError) as ei:
        build_plant(section, "prof.yaml", scale=scale)
    assert ei.value.source == "prof.yaml"
    assert "Traceback" not in str(ei.value)
    return ei.value


def _hda(**over):
    sec = load_preset("hda_cylinder")
    for k, v in over.items():
        if k == "params":
            sec["params"] = {**sec["params"], **v}
        else:
            sec[k] = v
    return sec


@pytest.mark.parametrize(
    "section,path,words",
    [
        ("not a mapping", "plant", "mapping"),
        ({"model": "warp_drive"}, "plant.model", "unknown plant model"),
        ({"model": "pmsm", "colour": 1}, "plant.colour", "unknown key"),
        ({"preset": "nope"}, "plant.preset", "unknown preset"),
        ({"preset": "hda_cylinder", "model": "pmsm"}, "plant.model", "preset"),
    ],
)
def test_bad_top_level(section, path, words):
    e = _err(section)
    assert e.path == path and words in e.message


@pytest.mark.parametrize(
    "params,path,words",
    [
        ({"J_m2": 1.0}, "plant.params.J_m2", "unknown parameter"),
        ({"m": "heavy"}, "plant.params.m", "expected a number"),
        ({"m": True}, "plant.params.m", "expected a number"),
        ({"m": -5.0}, "plant.params.m", "> 0"),
        ({"beta_e": 0}, "plant.params.beta_e", "> 0"),
        ({"C_t": -1e-12}, "plant.params.C_t", ">= 0"),
        ({"V0": 1e-4}, "plant.params.V0", "A·stroke/2"),
        ({"P_r": 30e6}, "plant.params.P_r", "below P_s"),
        ({"p_min": float("nan")}, "plant.params.p_min", "number"),
    ],
)
def test_bad_params(params, path, words):
    e = _err(_hda(params=params))
    assert e.path == path and words in e.message


def test_missing_required_param():
    sec = _hda()
    del sec["params"]["beta_e"]
    e = _err(sec)
    assert e.path == "plant.params.beta_e" and "required" in e.message


def test_bad_choice_and_integer():
    sec = load_preset("pmsm_linear_eda")
    sec["params"]["transmission"] = "chain"
    assert _err(sec).path == "plant.params.transmission"
    sec = load_preset("pmsm_linear_eda")
    sec["params"]["n_p"] = 2.5
    assert _err(sec).path == "plant.params.n_p"
    sec = load_preset("pmsm_linear_eda")
    sec["params"]["dL_q"] = -2e-3  # L_q + ΔL_q < 0
    assert _err(sec).path == "plant.params.dL_q"


@pytest.mark.parametrize(
    "over,path",
    [
        ({"load": [{"kind": "gust", "value": 1}]}, "plant.load[0].kind"),
        ({"load": [{"kind": "step", "value": 1}]}, "plant.load[0].t"),
        ({"load": [{"kind": "constant", "value": 1, "colour": 2}]}, "plant.load[0].colour"),
        ({"load": [{"kind": "ramp", "t0": 2.0, "t1": 1.0, "value": 3}]}, "plant.load[0].t1"),
        ({"load": "heavy"}, "plant.load"),
        ({"supply": {"kind": "square"}}, "plant.supply.kind"),
        ({"supply": {"amplitude_frac": 2.0}}, "plant.supply"),
        ({"supply": {"noise_frac": -0.1}}, "plant.supply.noise_frac"),
        ({"sensors": {"altitude": {"noise_std": 1.0}}}, "plant.sensors.altitude"),
        ({"sensors": {"position": {"noise_std": -1.0}}}, "plant.sensors.position.noise_std"),
        ({"sensors": {"position": {"jitter": 1.0}}}, "plant.sensors.position.jitter"),
        ({"initial": {"position": 1.0}}, "plant.initial.position"),
        ({"initial": {"spin": 1.0}}, "plant.initial.spin"),
        ({"step_s": 0.1}, "plant.step_s"),
        ({"step_s": -1e-4}, "plant.step_s"),
    ],
)
def test_bad_sections(over, path):
    assert _err(_hda(**over)).path == path


def test_bad_scale():
    assert _err(_hda(), scale={"mass": 1.2}).path == "scale.mass"
    assert _err(_hda(), scale={"m": "big"}).path == "scale.m"
    e = _err(_hda(), scale={"m": -1.0})
    assert e.path.startswith("plant.params.m") and "scaled" in e.path


def test_pneumatic_eq16_needs_its_coefficients_and_runs_with_them():
    sec = load_preset("pda_cylinder")
    sec["params"]["flow_model"] = "eq16"
    assert _err(sec).path == "plant.params.c11"
    # coefficients matching the ISO flow at full opening and 50 % supply pressure drop
    sec["params"].update({"c11": 2.0e-5, "c12": 0.0, "c21": 2.0e-5, "c22": 0.0})
    p = build_plant(sec, "t")
    for _ in range(300):
        p.step({"valve": 6.0}, 1e-3)
        tr = p.truth()
        assert 101325.0 * 0.99 <= tr["p_b"] <= 7e5 * 1.01 and tr["p_a"] <= 7e5 * 1.01
    assert tr["position"] == pytest.approx(0.1)  # pushed out to the end of the stroke
