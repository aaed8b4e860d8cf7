"""grc-hil emulate PROFILE --bus SPEC: the plant emulator as its own process on a bus."""

from __future__ import annotations

import gc
import json
import signal
import sys

from grc_hil.commands._args import seed
from grc_hil.config.profile import MAX_RATE_HZ, load_profile
from grc_hil.errors import InputError

NAME = "emulate"
HELP = "serve a profile's plant emulator on a bus in real time (the far side of the daemon)"


def add_arguments(p):
    p.add_argument(
        "profile",
        nargs="+",
        help="profile file or shipped profile name; on ecat-eth several, one slave each in segment order",
    )
    p.add_argument(
        "--bus",
        required=True,
        help="device-side bus spec, e.g. socketcan:channel=vcan0 or ecat-udp:host=127.0.0.1,port=34980",
    )
    p.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument(
        "--rate", type=float, default=None, help="device cycle rate in Hz (default: the profile's loop rate)"
    )
    p.add_argument(
        "--watchdog-ms",
        type=float,
        default=50.0,
        help="no fresh command for this long → safe outputs (default 50)",
    )
    p.add_argument(
        "--slaves",
        type=int,
        default=1,
        help="ecat-eth: this many slaves on the segment, one plant each (default 1)",
    )
    p.add_argument("--quiet", action="store_true", help="no periodic status lines")
    p.add_argument("--json", action="store_true", help="print one JSON summary at the end")


def run(args):
    from grc_hil.bus import open_bus, parse_spec
    from grc_hil.bus.spec import process_local
    from grc_hil.emulation.emulator import Emulator
    from grc_hil.emulation.plants import build_plant
    from grc_hil.runtime import logsetup

    logsetup.setup("grc-hil emulate")
    if args.duration is not None and not args.duration > 0:
        raise InputError(f"--duration must be > 0, got {args.duration:g}")
    if not args.watchdog_ms > 0:
        raise InputError(f"--watchdog-ms must be > 0, got {args.watchdog_ms:g}")
    if args.rate is not None and not 0 < args.rate <= MAX_RATE_HZ:
        raise InputError(f"--rate must be within (0, {MAX_RATE_HZ:g}] Hz, got {args.rate:g}")
    profiles = [load_profile(p) for p in args.profile]
    profile = profiles[0]
    rate = profile.control.rate_hz if args.rate is None else args.rate
    if args.slaves < 1:
        raise InputError(f"--slaves must be >= 1, got {args.slaves}")
    spec = parse_spec(args.bus, "--bus")
    local = process_local(spec)
    if local is not None:
        raise InputError(
            f"--bus {args.bus}: {local} reaches only this process, so no daemon can reach the "
            "emulator; use socketcan:channel=vcan0, ecat-udp:host=127.0.0.1,port=PORT or "
            "ecat-eth:ifname=IFACE (`grc-hil sim` runs a plant in process)"
        )
    if len(profiles) > 1:
        if spec.kind != "ecat-eth":
            raise InputError(f"{len(profiles)} profiles: only an ecat-eth segment has several slaves")
        if args.slaves != 1:
            raise InputError(
                f"--slaves {args.slaves} with {len(profiles)} profiles: each profile is one slave"
            )
    plant = build_plant(dict(profile.plant), profile.source, seed=args.seed)
    if spec.kind == "ecat-eth":
        from grc_hil.bus.esc.segment import open_device_segment
        from grc_hil.emulation.group import EmulatorGroup

        # one slave per profile, or --slaves copies of the one profile, all paced at one rate
        slaves = profiles if len(profiles) > 1 else profiles * args.slaves
        devices = open_device_segment(spec, [p.control.kind for p in slaves], "--bus")
        plants = [plant] + [
            build_plant(dict(p.plant), p.source, seed=args.seed + k) for k, p in enumerate(slaves) if k
        ]
        members = [
            Emulator(pl, d, p.control.safe_command, 1.0 / rate, watchdog_s=args.watchdog_ms / 1000.0)
            for pl, d, p in zip(plants, devices, slaves)
        ]
        emu: Emulator = EmulatorGroup(members)
        device = devices[0]
    elif args.slaves != 1:
        raise InputError(f"--slaves {args.slaves}: only an ecat-eth segment has several slaves")
    else:
        device = open_bus(spec, profile.control.kind, "device", source="--bus")
        emu = Emulator(
            plant, device, profile.control.safe_command, 1.0 / rate, watchdog_s=args.watchdog_ms / 1000.0
        )
        members = [emu]
    stop = {"flag": False}

    def _stop(signum, frame):
        stop["flag"] = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)

    def report(e, elapsed):
        if args.quiet or args.json:
            return
        truth = e.plant.truth()
        shown = ", ".join(f"{k}={truth[k]:.4g}" for k in list(truth)[:4])
        cmds = ", ".join(f"{k}={v:.3g}" for k, v in e.applied.items())
        wd = " WATCHDOG (safe outputs)" if e.stats.in_watchdog else ""
        h = device.health
        print(
            f"[{elapsed:7.1f} s] {profile.name}: {shown} | applied {cmds}{wd} | "
            f"frames in {h.frames_in} out {h.frames_out} errors {h.errors}",
            flush=True,
        )

    # a device paced in real time: what start-up allocated (python-can imports its trace
    # formats, with asammdf about 10⁵ objects) is frozen out of the collector, else each full
    # collection walks it inside a cycle (0.2 s measured on these machines, longer in the
    # vcan rig's guest: replies later than the master's timeout, sensors that freeze)
    gc.collect()
    gc.freeze()
    if not args.quiet:
        # with --json stdout holds the summary alone: the announcement goes to stderr
        print(
            f"emulating {' + '.join(f'{p.name} ({m.plant.model})' for p, m in zip(profiles, members))} at {rate:g} Hz on "
            f"{args.bus}; serves {list(plant.outputs)}, takes {list(plant.inputs)}",
            file=sys.stderr if args.json else sys.stdout,
            flush=True,
        )
    try:
        emu.serve(duration=args.duration, report=report, stop=lambda: stop["flag"])
    finally:
        for m in members:
            m.device.close()
    if args.json:
        print(
            json.dumps(
                {
                    "profile": profile.name,
                    "plants": [m.plant.model for m in members],
                    "cycles": emu.stats.cycles,
                    "watchdog_trips": emu.stats.watchdog_trips,
                    "late_cycles": emu.stats.late_cycles,
                    "health": device.health.as_dict(),
                    "slaves": [m.device.health.as_dict() for m in members],
                    "truth": plant.truth(),
                }
            )
        )
    sys.stdout.flush()
    return 0
