"""The loop benchmark helpers produce the figures `grc-hil bench` reports (shape only: speed
is machine-dependent and is never asserted)."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

TOOLS = Path(__file__).resolve().parent.parent / "tools"
sys.path.insert(0, str(TOOLS))

import bench_loop  # noqa: E402


@pytest.mark.slow
def test_run_bench_keys_and_frames():
    res = bench_loop.run_bench(
        axes=(1, 2),
        rate=500.0,
        seconds=0.05,
        rate_seconds=0.02,
        rounds=2,
        scale_seconds=0.02,
        scale_rates=(250, 500),
        scale_axes=(1, 2),
    )
    json.dumps(res)
    assert [r["n"] for r in res["axes"]] == [1, 2]
    for r in res["axes"]:
        for k in (
            "cycle_p50_us",
            "cycle_p99_us",
            "raw_io_p50_us",
            "cost_ratio",
            "ceiling_p50_us",
            "ceiling_ratio",
        ):
            assert isinstance(r[k], float) and r[k] > 0 and math.isfinite(r[k]), (k, r)
        assert r["cycle_p99_us"] >= r["cycle_p50_us"]
        assert set(r["stage_p50_us"]) == {"read", "update", "write", "publish"}
        assert r["max_rate_hz"] is None or r["max_rate_hz"] in bench_loop.LADDER
        assert r["rate_ladder"] and r["rate_ladder"][0]["rate_hz"] == bench_loop.LADDER[0]
        # the same frames as the real driver moves: sensors in, commands out, per axis, and
        # the same objects: immutable bytes, as the drivers send them
        assert r["frames_in_per_cycle"] >= r["n"] and r["frames_out_per_cycle"] >= r["n"]
        assert r["frame_data_types"] == ["bytes"]
        assert r["axis_states"] == ["STOPPING"]
    for k in ("wake_p99_us", "bare_wake_p99_us", "wake_p99_ratio", "wake_p50_us", "bare_wake_max_us"):
        assert isinstance(res[k], float) and res[k] >= 0, k
    # the ceiling: its figure for one axis, and commands equal to the loop's
    c = res["ceiling"]
    assert c["n"] == 1 and c["cycle_p50_us"] == res["axes"][0]["ceiling_p50_us"]
    assert c["ratio"] == res["axes"][0]["ceiling_ratio"] and c["commands_max_diff"] <= 1e-3
    assert res["ceiling_check"]["cycles_compared"] > 100
    # scale: one row per axis count with a fit, and the rate × axes grid
    sc = res["scale"]
    assert [r["n"] for r in sc["per_axes"]] == [1, 2]
    assert sc["fit"]["points"] == 2 and isinstance(sc["fit"]["per_axis_us"], float)
    grid = sc["rates"]
    assert {(r["rate_hz"], r["n"]) for r in grid["runs"]} == {(250, 1), (250, 2), (500, 1), (500, 2)}
    for r in grid["runs"]:
        assert r["cycle_p50_us"] > 0 and 0 <= r["overrun_fraction"] <= 1 and 0 <= r["missed_fraction"] <= 1
    assert set(grid["fits"]) == {"250", "500"}
    assert set(res["baselines"]) >= {"raw_io", "ceiling", "bare_wake", "cyclictest"}
    ct = res["cyclictest"]
    if shutil.which("cyclictest"):
        assert ct["available"] and ct["samples"] > 0, ct
        assert 0 <= ct["wake_p50_us"] <= ct["wake_p99_us"] <= ct["wake_max_us"]
    else:
        assert ct == {"available": False, "note": "rt-tests not installed"}


def test_ceiling_sends_the_loops_commands():
    """The hand-written ceiling is only a fair ceiling if it computes what the loop computes:
    on the same moving sensor frames, cycle by cycle, its commands equal the loop's to 1 mV."""
    got = bench_loop.ceiling_matches_daemon("universal_motor_eda", cycles=1500)
    assert got["cycles_compared"] >= 1490
    lo, hi = got["command_span"]
    assert hi - lo > 1.0  # the commands move (adaptive gains, saturation), not a constant
    assert got["commands_max_diff"] <= 1e-3, got
    # and the adaptive gains χ̂ follow eq. 22 alike (a ceiling that skipped them would still
    # be within a few mV here)
    assert got["chi_hat_max_diff"] <= 1e-9, got


def test_cyclictest_histogram_percentiles():
    p = bench_loop._hist_pcts({3: 50, 7: 45, 40: 5}, 100, 41)
    assert (p["p50"], p["p99"], p["max"], p["n"]) == (3.0, 40.0, 41.0, 100)
    # a percentile among the overflows (samples above the last bin) is the maximum
    assert bench_loop._hist_pcts({3: 10}, 100, 9000)["p50"] == 9000.0


@pytest.mark.slow
def test_cli_rejects_bad_axes():
    out = subprocess.run(
        [sys.executable, str(TOOLS / "bench_loop.py"), "--axes", "0,x"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and "--axes must be" in out.stderr and "Traceback" not in out.stderr
