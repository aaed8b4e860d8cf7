#!/usr/bin/env python3
"""`grc-hil sim` speed, this tree against a baseline revision, measured in one run.

For each bus (`inproc`, python-can's `virtual`) the same simulation (GRC, seed 0,
`--duration` s, one profile file for both: `--profile`, by default the baseline's own
`profiles/pmsm_linear_eda.yaml`, so both trees simulate the same plant at the same rate)
runs in a fresh process of this tree and of the baseline (`git archive REV`, default the
commit before `sim` ran through the daemon's loop), alternating, `--rounds` times; the real-time factor is the simulated time over the wall time
of `sim.run` (imports excluded), and cycles per second (the same figure whatever the profile's
rate) and the best CPU time per cycle. `--baseline` may be given more than once (e.g. the old separate cycle and the loop
before a change): every tree runs in each round and each ratio is this/that tree. Then the quick start's first command,
`grc-hil sim pmsm_linear_eda --plot FILE`, is timed end to end (interpreter start and
imports included) in both trees. Prints medians and the ratios this/baseline; the machine is
shared, so only figures of one run are compared.

    python tools/bench_sim.py [--baseline REV ...] [--rounds 5] [--duration 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: the last revision whose `sim` had its own cycle
BASELINE = "7d1de26"
PROFILE = "pmsm_linear_eda"
BUSES = ("inproc", "virtual")

_ONE = """
import json, sys, time
from grc_hil.analysis import sim
from grc_hil.config.profile import load_profile
p = load_profile({profile!r})  # one file for both trees
sim.run(p, duration=0.2, bus={bus!r})  # warm: first-use costs are not the loop's
c0 = time.process_time()
r = sim.run(p, duration={duration!r}, seed=0, bus={bus!r})
cpu = (time.process_time() - c0) / r.cycles
print(json.dumps({{"rtf": r.duration_s / r.wall_s, "cps": r.cycles / r.wall_s, "cpu": cpu, "rms": r.metrics()["rms_error"]}}))
"""


def export(rev: str, into: str) -> str:
    """The tree of `rev` (its grc_hil package and profiles) in a temporary folder."""
    arch = subprocess.run(["git", "-C", ROOT, "archive", rev], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", into], input=arch, check=True)
    return into


def one(tree: str, profile: str, bus: str, duration: float) -> dict:
    env = {**os.environ, "PYTHONPATH": tree}
    code = _ONE.format(profile=profile, bus=bus, duration=duration)
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=tree, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"bench_sim: {tree}: {out.stderr.strip().splitlines()[-1]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def quick_start(tree: str, png: str) -> float:
    env = {**os.environ, "PYTHONPATH": tree}
    cmd = [sys.executable, "-m", "grc_hil.cli", "sim", PROFILE, "--plot", png]
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, cwd=tree, check=True, capture_output=True)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--baseline",
        action="append",
        help=f"git revision to compare with (repeatable; default {BASELINE})",
    )
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds per run")
    ap.add_argument(
        "--profile",
        help="profile file all trees simulate (default: the first baseline's profiles/pmsm_linear_eda.yaml)",
    )
    ap.add_argument("--bus", action="append", choices=BUSES, help="only this bus (repeatable)")
    ap.add_argument("--no-quick-start", action="store_true", help="skip the end-to-end command")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    buses = tuple(a.bus or BUSES)
    revs = a.baseline or [BASELINE]
    with tempfile.TemporaryDirectory(prefix="bench-sim-") as tmp:
        trees = {"this": ROOT}
        for i, rev in enumerate(revs):
            base = os.path.join(tmp, f"base{i}")
            os.mkdir(base)
            trees[rev] = export(rev, base)
        first = trees[revs[0]]
        profile = (
            os.path.abspath(a.profile) if a.profile else os.path.join(first, "profiles", PROFILE + ".yaml")
        )
        rtf: dict = {t: {b: [] for b in buses} for t in trees}
        cps: dict = {t: {b: [] for b in buses} for t in trees}
        cpu: dict = {t: {b: [] for b in buses} for t in trees}
        rms: dict = {t: {} for t in trees}
        qs: dict = {t: [] for t in trees}
        png = os.path.join(tmp, "q.png")
        for _ in range(a.rounds):
            for bus in buses:
                for t, tree in trees.items():
                    r = one(tree, profile, bus, a.duration)
                    rtf[t][bus].append(r["rtf"])
                    cps[t][bus].append(r["cps"])
                    cpu[t][bus].append(r["cpu"])
                    rms[t][bus] = r["rms"]
            for t, tree in trees.items():
                if not a.no_quick_start:
                    qs[t].append(quick_start(tree, png))
    med = statistics.median
    res: dict = {
        "baselines": revs,
        "profile": a.profile or f"{revs[0]}:profiles/{PROFILE}.yaml",
        "duration_s": a.duration,
        "rounds": a.rounds,
    }
    for bus in buses:
        this = med(rtf["this"][bus])
        res[bus] = {
            "realtime_factor": this,
            "cycles_per_s": med(cps["this"][bus]),
            "cpu_us_per_cycle_best": 1e6 * min(cpu["this"][bus]),
            "rms_error": rms["this"][bus],
            "baselines": {
                rev: {
                    "realtime_factor": med(rtf[rev][bus]),
                    "cycles_per_s": med(cps[rev][bus]),
                    "cpu_us_per_cycle_best": 1e6 * min(cpu[rev][bus]),
                    "ratio": this / med(rtf[rev][bus]),
                    "rms_error": rms[rev][bus],
                }
                for rev in revs
            },
        }
    if qs["this"]:
        this = med(qs["this"])
        res["quick_start_s"] = {"this": this, **{rev: med(qs[rev]) for rev in revs}}
    if a.json:
        print(json.dumps(res))
        return 0
    print(f"{res['profile']}, {a.duration:g} s simulated, median of {a.rounds} rounds")
    print(f"{'bus':<10}{'tree':<12}{'× real time':>13}{'cycles/s':>10}{'CPU µs/cycle':>14}{'this/tree':>11}")
    for bus in buses:
        r = res[bus]
        print(
            f"{bus:<10}{'this':<12}{r['realtime_factor']:>13.1f}{r['cycles_per_s']:>10.0f}"
            f"{r['cpu_us_per_cycle_best']:>14.1f}"
        )
        for rev, b in r["baselines"].items():
            print(
                f"{'':<10}{rev:<12}{b['realtime_factor']:>13.1f}{b['cycles_per_s']:>10.0f}"
                f"{b['cpu_us_per_cycle_best']:>14.1f}{b['ratio']:>11.2f}"
            )
    q = res.get("quick_start_s")
    if q:
        others = ", ".join(f"{rev} {q[rev]:.2f} s" for rev in revs)
        print(
            f"quick start `grc-hil sim {PROFILE} --plot F` (each tree's own profile): {q['this']:.2f} s ({others})"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
