"""`grc-hil check`: every kind of bad profile gets one clear line and exit code 2."""

import copy
import math

import pytest
import yaml

from grc_hil.cli import main
from grc_hil.config.profile import load_profile, shipped_profiles

BASE = {
    "name": "t",
    "kind": "hda_cylinder",
    "rate_hz": 1000,
    "signals": {
        "position": {"unit": "m", "max_age_ms": 5},
        "velocity": {"unit": "m/s", "max_age_ms": 5},
        "p_a": {"unit": "Pa", "max_age_ms": 5},
        "p_b": {"unit": "Pa", "max_age_ms": 5},
    },
    "states": {
        "x1": {"name": "x_L", "unit": "mm", "signal": "position", "scale": 1000},
        "x2": {"name": "xdot_L", "unit": "mm/s", "signal": "velocity", "scale": 1000},
        "x3": {"name": "P_l", "unit": "MPa", "signal": {"difference": ["p_a", "p_b"]}, "scale": 1e-6},
    },
    "controls": {
        "u0": {"u_min": -100, "u_max": 100, "k": 3, "eps": 1, "gamma": 0.001, "delta": 0.01, "unit": "mm/s"},
        "u1": {"u_min": -15, "u_max": 15, "k": 3, "eps": 1, "gamma": 0.001, "delta": 0.01, "unit": "MPa"},
        "u2": {
            "u_min": -10,
            "u_max": 10,
            "k": 3,
            "eps": 1,
            "gamma": 0.001,
            "delta": 0.01,
            "unit": "V",
            "command": "valve",
            "safe": 0.0,
        },
    },
    "reference": {"kind": "quintic", "q0": 0, "q1": 100, "duration": 2.0},
}


