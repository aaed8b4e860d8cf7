"""grc-hil sim PROFILE: the controller against the emulator in lockstep simulated time."""

from __future__ import annotations

import json

from grc_hil.config.profile import load_profile
from grc_hil.control import CONTROLLER_NAMES
from grc_hil.errors import InputError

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
    p.add_argument("--seed", type=int, default=0, help="noise and disturbance seed")
    p.add_argument(
        "--bus",
        default=None,
        help="bus between controller and emulator: inproc, virtual (python-can "
        "virtual CAN, default when available), ecat-udp, or a full bus spec",
    )
    p.add_argument(
        "--plot", metavar="FILE", help="write a PNG of reference vs measured, error and commands with limits"
    )
    p.add_argument("--mcap", metavar="FILE", help="log the run to an MCAP file")
    p.add_argument(
        "--joystick", metavar="FILE", help="drive the velocity reference from a recorded joystick session"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")


def human(s: dict, res) -> str:
    lines = [
        f"{s['profile']} with {s['controller']}: {s['duration_s']:g} s simulated "
        f"({s['cycles']} cycles) in {s['wall_s']:.2f} s wall, "
        f"{s['realtime_factor']:.0f}× real time",
        f"  {s['error_state']} error: RMS {s['rms_error']:.4g} {s['error_unit']}, "
        f"max {s['max_error']:.4g} {s['error_unit']}, last third RMS "
        f"{s['steady_state_error']:.4g} {s['error_unit']}",
        f"  saturated {100 * s['saturated_fraction']:.1f} % of cycles; commands "
        + ", ".join(f"{n} in [{lo:g}, {hi:g}]" for n, (lo, hi) in zip(res.command_names, res.command_limits)),
    ]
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

    if args.duration is not None and not args.duration > 0:
        raise InputError(f"--duration must be > 0, got {args.duration:g}")
    if args.plot:
        check_plot_path(args.plot)
    profile = load_profile(args.profile)
    reference = None
    if args.joystick:
        from grc_hil.inputs import session_reference  # recorded joystick → velocity reference

        reference = session_reference(args.joystick, profile)
    sinks = []
    logger = None
    if args.mcap:
        from grc_hil.telemetry.mcap import McapLogger
        from grc_hil.telemetry.records import SimRecorder

        log = McapLogger(
            args.mcap,
            node="sim",
            profile_text=profile.text,
            profile_name=profile.name + ".yaml",
            metadata={"controller": args.controller, "seed": str(args.seed)},
        )
        logger = SimRecorder([log], profile)
        sinks.append(logger)
    try:
        res = sim.run(
            profile,
            controller=args.controller,
            duration=args.duration,
            seed=args.seed,
            bus=args.bus or sim.DEFAULT_BUS,
            reference=reference,
            progress=not args.json,
            sinks=sinks,
        )
    finally:
        if logger is not None:
            logger.close()
    s = res.summary()
    if args.plot:
        from grc_hil.analysis.plots import plot_sim

        plot_sim(res, args.plot)
    if args.json:
        print(json.dumps(s))
    else:
        print(human(s, res))
        if args.plot:
            print(f"  plot: {args.plot}")
    return 0
