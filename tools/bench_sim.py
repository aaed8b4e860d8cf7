#!/usr/bin/env python3
"""`grc-hil sim` speed, this tree against baseline revisions, measured in one run.

For each bus (`inproc`, python-can's `virtual`) the same simulation (GRC, seed 0,
`--duration` s, one profile file for all trees: `--profile`, by default the first baseline's
own `profiles/pmsm_linear_eda.yaml`, so every tree simulates the same plant at the same rate)
runs in a fresh process of this tree and of each baseline (`git archive REV`), alternating,
`--rounds` times, each process timing `--repeat` runs and keeping the fastest (the machine
only adds time to a run). The default baselines are `a5fc107` (the code before `sim` ran through the
daemon's loop, in its flat package layout) and `7d1de26` (the last revision whose `sim` had its
own cycle, after the package was layered); `--baseline` (repeatable) replaces them. Reported:
the real-time factor (simulated time over the loop's wall time, `SimResult.wall_s`),
cycles per second (the same figure whatever the profile's rate), the best CPU time per cycle
and each ratio this/that tree. Then the quick start's first command,
`grc-hil sim pmsm_linear_eda --plot FILE`, is timed end to end (interpreter start and imports
included) in every tree. Prints medians; the machine is shared, so only figures of one run are
compared.

`--pin CPU` runs every simulation on that one CPU (less migration noise; pause other work
for a quiet figure). `--instructions` also counts the instructions one cycle executes, with
valgrind's callgrind around `sim.run` only (the difference of a 1.5 s and a 0.5 s run, over
the 1000 cycles between; needs valgrind and a C compiler for callgrind's client requests):
a deterministic measure of the work per cycle, whatever else the machine runs.

    python tools/bench_sim.py [--baseline REV ...] [--rounds 5] [--repeat 3] [--duration 5] [--pin CPU]
                              [--instructions] [--bus inproc|virtual] [--json]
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
#: the code before `sim` ran through the daemon's loop (flat layout), and the last revision
#: whose `sim` had its own cycle (layered)
BASELINES = ("a5fc107", "7d1de26")
PROFILE = "pmsm_linear_eda"
BUSES = ("inproc", "virtual")

_ONE = """
import json, os, sys, time
try:
    from grc_hil.analysis import sim
    from grc_hil.config.profile import load_profile
except ImportError:  # a baseline in the flat package layout
    from grc_hil import sim
    from grc_hil.profile import load_profile
if {pin!r} is not None:
    os.sched_setaffinity(0, {{{pin!r}}})
p = load_profile({profile!r})  # one file for every tree
sim.run(p, duration=0.2, bus={bus!r})  # warm: first-use costs are not the loop's
best, cpu = None, float("inf")
for _ in range({repeat!r}):  # the least disturbed of `repeat` runs: the machine only adds time
    c0 = time.process_time()
    r = sim.run(p, duration={duration!r}, seed=0, bus={bus!r})
    cpu = min(cpu, (time.process_time() - c0) / r.cycles)
    if best is None or r.wall_s < best.wall_s:
        best = r
r, cpu_best = best, cpu
print(json.dumps({{"rtf": r.duration_s / r.wall_s, "cps": r.cycles / r.wall_s, "cpu": cpu_best, "rms": r.metrics()["rms_error"]}}))
"""

#: callgrind's client requests, for the instruction count of `sim.run` alone
_SHIM = r"""
#include <valgrind/callgrind.h>
void grc_start(void) { CALLGRIND_ZERO_STATS; CALLGRIND_START_INSTRUMENTATION; }
void grc_stop(void) { CALLGRIND_STOP_INSTRUMENTATION; CALLGRIND_DUMP_STATS; }
"""

_COUNTED = """
import ctypes, sys
try:
    from grc_hil.analysis import sim
    from grc_hil.config.profile import load_profile
except ImportError:
    from grc_hil import sim
    from grc_hil.profile import load_profile
cg = ctypes.CDLL({shim!r})
p = load_profile({profile!r})
sim.run(p, duration=0.2, bus={bus!r})
cg.grc_start()
r = sim.run(p, duration={duration!r}, seed=0, bus={bus!r})
cg.grc_stop()
print(r.cycles)
"""


def build_shim(into: str) -> str:
    """The client-request library callgrind's counts need (valgrind's headers, a C compiler)."""
    src, lib = os.path.join(into, "shim.c"), os.path.join(into, "shim.so")
    with open(src, "w") as f:
        f.write(_SHIM)
    cc = os.environ.get("CC", "cc")
    try:
        subprocess.run([cc, "-shared", "-fPIC", "-O2", "-o", lib, src], check=True, capture_output=True)
    except (OSError, subprocess.CalledProcessError) as exc:
        raise SystemExit(
            f"bench_sim: --instructions needs a C compiler and valgrind's headers ({exc})"
        ) from None
    return lib


def _last_error(stderr: str) -> str:
    """The program's own last line of stderr, not valgrind's summary (its lines start "==PID==")."""
    own = [x for x in stderr.strip().splitlines() if not x.startswith("==")]
    return own[-1] if own else "failed under valgrind"


def instructions(tree: str, profile: str, bus: str, shim: str) -> float:
    """Instructions per cycle of `sim.run`: callgrind's count of a 1.5 s minus a 0.5 s run."""
    counts = []
    for duration in (0.5, 1.5):
        code = _COUNTED.format(shim=shim, profile=profile, bus=bus, duration=duration)
        cmd = ["valgrind", "--tool=callgrind", "--instr-atstart=no", "--callgrind-out-file=/dev/null"]
        try:
            out = subprocess.run(
                [*cmd, sys.executable, "-c", code],
                env={**os.environ, "PYTHONPATH": tree},
                cwd=tree,
                capture_output=True,
                text=True,
            )
        except OSError as exc:
            raise SystemExit(f"bench_sim: --instructions needs valgrind ({exc})") from None
        if out.returncode != 0:
            raise SystemExit(f"bench_sim: {tree}: {_last_error(out.stderr)}")
        line = next((x for x in out.stderr.splitlines() if "Collected :" in x), None)
        if line is None:
            raise SystemExit("bench_sim: callgrind reported no count")
        counts.append((int(line.split(":")[-1].replace(",", "")), int(out.stdout.split()[-1])))
    (i0, n0), (i1, n1) = counts
    return (i1 - i0) / (n1 - n0)


