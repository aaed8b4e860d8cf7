#!/usr/bin/env python3
"""Soak run: `grc-hil run` with one axis per profile, each against its own `grc-hil emulate`
process over ecat-udp on 127.0.0.1, logging to MCAP, for a few minutes. It shows what the
machine sustains: cycle times, missed deadlines, faults and their reasons, log losses.

    python tools/soak.py                                  # 2 axes at 1 kHz for 180 s
    python tools/soak.py --duration 60 --max-age-ms 20    # a rig without RT guarantees
    python tools/soak.py --fifo 50                        # daemon SCHED_FIFO 50, emulators 40

Every process stops by itself (`--duration`); nothing binds outside 127.0.0.1.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import socket
import subprocess
import sys
import tempfile

import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = [sys.executable, "-m", "grc_hil.cli"]
FAULT_LINE = re.compile(r"axis (\S+): \S+ -> FAULT: (.*)")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def profile_copy(name: str, rate: float, max_age_ms: float | None, out: str) -> str:
    """The profile at the soak's rate. Scales chosen for the profile's own rate need not hold
    at another one (the PMSM's current layers are at their sampling limit), so a profile run
    at another rate gets the scales `grc-hil advise` chooses at that rate (step tests on the
    emulator), where it can choose any."""
    from grc_hil.analysis import advise
    from grc_hil.config.profile import load_profile, read_yaml, resolve

    _, raw = read_yaml(resolve(name))
    own = float(raw["rate_hz"])
    raw["rate_hz"] = rate
    if max_age_ms is not None:
        for s in raw["signals"].values():
            s["max_age_ms"] = max_age_ms
    path = os.path.join(out, f"{name}.yaml")
    with open(path, "w") as f:
        yaml.safe_dump(raw, f)
    if rate != own:
        p = load_profile(path)
        a = advise.advise(p)
        if a.rate_ok:
            with open(path, "w") as f:
                yaml.safe_dump(advise.advised_profile(p, a), f)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--profiles",
        default="hda_wheel_motor,pmsm_rotary_eda",
        help="comma-separated shipped profiles, one axis each",
    )
    ap.add_argument("--duration", type=float, default=180.0)
    ap.add_argument("--rate", type=float, default=1000.0, help="loop rate, Hz")
    ap.add_argument(
        "--max-age-ms",
        type=float,
        default=None,
        help="override every sensor's max age (default: the profiles')",
    )
    ap.add_argument("--timeout-ms", type=float, default=2.0, help="ecat-udp reply timeout")
    ap.add_argument(
        "--fifo", type=int, default=None, help="daemon SCHED_FIFO priority (emulators 10 lower, through chrt)"
    )
    ap.add_argument("--out", default=None, help="keep config, profiles and MCAP here")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)

    out = args.out or tempfile.mkdtemp(prefix="grc-soak-")
    os.makedirs(out, exist_ok=True)
    names = [p.strip() for p in args.profiles.split(",") if p.strip()]
    emus, axes = [], []
    chrt = ["chrt", "-f", str(max(1, args.fifo - 10))] if args.fifo else []
    try:
        for name in names:
            prof = profile_copy(name, args.rate, args.max_age_ms, out)
            port = free_udp_port()
            bus = f"ecat-udp:host=127.0.0.1,port={port}"
            emu = subprocess.Popen(
                chrt + CLI + ["emulate", prof, "--bus", bus, "--duration", str(args.duration + 30)],
                cwd=ROOT,
                stdout=subprocess.PIPE,
                text=True,
            )
            emus.append(emu)
            if not emu.stdout.readline().startswith("emulating"):
                print(f"soak: the emulator of {name} did not start", file=sys.stderr)
                return 1
            axes.append({"name": name, "profile": prof, "bus": f"{bus},timeout_ms={args.timeout_ms:g}"})
        cfg = {"node": "soak", "loop": {"rate_hz": args.rate}, "axes": axes}
        if args.fifo:
            cfg["realtime"] = {"policy": "fifo", "priority": args.fifo, "mlockall": True}
        cfg_path = os.path.join(out, "soak.yaml")
        with open(cfg_path, "w") as f:
            yaml.safe_dump(cfg, f)
        mcap = os.path.join(out, "soak.mcap")
        run = subprocess.run(
            CLI + ["run", cfg_path, "--duration", str(args.duration), "--mcap", mcap, "--json"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=args.duration + 120,
        )
    finally:
        for e in emus:
            e.terminate()
            e.wait(timeout=10)
    if run.returncode != 0:
        print(run.stderr, file=sys.stderr)
        print(f"soak: grc-hil run exited with {run.returncode}", file=sys.stderr)
        return 1
    s = json.loads(run.stdout)
    t = s["timing"]
    first_fault = {}
    for line in run.stderr.splitlines():
        m = FAULT_LINE.search(line)
        if m and m.group(1) not in first_fault:
            first_fault[m.group(1)] = m.group(2)
    res = {
        "axes": names,
        "rate_hz": args.rate,
        "duration_s": args.duration,
        "max_age_ms": args.max_age_ms,
        "fifo": args.fifo,
        "cycles": t["cycles"],
        "missed": t["missed"],
        "missed_fraction": t["missed"] / max(1, t["cycles"] + t["missed"]),
        "total_us": {k: t["total"]["since_start"][k] for k in ("p50", "p99", "max")},
        "wake_us": {k: t["wake"]["since_start"][k] for k in ("p50", "p99", "max")},
        "faults": s["faults"],
        "first_fault": first_fault,
        "sink_drops": s["sink_drops"],
        "mcap_mb": os.path.getsize(mcap) / 1e6,
        "out": out,
    }
    if args.json:
        print(json.dumps(res))
        return 0
    print(
        f"{len(names)} axes ({', '.join(names)}) at {args.rate:g} Hz for {args.duration:g} s "
        f"over ecat-udp{f', SCHED_FIFO {args.fifo}' if args.fifo else ''}"
    )
    print(f"cycles {res['cycles']}, missed deadlines {res['missed']} ({100 * res['missed_fraction']:.1f} %)")
    tt, w = res["total_us"], res["wake_us"]
    print(
        f"cycle time p50 {tt['p50']:.0f} µs, p99 {tt['p99']:.0f} µs, max {tt['max'] / 1e3:.1f} ms; "
        f"wake-up p99 {w['p99']:.0f} µs, max {w['max'] / 1e3:.1f} ms"
    )
    for n in names:
        print(
            f"axis {n}: {s['faults'][n]} fault(s)"
            + (f"; first: {first_fault[n]}" if n in first_fault else "")
        )
    print(f"sink drops {res['sink_drops']}, MCAP {res['mcap_mb']:.0f} MB in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
