"""grc-hil run CONFIG: the loop daemon (the systemd service's ExecStart)."""

from __future__ import annotations

import json
import logging
import os
import sys
import time

from grc_hil.errors import ConfigError, InputError, unknown_key
from grc_hil.files import check_output

log = logging.getLogger(__name__)

NAME = "run"
HELP = "run the loop daemon: one or more axes, read → update → write → publish"


def add_arguments(p):
    p.add_argument("config", help="daemon config (YAML), e.g. /etc/grc-hil/grc-hil.yaml")
    p.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    p.add_argument("--mcap", metavar="FILE", help="log to this MCAP file (overrides logging.mcap)")
    p.add_argument(
        "--can-log",
        metavar="FILE",
        help="write every CAN frame of every axis to a trace; the suffix picks the format: "
        ".blf .asc .log (candump) .csv .trc .mf4",
    )
    p.add_argument("--json", action="store_true", help="print one JSON summary at the end")
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])


def _mcap_path(target: str, node: str, strict: bool = False) -> str:
    """The MCAP file of this run: `target` itself, or a new file in the directory `target`.

    `strict` (--mcap on the command line): a directory that does not exist is a one-line
    error before anything runs. From the config, a directory that cannot be made degrades
    logging (the logger's open fails, an event says so), never the loop."""
    if target.endswith(".mcap"):
        if strict:
            return check_output(target, "--mcap")
        return target
    if strict:
        check_output(target, "--mcap (a log directory)", directory=True)
    try:
        os.makedirs(target, exist_ok=True)
    except OSError as exc:
        if strict:
            raise InputError(f"--mcap {target}: cannot make the directory: {exc.strerror}") from None
        log.warning("logging.mcap %s: cannot make the directory: %s", target, exc.strerror)
    return os.path.join(target, f"{node}-{time.strftime('%Y%m%d-%H%M%S')}.mcap")


SWITCH_INTERVAL_S = 0.0005  # default sys.setswitchinterval in `run` (realtime.switch_interval_s)


def _axis_reference(cfg, a, references, log):
    """The reference object of one axis (or None: the profile's trajectory) and its tap."""
    from grc_hil.inputs.axisref import LiveJoystickReference, RemoteAxisReference, RemoteFeed, StateTap
    from grc_hil.inputs.remote import RemoteReference, RemoteReferenceConfig

    tap = StateTap(None)
    if a.reference is not None:
        jc = a.reference
        feed = None
        factory = None
        if jc.source["kind"] == "zenoh":
            rc = RemoteReferenceConfig(
                enabled=True,
                min=-1.0,
                max=1.0,
                deadman_ms=jc.params.deadman_s * 1e3,
                max_msgs_per_s=float(jc.source.get("max_msgs_per_s", 1000.0)),
            )
            remote = RemoteReference(rc)
            references[a.name] = remote
            feed = RemoteFeed(remote)
            factory = lambda keys, feed=feed: feed
        from grc_hil.inputs.reference import build_joystick_reference

        js = build_joystick_reference(
            jc, cfg.source, f"{a.keypath}.reference", feed_factory=factory, base_dir=jc.extra.get("base_dir")
        )
        log.info(
            "axis %s: joystick reference from %s (v_max %g, a_max %g, deadman %g ms)",
            a.name,
            jc.source["kind"],
            jc.params.v_max,
            jc.params.a_max,
            jc.params.deadman_s * 1e3,
        )
        return LiveJoystickReference(js, tap, feed), tap
    if a.remote is not None:
        remote = RemoteReference(a.remote)
        references[a.name] = remote
        es = a.profile.reference_section.get("error_state", "x1")
        log.info(
            "axis %s: remote reference on grc/%s/%s/reference (%s in [%g, %g], deadman %g ms)",
            a.name,
            cfg.node,
            a.name,
            "velocity" if es == "x2" else "position",
            a.remote.min,
            a.remote.max,
            a.remote.deadman_ms,
        )
        return RemoteAxisReference(remote, es, tap), tap
    return None, None


