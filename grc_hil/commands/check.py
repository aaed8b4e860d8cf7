"""grc-hil check PROFILE|CONFIG: validate a profile and explain what it says; for a daemon
config, validate it and compute the worst-case load of each CAN bus."""

from __future__ import annotations

import json

from grc_hil.config.profile import load_profile
from grc_hil.control.spec import KINDS

NAME = "check"
HELP = (
    "validate an actuator profile and explain its decomposition, limits and gains; "
    "for a daemon config, the worst-case load of each CAN bus"
)


def add_arguments(p):
    p.add_argument(
        "profile",
        nargs="+",
        metavar="PROFILE|CONFIG",
        help="profile file or shipped profile name, or a daemon config (a YAML file with axes:)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", "-q", action="store_true", help="print only errors")


#: every reading of the paper that departs from its letter (README "Readings of the paper")
READINGS = (
    "Sat (eq. 19): the printed case conditions are garbled; s1·u + s2 is read as a hard clip to "
    "[u_min, u_max] (s1, s2 kept for analysis).",
    "u0 is saturated like every control, where eq. 19's s10 = 1, s20 = 0 leave it "
    "unsaturated (`literal: true` runs it unsaturated).",
    "x_jd = Sat(u_{j-2}) for j >= 3, where Table 1 writes x3d = u1, x4d = u2 (the saturated "
    "signal is what the layer can be asked to follow).",
    "PDA rows: x3d = Sat(u1), the chain of every other row, where Table 1 writes x3d = ẍ_d "
    "(`literal: true` uses ẍ_d).",
    "z2 = x2 − ẋ_d − Sat(u0): eq. 20's e2 − u0 with x2d = ẋ_d of Table 1.",
    "χ̂ (eq. 22) is integrated exactly over each sample with z held, not by Euler.",
    "State scales are design parameters: the paper gives k, ε, γ, δ without units; here the "
    "units of x_j set the layer bandwidths (chosen by `grc-hil advise`).",
    "Integral layers, not in Table 1: a state x_j (j >= 3) may declare `integral: C`; GRC then "
    "runs the paper's subsystem 1-2 pair outside it (eqs. 20-22): z_I = C·∫(x_j − x_jd) dt, "
    "u_I = −½(k_I + ε_I χ̂_I) z_I, z_j = x_j − x_jd − Sat(u_I), u = −½(k + ε χ̂) z_j − z_I, "
    "with the law `ui<j>` under controls; a proportional layer lets a coupling through as an "
    "offset, the pair drives it to 0 (the PMSM's i_d = 0 against n_p ω L_q i_q). No "
    "integration while Sat clips the layer's u that way (anti-windup); `literal: true` runs "
    "no integral layer.",
)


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
        if s.integral is not None:
            c = s.integral.law
            off = " (not run: literal form)" if spec.literal else ""
            lines.append(
                f"      integral layer {s.integral.key}{off}: z_I = {s.integral.scale:g}·∫(x{j} − x{j}d) dt, "
                f"u_I = −½(k + ε·χ̂_I)·z_I in [{c.u_min:g}, {c.u_max:g}] [{c.unit}], k={c.k:g} ε={c.eps:g} "
                f"γ={c.gamma:g} δ={c.delta:g}; z{j} = x{j} − x{j}d − Sat(u_I), u{j - 1} = … − z_I"
            )
    if spec.closed_by_device is not None:
        j = spec.closed_by_device
        lines.append(
            f"  x{j + 1} and after are closed by the device itself: GRC runs layers 1..{j} and "
            f"writes Sat(u{j - 1}) as the device's set-point ({spec.controls[j - 1].command})"
        )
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
    start = (
        "entered from the measured x1 (an approach when the axis is away from its start)"
        if profile.reference.start == "measured"
        else "run as written from t = 0, wherever the axis is"
    )
    lines.append(
        f"  reference: {profile.reference_section.get('kind')}, "
        f"{getattr(profile.reference, 'duration', 0):g} s; error reported on {err.name} [{err.unit}]; "
        f"start: {profile.reference.start}, {start}"
    )
    lines.append("  readings of the paper that depart from its letter:")
    lines += [f"    - {r}" for r in READINGS if profile.control.literal is False or "literal" not in r]
    if profile.control.literal:
        lines.append(
            "    - this profile runs the literal form: u0 unsaturated; PDA x3d = ẍ_d; no integral layer"
        )
    if plant is not None:
        lines.append(f"  plant (emulator only): model {plant.model}, outputs {list(plant.outputs)}")
    else:
        lines.append("  plant: none (a profile for real hardware only)")
    return lines