def write(tmp_path, raw, name="p.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(raw) if not isinstance(raw, str) else raw)
    return str(path)


def run_check(tmp_path, raw, capsys):
    path = write(tmp_path, raw)
    code = main(["check", path])
    err = capsys.readouterr().err.strip()
    return code, err, path


def mutate(fn):
    raw = copy.deepcopy(BASE)
    fn(raw)
    return raw


CASES = [
    ("missing key", lambda r: r.pop("rate_hz"), "rate_hz", "missing required key"),
    ("missing nested key", lambda r: r["controls"]["u1"].pop("k"), "controls.u1.k", "missing"),
    ("wrong type", lambda r: r.__setitem__("rate_hz", "fast"), "rate_hz", "expected a number"),
    (
        "wrong type gain",
        lambda r: r["controls"]["u0"].__setitem__("eps", [1]),
        "controls.u0.eps",
        "expected a number",
    ),
    (
        "negative gain",
        lambda r: r["controls"]["u2"].__setitem__("gamma", -0.001),
        "controls.u2.gamma",
        "must be > 0",
    ),
    (
        "u_min >= u_max",
        lambda r: r["controls"]["u1"].update(u_min=5, u_max=5),
        "controls.u1",
        "u_min (5) must be < u_max (5)",
    ),
    (
        "unknown kind",
        lambda r: r.__setitem__("kind", "steam_engine"),
        "kind",
        "unknown actuator kind 'steam_engine'",
    ),
    ("rate zero", lambda r: r.__setitem__("rate_hz", 0), "rate_hz", "must be > 0"),
    ("rate negative", lambda r: r.__setitem__("rate_hz", -100), "rate_hz", "must be > 0"),
    (
        "state mapped to no signal",
        lambda r: r["states"]["x2"].pop("signal"),
        "states.x2.signal",
        "missing required key",
    ),
    (
        "state mapped to undeclared signal",
        lambda r: r["states"]["x1"].__setitem__("signal", "encoder"),
        "states.x1.signal",
        "signal 'encoder' is not declared",
    ),
    (
        "state signal null",
        lambda r: r["states"]["x1"].__setitem__("signal", None),
        "states.x1.signal",
        "mapped to no signal",
    ),
    ("unknown top key", lambda r: r.__setitem__("colour", "red"), "colour", "unknown key"),
    (
        "unknown nested key",
        lambda r: r["controls"]["u0"].__setitem__("kp", 1),
        "controls.u0.kp",
        "unknown key",
    ),
    ("missing state", lambda r: r["states"].pop("x3"), "states.x3", "missing required key"),
    (
        "safe outside limits",
        lambda r: r["controls"]["u2"].__setitem__("safe", 11),
        "controls.u2.safe",
        "outside",
    ),
    (
        "real input without command",
        lambda r: r["controls"]["u2"].pop("command"),
        "controls.u2.command",
        "missing",
    ),
    (
        "bad reference kind",
        lambda r: r["reference"].__setitem__("kind", "spline"),
        "reference.kind",
        "unknown reference kind",
    ),
    (
        "unknown baseline",
        lambda r: r.__setitem__("controllers", {"lqr": {"q": 1}}),
        "controllers.lqr",
        "unknown controller",
    ),
    (
        "bad baseline tuning",
        lambda r: r.__setitem__("controllers", {"pid": {"kp": 1}}),
        "controllers.pid.kp",
        "unknown key",
    ),
    (
        "neutral outside the limits",
        lambda r: r["controls"]["u2"].__setitem__("neutral", 12),
        "controls.u2.neutral",
        "not inside",
    ),
    (
        "neutral on a virtual control",
        lambda r: r["controls"]["u1"].__setitem__("neutral", 1),
        "controls.u1.neutral",
        "unknown key",
    ),
    ("non-finite", lambda r: r["controls"]["u0"].__setitem__("k", float("inf")), "controls.u0.k", "finite"),
]


@pytest.mark.parametrize("label,fn,path,msg", CASES, ids=[c[0] for c in CASES])
def test_bad_profile_one_clear_line_exit_2(tmp_path, capsys, label, fn, path, msg):
    code, err, file = run_check(tmp_path, mutate(fn), capsys)
    assert code == 2
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    assert file in err
    assert f": {path}:" in err, err
    assert msg in err, err


def test_invalid_yaml_and_missing_file(tmp_path, capsys):
    path = write(tmp_path, "name: [unclosed\n")
    assert main(["check", path]) == 2
    err = capsys.readouterr().err
    assert "not valid YAML" in err and path in err
    assert main(["check", str(tmp_path / "nope.yaml")]) == 2
    assert "no such profile" in capsys.readouterr().err


def test_valid_profile_without_plant_is_explained(tmp_path, capsys):
    code, err, _path = run_check(tmp_path, BASE, capsys)
    assert code == 0, err


@pytest.mark.parametrize("path", shipped_profiles(), ids=lambda p: p.rsplit("/", 1)[-1])
def test_shipped_profiles_check_clean(path, capsys):
    assert main(["check", path]) == 0
    out = capsys.readouterr().out
    assert "OK" in out and "plant (emulator only)" in out


def test_every_table1_row_has_a_profile():
    kinds = {load_profile(p).control.kind for p in shipped_profiles()}
    assert kinds == {
        "universal_motor",
        "pmsm_linear",
        "pmsm_rotary",
        "hda_cylinder",
        "hda_motor_valve",
        "pda",
        "pda_valve",
    }


def _um_with(tmp_path, edit):
    from grc_hil.config.profile import resolve

    raw = yaml.safe_load(open(resolve("universal_motor_eda")).read())
    edit(raw)
    path = tmp_path / "um.yaml"
    path.write_text(yaml.safe_dump(raw))
    return str(path)


def test_two_states_of_one_name_are_refused(tmp_path, capsys):
    """State names key the state channel's vectors (x.theta): two states of one name would
    log one value for both."""
    path = _um_with(tmp_path, lambda r: r["states"]["x2"].update(name="theta"))
    assert main(["check", path]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert f"{path}: states.x2.name: 'theta' is the name of x1 too" in err


@pytest.mark.parametrize(
    "edit,ok",
    [
        (lambda r: r["states"]["x2"].update(scale=0.32), False),  # x2 twice x1's unit
        (lambda r: r["states"]["x1"].update(scale="auto"), False),  # 1 against 0.16
        # the same unit in other signal units: position in deg, x1 scaled to match x2's rad/s
        (
            lambda r: (
                r["signals"]["position"].update(unit="deg"),
                r["states"]["x1"].update(scale=0.16 * math.pi / 180.0),
            ),
            True,
        ),
        (lambda r: [s.update(scale="auto") for s in r["states"].values()], True),  # both unadvised
    ],
)
def test_x1_and_x2_share_one_unit(tmp_path, capsys, edit, ok):
    """z2 = x2 − ẋ_d − Sat(u0) takes ẋ_d in x1's unit per second (README, the control law):
    x2 must be in that unit, whatever units the two signals come in."""
    path = _um_with(tmp_path, edit)
    code = main(["check", path])
    err = capsys.readouterr().err.strip()
    if ok:
        assert code == 0, err
    else:
        assert code == 2 and len(err.splitlines()) == 1
        assert f"{path}: states.x2.scale: " in err and "x1's unit per second" in err
