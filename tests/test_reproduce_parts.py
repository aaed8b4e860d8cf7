"""The pieces of `reproduce` and `tune`: perturbations, phase metrics, claim verdicts,
the search's determinism and its stated trajectory."""

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from grc_hil.analysis import reproduce as rp
from grc_hil.analysis import tune
from grc_hil.cli import main
from grc_hil.config.profile import load_profile, resolve


def test_perturbation_is_a_seeded_corner_of_the_box():
    p = load_profile("hda_wheel_motor")
    a, b = rp.perturbation(p, 3), rp.perturbation(p, 3)
    assert a == b
    assert rp.perturbation(p, 4) != a or rp.perturbation(p, 5) != a
    assert a["load"] in (0.7, 1.3)
    params = {k: v for k, v in a.items() if k != "load"}
    assert len(params) >= 8
    assert all(v in (pytest.approx(0.8), pytest.approx(1.2)) for v in params.values())
    # every name is a parameter the plant accepts (build_plant validates them)
    from grc_hil.emulation.plants import build_plant

    build_plant(dict(p.plant), p.source, seed=0, scale=a)


def _fake(t, r, y, rate, acc=None, error_state=1):
    n = len(t)
    ref = np.zeros((n, 3))
    ref[:, error_state] = r
    if error_state == 1:
        ref[:, 2] = acc if acc is not None else 0.0
    x = np.zeros((n, 2))
    x[:, error_state] = y
    desired = np.zeros((n, 2))
    desired[:, error_state] = r
    return SimResult_like(t, ref, x, desired, rate)


class SimResult_like(SimpleNamespace):
    def __init__(self, t, ref, x, desired, dt):
        super().__init__(t=t, ref=ref, x=x, desired=desired, dt=dt, error_state=1)

    @property
    def error(self):
        return self.x[:, 1] - self.desired[:, 1]


def test_settling_time_of_a_first_order_response_to_a_step():
    dt = 1e-3
    t = np.arange(0, 6, dt)
    r = np.where(t >= 1.0, 10.0, 0.0)
    tau = 0.2
    y = np.where(t >= 1.0, 10.0 * (1 - np.exp(-(t - 1.0) / tau)), 0.0)
    m = rp.phase_metrics(_fake(t, r, y, dt))
    # within 5 % of the 10-unit step when e^{−t/τ} ≤ 0.05: t = τ ln 20
    assert m["settling_s"] == pytest.approx(tau * math.log(20), abs=2e-3)
    # the plateau (≥ 1 s after the change) carries the small tail only
    assert m["plateau_rms"] < 0.1 < m["transient_rms"]


def test_plateau_error_growth_is_seen_in_the_thirds():
    dt = 1e-2
    t = np.arange(0, 30, dt)
    r = np.full_like(t, 5.0)
    r[0] = 0.0
    y = r + 0.01 * t  # drifts away: the last third is worse
    m = rp.phase_metrics(_fake(t, r, y, dt))
    assert m["plateau_rms_last_third"] > 3 * m["plateau_rms_first_third"]


def _results(e1, e2):
    def block(metrics):
        return {
            "error_unit": metrics.pop("_unit"),
            "controllers": {c: {"metrics": m} for c, m in metrics.items()},
            "robustness": {c: {"runs": []} for c in metrics},
        }

    return {"exp1": block(e1), "exp2": block(e2)}


def _m(rms, mx=None, rate=1.0, rough=1.0, settle=0.1, plat=0.1, first=0.1, last=0.1):
    return {
        "rms_error": rms,
        "max_error": mx or 2 * rms,
        "command_rate_rms": rate,
        "motion_roughness": rough,
        "settling_s": settle,
        "plateau_rms": plat,
        "plateau_rms_first_third": first,
        "plateau_rms_last_third": last,
    }


def test_claim_verdicts_follow_the_stated_readings():
    e1 = {"_unit": "cm", "grc": _m(0.05, mx=0.12, rate=1.0, rough=1.0), "pid": _m(0.16, rate=2.0, rough=3.0)}
    e2 = {
        "_unit": "cm/s",
        "grc": _m(1, settle=0.2, plat=0.10, first=0.1, last=0.1),
        "pid": _m(1, settle=0.1, plat=0.30, first=0.1, last=0.2),
        "mfac": _m(1, settle=0.3, plat=0.40, first=0.1, last=0.3),
        "bsmc": _m(1, settle=0.5, plat=0.12),
    }
    claims = {c["claim"]: c for c in rp.check_claims(_results(e1, e2))}
    assert all(c["verdict"] == "reproduced" for c in claims.values()), claims
    assert claims["GRC tracks position to about 1 mm"]["numbers"]["grc_max_error_mm"] == pytest.approx(1.2)
    # the 200 % reading is a ratio above 3: 2.9 is not enough
    e1["pid"] = _m(0.145, rate=2.0, rough=3.0)
    e1["_unit"] = "cm"
    e2b = {"_unit": "cm/s", **{k: v for k, v in e2.items() if k != "_unit"}}
    e2b["bsmc"] = _m(1, settle=0.5, plat=0.09)  # BSMC ahead of GRC
    claims = {c["claim"]: c for c in rp.check_claims(_results(e1, e2b))}
    assert claims["GRC is over 200 % more accurate than PID"]["verdict"] == "not reproduced"
    assert claims["GRC slightly outperforms BSMC"]["verdict"] == "not reproduced"
    assert claims["GRC and BSMC are best in steady state"]["verdict"] == "reproduced"


