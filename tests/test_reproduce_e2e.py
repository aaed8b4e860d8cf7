"""`grc-hil reproduce --quick` end to end, and its agreement with `grc-hil sim`."""

import json
import math
import os

import pytest

from grc_hil.analysis import reproduce as rp
from grc_hil.analysis import sim
from grc_hil.cli import main
from grc_hil.config.profile import load_profile

FILES = ("results.md", "results.json", "exp1_tracking.png", "exp2_tracking.png", "robustness.png")
METRICS = (
    "rms_error",
    "max_error",
    "steady_state_error",
    "control_effort",
    "saturated_fraction",
    "command_rate_rms",
)


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["reproduce", "--quick", "--json", "--out", str(out)])
    assert rc == 0
    lines = buf.getvalue().strip().splitlines()
    assert len(lines) == 1  # exactly one JSON object on stdout
    return out, json.loads(lines[0])


@pytest.mark.slow
def test_quick_writes_every_file(quick):
    out, _view = quick
    for name in FILES:
        path = out / name
        assert path.is_file() and path.stat().st_size > 0, name
    for name in FILES[2:]:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "results.md").read_text()
    for c in ("GRC", "PID", "MFAC", "BSMC"):
        assert f"| {c} |" in md
    assert "The paper's claims" in md and "Robustness" in md
    on_disk = json.loads((out / "results.json").read_text())
    assert set(on_disk["exp1"]["controllers"]) == {"grc", "grc_literal", "pid"}
    assert set(on_disk["exp2"]["controllers"]) == {"grc", "grc_literal", "pid", "mfac", "bsmc"}


@pytest.mark.slow
def test_each_nominal_run_is_logged_like_sim_and_the_daemon(quick, tmp_path):
    from mcap.reader import make_reader

    out, _view = quick
    for ex, ctrls in (("exp1", ("grc", "pid")), ("exp2", ("grc", "pid", "mfac", "bsmc"))):
        for c in ctrls:
            with open(out / f"{ex}_{c}.mcap", "rb") as f:
                summary = make_reader(f).get_summary()
            topics = {ch.topic for ch in summary.channels.values()}
            assert {f"/grc/{c}/state", f"/grc/{c}/command"} <= topics, topics
            assert summary.statistics.message_count > 1000
    assert main(["report", str(out / "exp1_grc.mcap"), "--out", str(tmp_path / "r")]) == 0
    assert (tmp_path / "r" / "summary.md").is_file()


@pytest.mark.slow
def test_json_view_has_finite_metrics_with_units_and_verdicts(quick):
    _, view = quick
    assert set(view["exp1"]) >= {"grc", "pid"}
    assert set(view["exp2"]) >= {"grc", "pid", "mfac", "bsmc"}
    for ex, ctrls in (("exp1", ("grc", "pid")), ("exp2", ("grc", "pid", "mfac", "bsmc"))):
        for c in ctrls:
            m = view[ex][c]["metrics"]
            for k in METRICS:
                assert isinstance(m[k], float) and math.isfinite(m[k]), (ex, c, k)
                assert k in view[ex][c]["units"]
            assert view[ex][c]["units"]["rms_error"] == view[ex]["_run"]["error_unit"]
            spread = view[ex][c]["robustness"]["rms_error"]
            assert spread["min"] <= spread["mean"] <= spread["max"]
    assert len(view["claims"]) == 8
    assert {c["verdict"] for c in view["claims"]} <= {"reproduced", "not reproduced"}
    assert view["meta"]["seeds"] == 2


@pytest.mark.slow
def test_nominal_metrics_are_exactly_what_sim_computes(quick):
    """Same profile, controller, tuning, seed and duration → the same figures."""
    _, view = quick
    for ex in ("exp1", "exp2"):
        run = view[ex]["_run"]
        profile = load_profile(os.path.join(rp.REPO_DIR, run["profile"]))
        for c in ("grc", "pid") if ex == "exp1" else ("mfac", "bsmc"):
            res = sim.run(
                profile,
                c,
                duration=run["duration_s"],
                seed=0,
                tuning=view[ex][c]["tuning"] if c != "grc" else None,
            )
            m = res.metrics()
            for k in METRICS:
                assert m[k] == pytest.approx(view[ex][c]["metrics"][k], rel=1e-12, abs=1e-15)


@pytest.mark.slow
def test_nominal_metrics_match_the_sim_command(quick, capsys):
    _, view = quick
    run = view["exp1"]["_run"]
    for c in ("grc", "pid"):
        capsys.readouterr()
        rc = main(
            [
                "sim",
                os.path.join(rp.REPO_DIR, run["profile"]),
                "--controller",
                c,
                "--duration",
                str(run["duration_s"]),
                "--seed",
                "0",
                "--bus",
                "inproc",
                "--json",
            ]
        )
        assert rc == 0
        s = json.loads(capsys.readouterr().out)
        for k in METRICS:
            assert s[k] == pytest.approx(view["exp1"][c]["metrics"][k], rel=1e-12, abs=1e-15)


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["pid", "mfac", "bsmc"])
def test_sim_logs_a_baseline_run_to_mcap(tmp_path, controller, capsys):
    """Baselines report scalar diagnostics; the log takes them as well as GRC's vectors."""
    path = tmp_path / "run.mcap"
    assert (
        main(
            [
                "sim",
                "pmsm_linear_eda",
                "--controller",
                controller,
                "--duration",
                "0.5",
                "--bus",
                "inproc",
                "--mcap",
                str(path),
                "--json",
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["report", str(path), "--out", str(tmp_path / "r")]) == 0
