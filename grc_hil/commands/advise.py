"""grc-hil advise PROFILE: state scales for GRC from bounded step tests and closed-loop checks (no plant model)."""

from __future__ import annotations

import json
import sys

from grc_hil.commands._args import seed
from grc_hil.config.profile import MAX_RATE_HZ, load_profile

NAME = "advise"
HELP = (
    "measure each layer's input-to-rate gain and delay by bounded step tests (the emulator, "
    "or a device with --bus), choose state scales that space the GRC layers, and check and "
    "refine them in closed loop with margin probes on the same device"
)


def add_arguments(p):
    p.add_argument("profile", help="profile file or shipped profile name")
    p.add_argument("--out", help="write the profile with the chosen scales and limits here")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--bus", help="step-test a real device through its driver (bus spec) instead of the emulator"
    )
    p.add_argument("--rate", type=float, help="advise for this loop rate [Hz] instead of the profile's")
    p.add_argument(
        "--seed", type=seed, default=0, help="sensor-noise seed of the emulated trials (default 0)"
    )
    p.add_argument(
        "--no-refine",
        action="store_true",
        help="skip the closed-loop verification and refinement (the step tests' advice only)",
    )
    p.add_argument(
        "--refine-runs",
        type=int,
        default=None,
        help="budget of the closed-loop check: at most this many runs (default 80)",
    )


def run(args):
    from grc_hil.analysis import advise as adv
    from grc_hil.emulation.probe import EmulatedDevice
    from grc_hil.errors import InputError

    profile = load_profile(args.profile)
    if args.rate is not None and not 0 < args.rate <= MAX_RATE_HZ:
        raise InputError(
            f"--rate must be within (0, {MAX_RATE_HZ:g}] Hz (a profile's rate_hz), got {args.rate:g}"
        )
    if args.refine_runs is not None and args.refine_runs < 1:
        raise InputError(f"--refine-runs must be ≥ 1, got {args.refine_runs}")
    device: adv.BusDevice | EmulatedDevice
    if args.bus:
        device = adv.BusDevice(profile, args.bus)
    else:
        if not profile.plant:
            raise InputError(
                f"{profile.source}: no plant section to emulate; give --bus SPEC for a real device"
            )
        device = EmulatedDevice(profile, seed=args.seed)
    try:
        result = adv.advise(
            profile, device, rate_hz=args.rate, refine=not args.no_refine, refine_runs=args.refine_runs
        )
    finally:
        close = getattr(device, "close", None)
        if close:
            close()
    command = (
        "grc-hil advise " + " ".join(a for a in sys.argv[2:] if a != "--json")
        if sys.argv[1:2] == ["advise"]
        else f"grc-hil advise {args.profile}"
    )
    if args.out and result.rate_ok:
        adv.write_profile(profile, result, args.out, command)
    if args.json:
        print(json.dumps(result.as_json(), default=float))
    else:
        print(adv.comment_block(result, command).replace("# ", "", 1), end="")
        for k, v in result.scales.items():
            print(f"  {k}: scale {v:g} ({result.units[k]}; profile {result.old_scales[k]:g})")
        if args.out and result.rate_ok:
            print(f"wrote {args.out}", file=sys.stderr)
    if not result.rate_ok:
        print(f"{profile.source}: advise refused: {result.reason}", file=sys.stderr)
        return 2
    return 0
