"""grc-hil sim PROFILE: the controller against the emulator in lockstep simulated time."""

from __future__ import annotations

import json
import math
import sys

from grc_hil.commands._args import seed
from grc_hil.config.profile import load_profile
from grc_hil.control import CONTROLLER_NAMES
from grc_hil.errors import InputError
from grc_hil.files import check_output

MAX_SIM_S = 1e5  # simulated seconds
MAX_SIM_CYCLES = 2e7  # a few minutes of wall time in lockstep

NAME = "sim"
HELP = "run a controller against the plant emulator in simulated time (no hardware)"


def add_arguments(p):
    p.add_argument("profile", help="profile file or shipped profile name")
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="simulated seconds (default: the reference's length + 1 s)",
    )
    p.add_argument("--controller", default="grc", choices=CONTROLLER_NAMES)
    p.add_argument("--seed", type=seed, default=0, help="noise and disturbance seed")
    p.add_argument(
        "--bus",
        default=None,
        help="bus between controller and emulator: inproc (the in-process seam, the "
        "default), virtual (python-can virtual CAN frames, the default with --can-log), "
        "ecat-udp, or a full bus spec",
    )
    p.add_argument(
        "--plot", metavar="FILE", help="write a PNG of reference vs measured, error and commands with limits"
    )
    p.add_argument("--mcap", metavar="FILE", help="log the run to an MCAP file")
    p.add_argument(
        "--can-log",
        metavar="FILE",
        help="write every CAN frame to a trace; the suffix picks the format: "
        ".blf .asc .log (candump) .csv .trc .mf4",
    )
    p.add_argument(
        "--allow-real-bus",
        action="store_true",
        help="let --bus name a real CAN interface (the emulator's frames then go out on it)",
    )
    p.add_argument(
        "--joystick", metavar="FILE", help="drive the velocity reference from a recorded joystick session"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _fmt(v, spec: str) -> str:
    """A figure, or "n/a" where the run has none (no RUNNING cycle: the summary holds None)."""
    return "n/a" if v is None or not math.isfinite(v) else format(v, spec)


def human(s: dict, res) -> str:
    unit = s["error_unit"]
    sat = s["saturated_fraction"]
    lines = [
        f"{s['profile']} with {s['controller']}: {s['duration_s']:g} s simulated "
        f"({s['cycles']} cycles) in {s['wall_s']:.2f} s wall, "
        f"{s['realtime_factor']:.0f}× real time",
        f"  {s['error_state']} error: RMS {_fmt(s['rms_error'], '.4g')} {unit}, "
        f"max {_fmt(s['max_error'], '.4g')} {unit}, last third RMS "
        f"{_fmt(s['steady_state_error'], '.4g')} {unit}",
        f"  saturated {_fmt(None if sat is None else 100 * sat, '.1f')} % of cycles; commands "
        + ", ".join(f"{n} in [{lo:g}, {hi:g}]" for n, (lo, hi) in zip(res.command_names, res.command_limits)),
    ]
    if res.final_state != "RUNNING":
        why = "; ".join(str(f.get("text", f)) if isinstance(f, dict) else str(f) for f in res.faults)
        lines.append(f"  the axis ended in {res.final_state}" + (f": {why}" if why else ""))
    if res.bus_health:
        h = res.bus_health
        lines.append(
            f"  bus: {h.get('frames_out', 0)} out, {h.get('frames_in', 0)} in, "
            f"{h.get('decode_errors', 0)} decode errors, {h.get('lost_cycles', 0)} lost"
        )
    return "\n".join(lines)


def check_plot_path(path: str) -> None:
    """Refuse a plot file that cannot be written before the run, not after it."""
    import os

    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise InputError(f"--plot {path}: no such directory {folder}")
    if not os.access(folder, os.W_OK):
        raise InputError(f"--plot {path}: directory {folder} is not writable")
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".png", ".svg", ".pdf"):
        raise InputError(f"--plot {path}: expected a .png, .svg or .pdf file name")