def _status_view(z, cfg) -> str:
    """`telemetry.zenoh.status`: full (default) or dashboard (grc_hil.telemetry.zenoh.dashboard_view)."""
    view = z.get("status", "full") if isinstance(z, dict) else "full"
    if view not in ("full", "dashboard"):
        raise ConfigError(cfg.source, "telemetry.zenoh.status", f"expected full or dashboard, got {view!r}")
    return view


def _zenoh_config(z, cfg):
    from grc_hil.telemetry.zenoh import zenoh_config_text

    if isinstance(z, dict):
        z = {k: v for k, v in z.items() if k != "status"}
    if isinstance(z, dict) and "config" in z:
        z = z["config"]
    if isinstance(z, str):
        return z if os.path.isabs(z) else os.path.join(os.path.dirname(os.path.abspath(cfg.source)), z)
    if isinstance(z, dict) and set(z) <= {"mode", "listen", "connect"}:
        # the short form: loopback-friendly, no scouting, explicit endpoints
        return zenoh_config_text(z.get("mode", "peer"), z.get("listen"), z.get("connect"))
    return z


def _status(cfg, loop, tee, refs):
    states = {a.name: str(loop.axis_state(a.name).value) for a in cfg.axes}
    kinds = sorted(set(states.values()))
    overall = (
        kinds[0]
        if len(kinds) == 1
        else ", ".join(f"{sum(1 for v in states.values() if v == k)} {k}" for k in kinds)
    )
    faults = []
    now = loop.clock.now()
    for a in cfg.axes:
        f = loop.axis_fault(a.name)
        if f is not None:
            # how long ago it latched, on the daemon's clock (a dashboard's clock may differ)
            age = now - f.t if f.t == f.t else None
            faults.append({"axis": a.name, **f.as_dict(), "age_s": age})
    counters = {"sink_drops": loop.sink_drops}
    if tee is not None:
        counters.update(tee.counters)
    return {
        "node": cfg.node,
        "state": overall,
        "profile": {a.name: a.profile.name for a in cfg.axes},
        "faults": faults,
        "counters": counters,
        "axes": {
            a.name: {
                "profile": a.profile.name,
                "state": states[a.name],
                "fault": (vars(f) if (f := loop.axis_fault(a.name)) else None),
                "reference": refs.get(a.name),
            }
            for a in cfg.axes
        },
        "summary": loop.summary(),
    }


