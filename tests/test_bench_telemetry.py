"""The telemetry benchmark produces the figures `grc-hil bench` reports under
"loop_telemetry" (shape and completeness only: speed is not asserted) and loses nothing in
either the gated or the shared-memory process mode."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

TOOLS = Path(__file__).resolve().parents[1] / "tools"
sys.path.insert(0, str(TOOLS))

import bench_telemetry  # noqa: E402


@pytest.mark.slow
def test_loop_telemetry_keys_and_nothing_lost(tmp_path):
    r = bench_telemetry.loop_telemetry(
        axes=2, rate=500.0, seconds=0.4, rounds=1, modes=("gated", "process"), out_dir=str(tmp_path)
    )
    assert (r["axes"], r["rate_hz"], r["mode"]) == (2, 500.0, "gated")
    for k in ("publish_p50_us_per_axis", "overrun_fraction_with", "overrun_fraction_without"):
        assert isinstance(r[k], float) and r[k] >= 0.0
    for m in ("gated", "process"):
        x = r["modes"][m]
        # per cycle: a state and a command message per axis and a loop message, plus events
        assert x["mcap_messages"] >= 200 * (2 * 2 + 1)
        assert x["records_dropped"] == 0
        assert x["mcap_messages"] == x["zenoh_published"] == x["zenoh_received"]
    assert r["gated_consumer"]["windows"] >= 200
    assert "gated" in bench_telemetry.table(r)
