#!/usr/bin/env python3
"""Real-time factor of each plant preset at a 1 kHz control period.

For every preset in grc_hil/plants/presets/ the plant is stepped for `--seconds` of
simulated time with a slowly varying command, calling step(cmd, 1 ms) and measure()
once per period, as `grc-hil sim` does. Prints simulated seconds per wall second (the
real-time factor; >= 50 is the target for the whole sim loop) and µs per period.
The best of `--repeat` runs is reported, since the machine is shared and noisy.

    python tools/bench_plants.py [--seconds 5] [--repeat 3] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import time

from grc_hil.emulation.plants import build_plant, presets


def _command(plant, k: int) -> dict:
    s = math.sin(2 * math.pi * 0.5 * k * 1e-3)
    m = plant.model
    if m == "universal_motor":
        return {"voltage": 30.0 + 20.0 * s}
    if m == "pmsm":
        return {"u_d": 0.0, "u_q": 5.0 * s}
    if m.startswith("pneumatic"):
        return {"valve": 5.0 + 1.0 * s}
    return {"valve": 2.0 * s}


def bench(name: str, seconds: float, repeat: int) -> dict:
    periods = int(round(seconds * 1000))
    best = math.inf
    for _ in range(repeat):
        plant = build_plant({"preset": name}, name, seed=1)
        cmds = [_command(plant, k) for k in range(periods)]
        step, measure = plant.step, plant.measure
        t0 = time.perf_counter()
        for c in cmds:
            step(c, 1e-3)
            measure()
        best = min(best, time.perf_counter() - t0)
    return {
        "preset": name,
        "model": plant.model,
        "step_s": plant.step_s,
        "substeps": int(round(1e-3 / plant.step_s)),
        "us_per_period": best / periods * 1e6,
        "realtime_factor": periods * 1e-3 / best,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=3, help="runs per preset (best is kept)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args()
    rows = [bench(n, a.seconds, a.repeat) for n in presets()]
    if a.json:
        print(json.dumps({"schema": "grc-hil/bench-plants/1", "control_period_s": 1e-3, "results": rows}))
        return 0
    print(f"{'preset':22s} {'model':26s} {'substeps':>8s} {'µs/period':>10s} {'RT factor':>10s}")
    for r in rows:
        print(
            f"{r['preset']:22s} {r['model']:26s} {r['substeps']:8d} {r['us_per_period']:10.2f} "
            f"{r['realtime_factor']:10.0f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
