"""The loop benchmark helpers produce the figures `grc-hil bench` reports (shape only: speed
is machine-dependent and is never asserted)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

TOOLS = Path(__file__).resolve().parent.parent / "tools"
sys.path.insert(0, str(TOOLS))

import bench_loop  # noqa: E402


@pytest.mark.slow
def test_run_bench_keys_and_frames():
    res = bench_loop.run_bench(axes=(1, 2), rate=500.0, seconds=0.05, rate_seconds=0.02, rounds=2)
    json.dumps(res)
    assert [r["n"] for r in res["axes"]] == [1, 2]
    for r in res["axes"]:
        for k in ("cycle_p50_us", "cycle_p99_us", "raw_io_p50_us", "cost_ratio"):
            assert isinstance(r[k], float) and r[k] > 0 and math.isfinite(r[k]), (k, r)
        assert r["cycle_p99_us"] >= r["cycle_p50_us"]
        assert r["max_rate_hz"] is None or r["max_rate_hz"] in bench_loop.LADDER
        assert r["rate_ladder"] and r["rate_ladder"][0]["rate_hz"] == bench_loop.LADDER[0]
        # the same frames as the real driver moves: sensors in, commands out, per axis
        assert r["frames_in_per_cycle"] >= r["n"] and r["frames_out_per_cycle"] >= r["n"]
        assert r["axis_states"] == ["STOPPING"]
    for k in ("wake_p99_us", "bare_wake_p99_us", "wake_p99_ratio", "wake_p50_us", "bare_wake_max_us"):
        assert isinstance(res[k], float) and res[k] >= 0, k


@pytest.mark.slow
def test_cli_rejects_bad_axes():
    out = subprocess.run(
        [sys.executable, str(TOOLS / "bench_loop.py"), "--axes", "0,x"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and "--axes must be" in out.stderr and "Traceback" not in out.stderr
