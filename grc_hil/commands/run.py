"""grc-hil run CONFIG: the loop daemon (the systemd service's ExecStart)."""

from __future__ import annotations

import json
import logging
import os
import sys
import time

from ..errors import ConfigError, InputError

NAME = "run"
HELP = "run the loop daemon: one or more axes, read → update → write → publish"


def add_arguments(p):
    p.add_argument("config", help="daemon config (YAML), e.g. /etc/grc-hil/grc-hil.yaml")
    p.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    p.add_argument("--mcap", metavar="FILE", help="log to this MCAP file (overrides logging.mcap)")
    p.add_argument("--json", action="store_true", help="print one JSON summary at the end")
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])


def _mcap_path(target: str, node: str) -> str:
    if target.endswith(".mcap"):
        return target
    os.makedirs(target, exist_ok=True)
    return os.path.join(target, f"{node}-{time.strftime('%Y%m%d-%H%M%S')}.mcap")


def build(cfg, mcap_override=None):
    """Loop, sinks and report lines from a DaemonConfig (tests call this too)."""
    from ..bus import open_bus
    from ..loop import Loop, LoopConfig, axis_from_profile
    from ..records import AxisMeta, LoopRecordAdapter
    from ..rt import GCControl, RTConfig
    from ..safety import SafetyConfig
    from ..sdnotify import Notifier

    rt = RTConfig.from_dict(cfg.realtime, cfg.source)
    try:
        lcfg = LoopConfig(**cfg.loop, node=cfg.node)
    except TypeError as exc:
        raise ConfigError(cfg.source, "loop", f"unknown key ({exc})") from None
    buses, ports, metas = [], [], {}
    try:
        for i, a in enumerate(cfg.axes):
            bus = open_bus(a.bus, a.profile.control.kind, "controller",
                           source=f"{cfg.source}: axes[{i}].bus")
            buses.append(bus)
            ports.append(axis_from_profile(a.profile, bus, name=a.name, controller=a.controller,
                                           group=a.group, autostart=a.autostart,
                                           safety=SafetyConfig(**a.safety)))
            metas[a.name] = AxisMeta(a.profile)
    except BaseException:
        for b in buses:
            b.close()
        raise
    sinks = []
    target = mcap_override or (cfg.logging or {}).get("mcap")
    if target:
        from ..mcaplog import McapLogger

        lg = cfg.logging or {}
        rot = lg.get("rotate_mb")
        sinks.append(McapLogger(_mcap_path(target, cfg.node), node=cfg.node,
                                config_text=cfg.text, config_name=os.path.basename(cfg.source),
                                profile_text="\n---\n".join(a.profile.text for a in cfg.axes),
                                rotate_bytes=int(rot * 1e6) if rot else None,
                                rotate_seconds=lg.get("rotate_s"), fsync=lg.get("fsync", "chunk")))
    zen = None
    if cfg.telemetry and cfg.telemetry.get("zenoh") is not None:
        from ..telemetry import ZenohTelemetry

        z = cfg.telemetry["zenoh"]
        zconf = z.get("config") if isinstance(z, dict) and "config" in z else z
        if isinstance(zconf, str) and not os.path.isabs(zconf):
            zconf = os.path.join(os.path.dirname(os.path.abspath(cfg.source)), zconf)
        zen = ZenohTelemetry(cfg.node, zconf).start()
        sinks.append(zen)
    adapter = LoopRecordAdapter(sinks, metas, cfg.node)
    loop = Loop(ports, lcfg, sinks=[adapter] if sinks else [], notifier=Notifier(),
                gc=GCControl(rt.gc), close_buses=True)
    if zen is not None:
        def status():
            return {"node": cfg.node, "axes": {
                a.name: {"profile": a.profile.name, "state": str(loop.axis_state(a.name).value),
                         "fault": (vars(f) if (f := loop.axis_fault(a.name)) else None)}
                for a in cfg.axes}, "summary": loop.summary()}
        zen.set_status_provider(status)
    return loop, rt


def run(args):
    from ..config import load_config
    from ..loop import install_signal_handlers
    from ..rt import apply

    logging.basicConfig(level=getattr(logging, args.log_level.upper()), stream=sys.stderr,
                        format="grc-hil run: %(levelname)s %(message)s")
    if args.duration is not None and not args.duration > 0:
        raise InputError(f"--duration must be > 0, got {args.duration:g}")
    cfg = load_config(args.config)
    loop, rt = build(cfg, args.mcap)
    report = apply(rt)
    for line in report.lines:
        print(f"grc-hil run: realtime: {line}", file=sys.stderr)
    install_signal_handlers(loop)
    code = loop.run(duration_s=args.duration)
    summary = loop.summary()
    if args.json:
        print(json.dumps(summary, default=str))
    else:
        print(loop.status_line())
    return code
