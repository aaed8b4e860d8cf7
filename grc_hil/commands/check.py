"""grc-hil check PROFILE: validate a profile and explain what it says."""

from __future__ import annotations

import json

from grc_hil.config.profile import load_profile
from grc_hil.control.spec import KINDS

NAME = "check"
HELP = "validate an actuator profile and explain its decomposition, limits and gains"


def add_arguments(p):
    p.add_argument("profile", nargs="+", help="profile file or shipped profile name")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", "-q", action="store_true", help="print only errors")


def explain(profile, plant) -> list[str]:
    spec = profile.control
    kind = KINDS[spec.kind]
    lines = [
        f"{profile.source}: OK",
        f"  {profile.name}: {spec.kind} ({kind.states}), {spec.rate_hz:g} Hz",
        "  states (controller units = scale · (signal − offset)):",
    ]
    for j, s in enumerate(spec.states, 1):
        src = s.signal.sources[0] if s.signal.kind == "direct" else f"{s.signal.kind}{s.signal.sources}"
        want = (
            ("x_d" if j == 1 else "ẋ_d")
            if j <= 2
            else (f"Sat(u{s.desired})" if type(s.desired) is int else f"{s.desired:g}")
        )
        scale = "auto (1 until advised)" if s.auto else f"{s.scale:g}"
        lines.append(f"    x{j} = {s.name} [{s.unit}] ← {src} × {scale}; desired {want}")
    lines.append("  controls (u_v = −½(k + ε·χ̂)·z_{v+1}; limits in the unit shown):")
    for c in spec.controls:
        role = f"real → {c.command} = {c.neutral:g} + u{c.v} (safe {c.safe:g})" if c.command else "virtual"
        lines.append(
            f"    u{c.v} [{c.unit}] in [{c.u_min + c.neutral:g}, {c.u_max + c.neutral:g}], "
            f"k={c.k:g} ε={c.eps:g} "
            f"γ={c.gamma:g} δ={c.delta:g}; {role}"
        )
    auto = [f"x{j}" for j, s in enumerate(spec.states, 1) if s.auto]
    if auto:
        lines.append(
            f"  NOTE: {', '.join(auto)} have no scale (scale: auto): the state units set GRC's layer "
            f"bandwidths; run `grc-hil advise {profile.source} --out FILE` to choose them "
            "(until then they are taken as 1, the signal's own unit, and limits in that unit)"
        )
    err = spec.states[spec.error_state]
    lines.append(
        f"  reference: {profile.reference_section.get('kind')}, "
        f"{getattr(profile.reference, 'duration', 0):g} s; error reported on {err.name} [{err.unit}]"
    )
    if plant is not None:
        lines.append(f"  plant (emulator only): model {plant.model}, outputs {list(plant.outputs)}")
    else:
        lines.append("  plant: none (a profile for real hardware only)")
    return lines


def run(args):
    from grc_hil.errors import ConfigError

    results = []
    for path in args.profile:
        profile = load_profile(path)
        plant = None
        if profile.plant:
            from grc_hil.emulation.plants import build_plant

            plant = build_plant(dict(profile.plant), profile.source, seed=0)
            missing = [s for s in profile.control.signals_used if s not in plant.outputs]
            if missing:
                raise ConfigError(
                    profile.source, "signals", f"plant model {plant.model!r} does not produce {missing}"
                )
            absent = [c for c in profile.control.commands if c not in plant.inputs]
            if absent:
                raise ConfigError(
                    profile.source,
                    "controls",
                    f"plant model {plant.model!r} takes no command {absent}; "
                    f"its inputs are {list(plant.inputs)}",
                )
        from grc_hil.control import make_controller

        for cname, tuning in profile.tuning.items():
            if cname != "tuning_reference":  # baselines validate their own tuning
                make_controller(cname, profile.control, dict(tuning), source=profile.source)
        results.append((profile, plant))
    if args.json:
        print(
            json.dumps(
                {
                    "ok": True,
                    "profiles": [
                        {
                            "source": p.source,
                            "name": p.name,
                            "kind": p.control.kind,
                            "rate_hz": p.control.rate_hz,
                            "states": [s.name for s in p.control.states],
                            "commands": list(p.control.commands),
                            "plant": pl.model if pl else None,
                        }
                        for p, pl in results
                    ],
                }
            )
        )
    elif not args.quiet:
        for p, pl in results:
            print("\n".join(explain(p, pl)))
    return 0