def is_daemon_config(path: str) -> bool:
    """A YAML file whose top level is a mapping with `axes` (a `grc-hil run` config)."""
    import os

    if not os.path.isfile(path):
        return False
    from grc_hil.config.profile import read_yaml

    _, raw = read_yaml(path)
    return isinstance(raw, dict) and "axes" in raw


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def bus_lines(cfg, buses) -> list[str]:
    lines = [f"{cfg.source}: config OK, {len(cfg.axes)} axes"]
    if not buses:
        lines.append("  no CAN bus")
    for b in buses:
        lines.append(
            f"  {b.name}: worst-case load {_pct(b.load)} of {b.describe()}, "
            f"{b.frames_per_s:g} frames/s, axes {', '.join(b.axes)}"
        )
        per_axis: dict[str, list] = {}
        for f in b.frames:
            per_axis.setdefault(f.axis, []).append(f)
        for axis, frames in per_axis.items():
            share = sum(f.rate_hz * f.seconds for f in frames)
            msgs = ", ".join(f"{f.name} {f.length} B {f.seconds * 1e6:.0f} µs" for f in frames)
            lines.append(f"    {axis}: {_pct(share)} at {frames[0].rate_hz:g} Hz: {msgs}")
        for n in b.notes:
            lines.append(f"    note: {n}")
    return lines


def check_configs(paths, args):
    """(configs with their bus loads, warnings, the first overload line or None)."""
    from grc_hil.analysis.busload import MAX_LOAD, WARN_LOAD, config_bus_loads
    from grc_hil.config.daemon import config_warnings, load_config
    from grc_hil.runtime.daemon import settings

    out, warnings, over = [], [], None
    for path in paths:
        cfg = load_config(path)
        _, lcfg = settings(cfg)  # the loop and realtime sections, as `run` takes them
        warnings += config_warnings(cfg, lcfg.rate_hz)
        buses = config_bus_loads(cfg)
        for b in buses:
            if b.load > MAX_LOAD and over is None:
                over = (
                    f"{cfg.source}: {b.name}: worst-case bus load {_pct(b.load)} is over 100 % "
                    f"({len(b.frames)} messages of {', '.join(b.axes)} at {b.describe()}); "
                    "use CAN FD (fd=true, data_bitrate=), another bus or a lower loop rate"
                )
            elif b.load > WARN_LOAD:
                warnings.append(
                    f"{cfg.source}: {b.name}: worst-case bus load {_pct(b.load)} is over "
                    f"{100 * WARN_LOAD:.0f} %: little room for retries and error frames"
                )
        out.append((cfg, buses))
    return out, warnings, over


def run(args):
    import sys

    from grc_hil.errors import ConfigError

    configs = [p for p in args.profile if is_daemon_config(p)]
    checked, warnings, over = check_configs(configs, args) if configs else ([], [], None)
    results = []
    for path in args.profile:
        if path in configs:
            continue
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
        doc: dict = {"ok": over is None}
        if checked:
            doc["configs"] = [cfg.source for cfg, _ in checked]
            doc["buses"] = [{"config": cfg.source, **b.as_dict()} for cfg, buses in checked for b in buses]
            doc["warnings"] = warnings
        print(
            json.dumps(
                {
                    **doc,
                    "profiles": [
                        {
                            "source": p.source,
                            "name": p.name,
                            "kind": p.control.kind,
                            "rate_hz": p.control.rate_hz,
                            "states": [s.name for s in p.control.states],
                            "integral_layers": {
                                f"x{j}": {
                                    "control": s.integral.key,
                                    "C": s.integral.scale,
                                    "u_min": s.integral.law.u_min,
                                    "u_max": s.integral.law.u_max,
                                    "run": not p.control.literal,
                                }
                                for j, s in enumerate(p.control.states, 1)
                                if s.integral is not None
                            },
                            "commands": list(p.control.commands),
                            "plant": pl.model if pl else None,
                        }
                        for p, pl in results
                    ],
                }
            )
        )
    elif not args.quiet:
        for cfg, buses in checked:
            print("\n".join(bus_lines(cfg, buses)))
        for p, pl in results:
            print("\n".join(explain(p, pl)))
    for w in warnings:
        print(f"grc-hil check: warning: {w}", file=sys.stderr)
    if over is not None:
        print(f"grc-hil check: error: {over}", file=sys.stderr)
        return 2
    return 0
