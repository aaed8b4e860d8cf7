"""`grc-hil report`: plots and a summary whose figures match the logged data."""

from __future__ import annotations

import json

import pytest

from grc_hil.cli import main
from grc_hil.telemetry.mcap import McapLogger


def write_run(path, n=400):
    with McapLogger(path, node="rig", profile_text="name: eda\n", chunk_size=4096, rotate_bytes=32768) as log:
        for i in range(n):
            e1 = 0.5 if i % 2 else -0.5  # RMS 0.5, max 0.5
            log.offer(
                {
                    "kind": "state",
                    "axis": "lift",
                    "t": i * 1e-3,
                    "wall": 1.7e9 + i * 1e-3,
                    "cycle": i,
                    "mode": "RUNNING",
                    "x": [e1, 0.0, 1.0],
                    "x_d": [0.0, 0.0, 1.0],
                    "e": [e1, 0.0, 0.0],
                    "z": [e1, 0.0, 0.0],
                    "chi_hat": [0.01 * i, 0.0],
                    "u": [0.0, 0.0, 30.0],
                    "u_sat": [0.0, 0.0, 24.0],
                    "saturated": [False, False, i % 4 == 0],
                    "state_names": ["position", "velocity", "current"],
                    "units": ["m", "m/s", "A"],
                }
            )
            log.offer(
                {
                    "kind": "command",
                    "axis": "lift",
                    "t": i * 1e-3,
                    "cycle": i,
                    "commands": {"voltage": 24.0 if i % 4 == 0 else 3.0},
                    "limits": {"voltage": [-24.0, 24.0]},
                    "saturated": {"voltage": i % 4 == 0},
                }
            )
            log.offer(
                {
                    "kind": "loop",
                    "t": i * 1e-3,
                    "cycle": i,
                    "total_us": float(i % 100),
                    "wake_us": 50.0,
                    "overruns": i // 200,
                    "missed": 0,
                    "drops": {"mcap": 0, "zenoh": 0},
                }
            )
        log.offer(
            {
                "kind": "event",
                "t": 0.3,
                "level": "error",
                "axis": "lift",
                "message": "position sensor stale",
                "code": "sensor.stale",
            }
        )
    return log.paths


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
    lp = summ["loop"]
    assert lp["cycles"] == 400 and lp["total_us_max"] == 99.0 and lp["overruns"] == 1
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
    assert "| position | m | 0.5 | 0.5 |" in md and "25.00 %" in md and "sensor.stale" in md
    assert "![loop timing](loop_timing.png)" in md


def test_report_bad_input(tmp_path, capsys):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"nope")
    assert main(["report", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    with McapLogger(tmp_path / "empty.mcap"):
        pass
    assert main(["report", str(tmp_path / "empty.mcap"), "--out", str(tmp_path / "o")]) == 2
    assert "no grc-hil channels" in capsys.readouterr().err
