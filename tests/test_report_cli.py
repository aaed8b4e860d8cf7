"""`grc-hil report`: plots and a summary whose figures match the logged data."""

from __future__ import annotations

import json

import pytest

from grc_hil.cli import main
from grc_hil.runtime.records import AxisInfo, axis_record, event_record, loop_record, start_record
from grc_hil.telemetry.mcap import McapLogger

LIFT = AxisInfo(
    "lift",
    ("voltage",),
    (-24.0,),
    (24.0,),
    state_names=("position", "velocity", "current"),
    units=("m", "m/s", "A"),
    desired=("ref", "ref", 1.0),
    u_names=("u0", "u1", "u2"),
    u_lo=(-1.0, -1.0, -24.0),
    u_hi=(1.0, 1.0, 24.0),
    limits={"voltage": (-24.0, 24.0)},
)


def write_run(path, n=400):
    with McapLogger(path, node="rig", profile_text="name: eda\n", chunk_size=4096, rotate_bytes=32768) as log:
        log.offer(start_record([LIFT], node="rig", rate_hz=1000.0, wall_offset=1.7e9))
        for i in range(n):
            e1 = 0.5 if i % 2 else -0.5  # RMS 0.5, max 0.5
            v = 24.0 if i % 4 == 0 else 3.0
            log.offer(
                axis_record(
                    i,
                    i * 1e-3,
                    x=[e1, 0.0, 1.0],
                    ref=[0.0, 0.0, 0.0],
                    u_raw=[v],
                    u=[v],
                    diag=[(e1, 0.0, 0.0), (0.01 * i, 0.0), (0.0, 0.0, 30.0), (0.0, 0.0, 24.0)],
                )
            )
            log.offer(
                loop_record(
                    i,
                    i * 1e-3,
                    total=(i % 100) * 1e-6,
                    wake_latency=50e-6,
                    overruns=i // 200,
                    missed=i // 100,
                    late=i // 300,
                )
            )
        log.offer(event_record(0.3, "error", "lift", "sensor.stale", "position sensor stale"))
    return log.paths


@pytest.mark.slow
def test_report_figures_and_plots(tmp_path, capsys):
    paths = write_run(tmp_path / "run.mcap")
    assert len(paths) > 1  # rotated segments are read as one run
    out = tmp_path / "rep"
    assert main(["report", *map(str, paths), "--out", str(out), "--json"]) == 0
    summ = json.loads(capsys.readouterr().out)
    ax = summ["axes"]["lift"]
    assert ax["samples"] == 400
    assert ax["states"]["position"]["rms_error"] == pytest.approx(0.5)
    assert ax["states"]["position"]["max_abs_error"] == pytest.approx(0.5)
    assert ax["states"]["velocity"]["rms_error"] == 0.0 and ax["states"]["current"]["unit"] == "A"
    assert ax["commands"]["voltage"]["saturated_fraction"] == pytest.approx(0.25)
    assert ax["commands"]["voltage"]["limits"] == [-24.0, 24.0]
    assert ax["chi_hat_final"][0] == pytest.approx(3.99)
    # a law without integral layers: χ̂ by the controls' keys in the state channel
    assert ax["chi_hat_names"] == [f"u{j}" for j in range(len(ax["chi_hat_final"]))]
    assert "Final chi_hat: u0 " in (out / "summary.md").read_text()
    lp = summ["loop"]
    assert lp["cycles"] == 400 and lp["total_us_max"] == pytest.approx(99.0) and lp["overruns"] == 1
    assert (lp["missed"], lp["late"]) == (3, 1)  # the counts of the last loop message
    assert lp["total_us_p50"] == pytest.approx(49.5)
    assert summ["events"][0]["code"] == "sensor.stale" and summ["events"][0]["level"] == "error"
    for name in (
        "lift_states.png",
        "lift_errors.png",
        "lift_commands.png",
        "lift_chi_hat.png",
        "loop_timing.png",
    ):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "summary.md").read_text()
    # a log without SI conversion data: the states as logged, and the summary says so
    assert "| position | - | m | 0.5 | 0.5 | m | 0.5 |" in md and "25.00 %" in md
    assert "this log carries no SI conversion" in md and "sensor.stale" in md
    assert "![loop timing](loop_timing.png)" in md
    assert "| overruns | missed | late |" in md and "| 1 | 3 | 1 |" in md


def test_report_bad_input(tmp_path, capsys):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"nope")
    assert main(["report", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    with McapLogger(tmp_path / "empty.mcap"):
        pass
    assert main(["report", str(tmp_path / "empty.mcap"), "--out", str(tmp_path / "o")]) == 2
    assert "no grc-hil channels" in capsys.readouterr().err