def build(cfg, mcap_override=None, can_log=None):
    """Loop and realtime settings from a DaemonConfig (tests call this too).

    Every axis gets its bus, its reference (the profile's trajectory; a joystick from
    `axes[i].reference`; or the remote reference topic when the profile enables it) and the
    sinks: MCAP, Zenoh, Foxglove live view, all fed the loop's records through one `Tee`
    (one ring, one decoder, working in the loop's idle windows). `can_log` (a trace file)
    gets every CAN frame of every axis. `loop.closers` holds what `run` closes after the
    loop (inputs, the trace); `loop.outputs` the MCAP logger and the trace, for the line that
    says where they went."""
    import concurrent.futures
    import dataclasses

    from grc_hil.bus import open_bus
    from grc_hil.runtime.axis import axis_from_profile
    from grc_hil.runtime.loop import Loop, LoopConfig
    from grc_hil.runtime.rt import GCControl, RTConfig
    from grc_hil.runtime.safety import SafetyConfig
    from grc_hil.runtime.sdnotify import Notifier
    from grc_hil.telemetry.records import open_telemetry

    log = logging.getLogger(__name__)
    rt = RTConfig.from_dict(cfg.realtime, cfg.source)
    if rt.switch_interval_s is None:
        rt.switch_interval_s = SWITCH_INTERVAL_S
    known = {f.name for f in dataclasses.fields(LoopConfig)} - {"node"}  # node is the config's own key
    for k in cfg.loop:
        if k not in known:
            raise ConfigError(cfg.source, f"loop.{k}", unknown_key(k, known))
    lcfg = LoopConfig(**cfg.loop, node=cfg.node)
    buses: list = []
    ports: list = []
    closers: list = []
    references: dict = {}
    refobjs: dict = {}
    sinks: list = []
    outputs: list = []
    try:
        trace = None
        if can_log:
            from grc_hil.telemetry.cantrace import CanTrace

            trace = CanTrace(can_log)
            closers.append(trace.close)
            outputs.append(trace)
        for i, a in enumerate(cfg.axes):
            bus = open_bus(a.bus, a.profile.control.kind, "controller", source=f"{cfg.source}: axes[{i}].bus")
            buses.append(bus)
            if trace is not None and not bus.set_trace(trace.offer):
                log.info("axis %s: %s carries no CAN frames; not in the trace", a.name, a.bus)
            ref, tap = _axis_reference(cfg, a, references, log)
            if ref is not None:
                closers.append(ref.close)
                refobjs[a.name] = ref
            port = axis_from_profile(
                a.profile,
                bus,
                name=a.name,
                controller=a.controller,
                group=a.group,
                autostart=a.autostart,
                safety=SafetyConfig(**a.safety),
                reference=ref,
            )
            if tap is not None:
                tap._state, port.state = port.state, tap  # the reference sees the measured x
            ports.append(port)
        for b in buses:  # every bus open: shared segments are configured once, for all axes
            b.start()
        target = mcap_override or (cfg.logging or {}).get("mcap")
        if target:
            from grc_hil.telemetry.mcap import McapLogger
            from grc_hil.telemetry.runmeta import run_metadata

            def on_event(ev):
                # the writer's own trouble (it also goes into every telemetry output)
                log.warning("logging: %s (%s)", ev.get("message"), ev.get("code"))

            lg = cfg.logging or {}
            rot = lg.get("rotate_mb")
            sinks.append(
                McapLogger(
                    _mcap_path(target, cfg.node, strict=mcap_override is not None),
                    node=cfg.node,
                    config_text=cfg.text,
                    config_name=os.path.basename(cfg.source),
                    profile_text="\n---\n".join(a.profile.text for a in cfg.axes),
                    rotate_bytes=int(rot * 1e6) if rot else None,
                    rotate_seconds=lg.get("rotate_s"),
                    fsync=lg.get("fsync", "chunk"),
                    on_event=on_event,
                    strict=mcap_override is not None,
                    start=False,
                    metadata=run_metadata(
                        "run", [(a.name, a.profile, a.controller, a.bus) for a in cfg.axes], config=cfg.source
                    ),
                )
            )
            outputs.append(sinks[-1])
            log.info("MCAP log: %s", sinks[-1].base)
            keep = _retention(lg, target, sinks[-1])
            if keep is not None:
                closers.append(keep.close)
        tel = cfg.telemetry or {}
        zen = None
        if tel.get("zenoh") is not None:
            from grc_hil.telemetry.zenoh import ZenohTelemetry

            zen = ZenohTelemetry(
                cfg.node,
                _zenoh_config(tel["zenoh"], cfg),
                references=references,
                status_view=_status_view(tel["zenoh"], cfg),
            ).start(thread=False)
            sinks.append(zen)
        fg = tel.get("foxglove") or {}
        if fg.get("enabled", False):
            from grc_hil.telemetry.foxglove import FoxgloveLive

            live = FoxgloveLive(
                cfg.node,
                host=fg.get("host", "127.0.0.1"),
                port=fg.get("port", 8765),
                axes=[a.name for a in cfg.axes],
                start=False,
            )
            log.info("foxglove live view on ws://%s:%d", fg.get("host", "127.0.0.1"), live.port)
            sinks.append(live)
    except BaseException:
        for s in sinks:
            try:
                s.close()
            except Exception as exc:
                log.warning("s.close() failed: %s", exc)
        for c in closers:
            try:
                c()
            except Exception as exc:
                log.warning("c() failed: %s", exc)
        for b in buses:
            b.close()
        raise
    tee = open_telemetry(sinks, cfg.node, mode="gated")
    loop = Loop(
        ports,
        lcfg,
        sinks=[tee] if tee else [],
        notifier=Notifier(),
        gc=GCControl(rt.gc, rt.gc_min_slack_s),
        close_buses=True,
    )
    loop.closers = closers
    loop.outputs = outputs  # type: ignore[attr-defined]
    loop.references = references
    if zen is not None:

        def ref_status():
            out = {}
            for name, r in refobjs.items():
                d = {"kind": "joystick" if hasattr(r, "joystick") else "remote", "starts": r.starts}
                if hasattr(r, "joystick"):
                    d.update(r.diagnostics())
                out[name] = d
            return out

        zen.set_status_provider(lambda: {**_status(cfg, loop, tee, {}), "references": ref_status()})
        wait = lcfg.reset_wait_s + 2.0

        def reset(axis):
            if axis is not None and axis not in {a.name for a in cfg.axes}:
                return False, f"no axis {axis!r} on node {cfg.node}"
            try:
                return loop.request_reset(axis).result(timeout=wait)
            except concurrent.futures.TimeoutError:
                return False, f"the loop did not answer within {wait:g} s"

        zen.set_reset_handler(reset)
    return loop, rt