def run(args):
    from grc_hil.analysis import sim

    if args.duration is not None and not 0 < args.duration <= MAX_SIM_S:
        raise InputError(f"--duration must be within (0, {MAX_SIM_S:g}] s, got {args.duration:g}")
    if args.plot:
        check_output(args.plot, "--plot")
        check_plot_path(args.plot)
        from grc_hil.analysis.mpl import require

        require("--plot")
    if args.mcap:
        check_output(args.mcap, "--mcap")
    if args.can_log:
        check_output(args.can_log, "--can-log")
    profile = load_profile(args.profile)
    # a profile may name the bus its device description needs; a CAN trace needs CAN frames
    bus = (
        args.bus
        or (profile.bus if isinstance(profile.bus, str) else None)
        or ("virtual" if args.can_log else sim.DEFAULT_BUS)
    )
    if not args.allow_real_bus:
        from grc_hil.bus.spec import real_bus_reason

        why = real_bus_reason(bus, source="--bus")
        if why:
            raise InputError(
                f"--bus {bus}: {why}; the emulated drive would send its frames there "
                "(give --allow-real-bus if that is what you want)"
            )
    plotter = None
    if args.plot:  # matplotlib's import runs in a child while this process simulates
        from grc_hil.analysis.plotworker import PlotWorker

        plotter = PlotWorker()
    try:
        return _run(args, bus, profile, plotter)
    finally:
        if plotter is not None:
            plotter.close()


def _run(args, bus, profile, plotter):
    from grc_hil.analysis import sim

    duration = args.duration if args.duration is not None else profile.reference.duration + 1.0
    cycles = duration * profile.control.rate_hz
    if cycles > MAX_SIM_CYCLES:
        raise InputError(
            f"{profile.source}: {duration:g} s at {profile.control.rate_hz:g} Hz is {cycles:.3g} cycles, "
            f"more than sim runs ({MAX_SIM_CYCLES:.0e}); pass a shorter --duration"
        )
    reference = None
    if args.joystick:
        from grc_hil.inputs import session_reference  # recorded joystick → velocity reference

        reference = session_reference(args.joystick, profile)
    sinks = []
    logger = None
    if args.mcap:
        import os

        parent = os.path.dirname(os.path.abspath(args.mcap))
        if not os.path.isdir(parent):
            raise InputError(f"--mcap {args.mcap}: directory {parent} does not exist")
        from grc_hil.telemetry.mcap import McapLogger
        from grc_hil.telemetry.records import open_telemetry
        from grc_hil.telemetry.runmeta import run_metadata

        # the daemon's pipeline, drained in every simulated cycle: the same channels as
        # `grc-hil run` (state, command, loop, events) on simulated time, nothing lost
        log = McapLogger(
            args.mcap,
            node="sim",
            profile_text=profile.text,
            profile_name=profile.name + ".yaml",
            metadata=run_metadata("sim", [(profile.name, profile, args.controller, bus)], seed=args.seed),
            strict=True,  # no log, no point in running
            start=False,
            fsync="none",  # a sim is rerun, not recovered: closing fsyncs once
        )
        logger = open_telemetry([log], "sim", mode="inline")
        sinks.append(logger)
    trace = None
    if args.can_log:
        from grc_hil.telemetry.cantrace import CanTrace

        try:
            trace = CanTrace(args.can_log, threaded=False)
        except BaseException:
            if logger is not None:
                logger.close()
            raise
    try:
        res = sim.run(
            profile,
            controller=args.controller,
            duration=args.duration,
            seed=args.seed,
            bus=bus,
            reference=reference,
            progress=not args.json,
            sinks=sinks,
            trace=trace.offer if trace is not None else None,
        )
    finally:
        if logger is not None:
            logger.close()
        if trace is not None:
            trace.close()
    s = res.summary()
    if plotter is not None:
        from grc_hil.units import states_si

        plotter.plot_sim(res, args.plot, profile.control, states_si(profile))
    written = []
    if args.mcap:
        written.append(f"mcap: {', '.join(str(p) for p in log.paths) or args.mcap + ' (not written)'}")
    if trace is not None:
        written.append(f"can-log: {trace.path} ({trace.frames} frames)")
    if args.json:
        print(json.dumps(s))
        for line in written:  # stdout carries exactly one JSON object
            print(f"grc-hil sim: {line}", file=sys.stderr)
    else:
        print(human(s, res))
        if args.plot:
            print(f"  plot: {args.plot}")
        for line in written:
            print(f"  {line}")
    return 0
