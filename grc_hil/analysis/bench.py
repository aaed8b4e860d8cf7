"""Benchmarks of the core: GRC update cost per axis and each emulator's real-time factor.

Figures are measured in one run and printed side by side; nothing here is asserted.
"""

from __future__ import annotations

import time

import numpy as np

from grc_hil.config.profile import load_profile, shipped_profiles
from grc_hil.control import make_controller


def grc_update_cost(profile, n: int = 20000) -> dict:
    """Cost of one GRC update (µs) on realistic inputs, p50/p99 over n calls, and the
    cost of an empty Python call in the same run as the floor."""
    spec = profile.control
    ctrl = make_controller("grc", spec)
    rng = np.random.default_rng(0)
    xs = [list(v) for v in rng.normal(0, 1, (256, spec.n))]
    refs = [tuple(v) for v in rng.normal(0, 1, (256, 3))]
    clock = time.perf_counter_ns
    samples = np.empty(n)
    upd = ctrl.update
    for i in range(n):
        x, r = xs[i & 255], refs[i & 255]
        t0 = clock()
        upd(x, r)
        samples[i] = clock() - t0

    def empty(x, r):
        return None

    floor = np.empty(n)
    for i in range(n):
        x, r = xs[i & 255], refs[i & 255]
        t0 = clock()
        empty(x, r)
        floor[i] = clock() - t0
    return {
        "update_p50_us": float(np.percentile(samples, 50)) / 1e3,
        "update_p99_us": float(np.percentile(samples, 99)) / 1e3,
        "empty_call_p50_us": float(np.percentile(floor, 50)) / 1e3,
    }


def emulator_rate(profile, seconds: float = 2.0) -> dict:
    """Simulated seconds per wall second: of the emulator alone (plant step + measure per
    period, the commands a GRC run sent), and of the whole `sim` (controller, state
    mapping, recording and emulator on the in-process seam) in the same run."""
    from grc_hil.analysis import sim
    from grc_hil.emulation.plants import build_plant

    res = sim.run(profile, duration=seconds, seed=0, bus="inproc")
    names = res.command_names
    cmds = [dict(zip(names, row)) for row in res.u.tolist()]
    plant = build_plant(dict(profile.plant), profile.source, seed=0)
    step, measure, dt = plant.step, plant.measure, res.dt
    t0 = time.perf_counter()
    for c in cmds:
        step(c, dt)
        measure()
    plant_wall = time.perf_counter() - t0
    return {
        "realtime_factor": res.duration_s / res.wall_s,
        "emulator_realtime_factor": res.duration_s / plant_wall,
        "sim_s": res.duration_s,
        "wall_s": res.wall_s,
    }


def core(seconds: float = 2.0, progress=None) -> list[dict]:
    """One row per shipped profile; `progress(1, profile)` after each."""
    rows = []
    for path in shipped_profiles():
        p = load_profile(path)
        row = {"profile": p.name, "kind": p.control.kind, "subsystems": p.control.n}
        row.update(grc_update_cost(p))
        row.update(emulator_rate(p, seconds))
        rows.append(row)
        if progress:
            progress(1, p.name)
    return rows


def core_table(rows: list[dict]) -> str:
    head = (
        "| profile | n | GRC update p50 µs | p99 µs | empty call µs | emulator × real time "
        "| whole sim × real time |\n|---|---|---|---|---|---|---|"
    )
    body = [
        f"| {r['profile']} | {r['subsystems']} | {r['update_p50_us']:.2f} | "
        f"{r['update_p99_us']:.2f} | {r['empty_call_p50_us']:.2f} | "
        f"{r['emulator_realtime_factor']:.0f} | {r['realtime_factor']:.0f} |"
        for r in rows
    ]
    return "\n".join([head, *body])