def export(rev: str, into: str) -> str:
    """The tree of `rev` (its grc_hil package and profiles) in a temporary folder."""
    arch = subprocess.run(["git", "-C", ROOT, "archive", rev], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", into], input=arch, check=True)
    return into


def one(tree: str, profile: str, bus: str, duration: float, pin: int | None = None, repeat: int = 1) -> dict:
    env = {**os.environ, "PYTHONPATH": tree}
    code = _ONE.format(profile=profile, bus=bus, duration=duration, pin=pin, repeat=repeat)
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
        help=f"git revision to compare with (repeatable; default {' and '.join(BASELINES)})",
    )
    ap.add_argument("--pin", type=int, metavar="CPU", help="run every simulation on this CPU")
    ap.add_argument(
        "--instructions", action="store_true", help="also count instructions per cycle (valgrind)"
    )
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument(
        "--repeat", type=int, default=3, help="timed runs per process; the fastest counts (default 3)"
    )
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
    revs = a.baseline or list(BASELINES)
    if a.rounds < 1 or a.repeat < 1:
        ap.error(f"--rounds and --repeat must be >= 1 (got {a.rounds}, {a.repeat})")
    if a.pin is not None and a.pin not in os.sched_getaffinity(0):
        ap.error(f"--pin {a.pin}: no such CPU available (have {sorted(os.sched_getaffinity(0))})")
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
        ipc: dict = {t: {} for t in trees}
        if a.instructions:
            shim = build_shim(tmp)
            for bus in buses:
                for t, tree in trees.items():
                    ipc[t][bus] = instructions(tree, profile, bus, shim)
        for _ in range(a.rounds):
            for bus in buses:
                for t, tree in trees.items():
                    r = one(tree, profile, bus, a.duration, a.pin, a.repeat)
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
        "repeat": a.repeat,
        "pinned_cpu": a.pin,
    }
    for bus in buses:
        this = med(rtf["this"][bus])
        res[bus] = {
            "realtime_factor": this,
            "cycles_per_s": med(cps["this"][bus]),
            "cpu_us_per_cycle_best": 1e6 * min(cpu["this"][bus]),
            "rms_error": rms["this"][bus],
            "instructions_per_cycle": ipc["this"].get(bus),
            "baselines": {
                rev: {
                    "realtime_factor": med(rtf[rev][bus]),
                    "cycles_per_s": med(cps[rev][bus]),
                    "cpu_us_per_cycle_best": 1e6 * min(cpu[rev][bus]),
                    "ratio": this / med(rtf[rev][bus]),
                    "rms_error": rms[rev][bus],
                    "instructions_per_cycle": ipc[rev].get(bus),
                    "instructions_ratio": (ipc["this"][bus] / ipc[rev][bus] if bus in ipc[rev] else None),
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
    pinned = f", pinned to CPU {a.pin}" if a.pin is not None else ""
    print(
        f"{res['profile']}, {a.duration:g} s simulated, median of {a.rounds} rounds "
        f"(each the fastest of {a.repeat} runs in one process){pinned}"
    )
    head = f"{'bus':<10}{'tree':<12}{'× real time':>13}{'cycles/s':>10}{'CPU µs/cycle':>14}{'this/tree':>11}"
    if a.instructions:
        head += f"{'instr/cycle':>13}{'this/tree':>11}"
    print(head)

    def instr(b: dict, ratio: float | None) -> str:
        if not a.instructions:
            return ""
        return f"{b['instructions_per_cycle']:>13.0f}" + (f"{ratio:>11.2f}" if ratio else "")

    for bus in buses:
        r = res[bus]
        print(
            f"{bus:<10}{'this':<12}{r['realtime_factor']:>13.1f}{r['cycles_per_s']:>10.0f}"
            f"{r['cpu_us_per_cycle_best']:>14.1f}{'':>11}" + instr(r, None)
        )
        for rev, b in r["baselines"].items():
            print(
                f"{'':<10}{rev:<12}{b['realtime_factor']:>13.1f}{b['cycles_per_s']:>10.0f}"
                f"{b['cpu_us_per_cycle_best']:>14.1f}{b['ratio']:>11.2f}" + instr(b, b["instructions_ratio"])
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