def test_dims_round_trip():
    for d in (tune.Dim("k", 1e-3, 1e3), tune.Dim("b", 0.0, 1.0, log=False)):
        for z in (0.0, 0.3, 1.0):
            assert d.encode(d.decode(z)) == pytest.approx(z)
    c = tune.Dim("n", 0, 1, choices=(1, 2, 5))
    assert [c.decode(z) for z in (0.0, 0.5, 0.99)] == [1, 2, 5]
    assert c.decode(c.encode(5)) == 5


def test_tuning_trajectory_is_not_the_reported_one():
    for name in ("pmsm_linear_eda", "hda_wheel_motor"):
        p = load_profile(name)
        ref, desc = tune.tuning_reference(p)
        assert "built-in" in desc
        T = max(p.reference.duration, ref.duration)
        ts = np.linspace(0, T, 500)
        a = np.array([p.reference.sample(t) for t in ts])
        b = np.array([ref.sample(t) for t in ts])
        assert np.max(np.abs(a - b)) > 0.1 * np.max(np.abs(a))


def _profile_copy(tmp_path, name, extra, **top):
    src = resolve(name)
    raw = yaml.safe_load(open(src, encoding="utf-8"))
    raw.setdefault("controllers", {}).update(extra)
    raw.update(top)
    dst = tmp_path / f"{name}.yaml"
    dst.write_text(yaml.safe_dump(raw, sort_keys=False))
    return str(dst)


def test_search_is_reproducible_and_honours_tuning_reference(tmp_path):
    path = _profile_copy(
        tmp_path,
        "pmsm_linear_eda",
        {"tuning_reference": {"kind": "quintic", "q0": 0.0, "q1": 3.0, "duration": 0.25}},
        rate_hz=1000,  # the search's behaviour, not the 6 kHz layers, is under test
    )
    p = load_profile(path)
    ref, desc = tune.tuning_reference(p)
    assert desc == "the profile's controllers.tuning_reference" and ref.duration == 0.25
    a = tune.search(p, "pid", budget=4, seed=7)
    b = tune.search(p, "pid", budget=4, seed=7)
    assert a.tuning == b.tuning and a.cost == b.cost
    assert a.evaluations == 4 and a.cost <= a.start_cost
    assert [h["cost"] for h in a.history] == [h["cost"] for h in b.history]
    with pytest.raises(ValueError, match="GRC keeps"):
        tune.search(p, "grc", budget=2)


def test_tune_command_prints_a_pasteable_block(tmp_path, capsys):
    path = _profile_copy(
        tmp_path,
        "pmsm_linear_eda",
        {"tuning_reference": {"kind": "quintic", "q0": 0.0, "q1": 3.0, "duration": 0.25}},
        rate_hz=1000,  # the search's behaviour, not the 6 kHz layers, is under test
    )
    rc = main(["tune", path, "--controller", "pid", "--budget", "3", "--seed", "2"])
    assert rc == 0
    out = capsys.readouterr().out
    block = yaml.safe_load(out)
    assert set(block["controllers"]) == {"pid"} and block["controllers"]["pid"]["k"] > 0
    assert "grc-hil tune pmsm_linear_eda --controller pid --budget 3 --seed 2" in out
    # pasted into the profile, it is what reproduce and sim use
    raw = yaml.safe_load(open(path))
    raw.setdefault("controllers", {}).update(block["controllers"])
    pasted = tmp_path / "pasted.yaml"
    pasted.write_text(yaml.safe_dump(raw))
    t, where = rp.tuning_for(load_profile(str(pasted)), "pid")
    assert t == block["controllers"]["pid"] and where == "profile controllers.pid"
    rc = main(["tune", path, "--controller", "pid", "--budget", "2", "--json"])
    lines = capsys.readouterr().out.strip().splitlines()
    assert rc == 0 and len(lines) == 1 and json.loads(lines[0])["evaluations"] == 2


def test_bad_baseline_tuning_in_a_profile_is_one_line_naming_file_and_key(tmp_path, capsys):
    path = _profile_copy(tmp_path, "pmsm_linear_eda", {"pid": {"kp": 3.0}})
    rc = main(["tune", path, "--controller", "pid", "--budget", "1"])
    err = capsys.readouterr().err
    assert rc == 2
    assert path in err and "controllers.pid.kp" in err and "unknown key" in err
    assert "Traceback" not in err