def _retention(lg: dict, target: str, logger):
    """`logging.max_total_mb` / `max_age_days` on the MCAP directory: pruned now, then every
    minute in a thread of its own, oldest files first, never the segment being written."""
    mb, days = lg.get("max_total_mb"), lg.get("max_age_days")
    if (mb is None and days is None) or target.endswith(".mcap"):
        return None
    from grc_hil.telemetry.retention import LogRetention

    keep = LogRetention(
        target,
        max_bytes=mb * 1e6 if mb is not None else None,
        max_age_s=days * 86400.0 if days is not None else None,
        protect=lambda: [*logger.paths[-1:], logger.base],
    )
    keep.prune()
    log.info(
        "log retention in %s: %s%s%s, oldest first",
        target,
        f"at most {mb:g} MB" if mb is not None else "",
        " and " if mb is not None and days is not None else "",
        f"at most {days:g} days old" if days is not None else "",
    )
    return keep.start()


def _written(out) -> str:
    """Where a log went: `mcap: FILE[, FILE...]` or `can-log: FILE (N frames)`."""
    from grc_hil.telemetry.cantrace import CanTrace

    if isinstance(out, CanTrace):
        return f"can-log: {out.path} ({out.frames} frames, {out.dropped} dropped)"
    paths = ", ".join(str(p) for p in out.paths) or f"{out.base} (not written: {out.last_error})"
    return f"mcap: {paths}"


def close_inputs(loop) -> None:
    """Close the reference inputs `build` opened (joystick devices, CAN buses)."""
    for c in getattr(loop, "closers", ()):
        try:
            c()
        except Exception as exc:
            logging.getLogger(__name__).warning("closing a reference input failed: %s", exc)


def run(args):
    from grc_hil.config.daemon import load_config
    from grc_hil.runtime import logsetup
    from grc_hil.runtime.loop import install_signal_handlers
    from grc_hil.runtime.rt import apply

    logsetup.setup("grc-hil run", args.log_level)
    if args.duration is not None and not args.duration > 0:
        raise InputError(f"--duration must be > 0, got {args.duration:g}")
    cfg = load_config(args.config)
    loop, rt = build(cfg, args.mcap, args.can_log)
    report = apply(rt)
    for line in report.lines:
        prio = 4 if line.startswith("warning") else 6
        print(logsetup.journal_line(f"grc-hil run: realtime: {line}", prio), file=sys.stderr)
    install_signal_handlers(loop)
    try:
        code = loop.run(duration_s=args.duration)
    finally:
        close_inputs(loop)
        report.release()  # settings held open (cpu_dma_latency) end with the loop
    for out in loop.outputs:
        print(logsetup.journal_line(f"grc-hil run: {_written(out)}"), file=sys.stderr)
    summary = loop.summary()
    if args.json:
        print(json.dumps(summary, default=str))
    else:
        print(logsetup.journal_line(loop.status_line()))
    return code
