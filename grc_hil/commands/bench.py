"""grc-hil bench: core (GRC update, emulator speed) and loop benchmarks, as ratios measured
in one run. Nothing is asserted: these machines are shared and noisy."""

from __future__ import annotations

import json
import os
import runpy

from grc_hil.data import data_dir
from grc_hil.errors import InputError

NAME = "bench"
HELP = (
    "measure GRC update cost, emulator speed, the loop's cost against raw I/O and a "
    "hand-written ceiling, its scaling with axes and rate, and wake-up latency"
)

_TOOLS = data_dir("tools")


def add_arguments(p):
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quick", action="store_true", help="shorter runs")
    p.add_argument("--only", choices=["core", "loop"], help="run one part")
    p.add_argument(
        "--progress",
        action="store_true",
        help="progress with an ETA on stderr even when it is not a terminal (always shown on one)",
    )


def run(args):
    from grc_hil.analysis.bench import core, core_table
    from grc_hil.analysis.progress import Progress
    from grc_hil.config.profile import shipped_profiles

    out: dict = {}
    path = os.path.join(_TOOLS, "bench_loop.py")
    mod = None
    if args.only in (None, "loop"):
        if not os.path.exists(path):
            raise InputError(
                "the loop benchmark is tools/bench_loop.py of a checkout; "
                "run `grc-hil bench` from one (pip install -e .)"
            )
        mod = runpy.run_path(path)
    steps = (len(shipped_profiles()) if args.only in (None, "core") else 0) + (
        len(mod["AXES"]) + 2 if mod else 0
    )
    prog = Progress.for_command(steps, "bench", force=args.progress, unit="steps")
    prog.show("starting", force=True)
    try:
        if args.only in (None, "core"):
            out["core"] = core(seconds=1.0 if args.quick else 2.0, progress=prog.advance)
        if mod is not None:
            res = mod["run_bench"](
                seconds=1.0 if args.quick else 2.0,
                scale_seconds=0.25 if args.quick else 0.5,
                progress=prog.advance,
            )
            out.update(res)
            out["loop_table"] = mod["table"](res)
            out["loop_telemetry"], out["loop_telemetry_table"] = loop_telemetry(args.quick)
            prog.advance()
    finally:
        prog.close()
    if args.json:
        out.pop("loop_table", None)
        out.pop("loop_telemetry_table", None)
        print(json.dumps(out, default=float))
    else:
        if "core" in out:
            print(core_table(out["core"]))
        if "loop_table" in out:
            print()
            print(out["loop_table"])
        if "loop_telemetry_table" in out:
            print()
            print(out["loop_telemetry_table"])
    return 0


def loop_telemetry(quick: bool = False) -> tuple[dict, str]:
    """8 axes at 1 kHz with the daemon's full telemetry (gated MCAP + Zenoh) against the same
    loop without it, interleaved (tools/bench_telemetry.py); returns (figures, table)."""
    path = os.path.join(_TOOLS, "bench_telemetry.py")
    if not os.path.exists(path):
        raise InputError("the telemetry benchmark is tools/bench_telemetry.py of a checkout")
    mod = runpy.run_path(path)
    res = mod["loop_telemetry"](
        axes=8, rate=1000.0, seconds=1.0 if quick else 3.0, rounds=2 if quick else 6, modes=("gated",)
    )
    return res, mod["table"](res)
