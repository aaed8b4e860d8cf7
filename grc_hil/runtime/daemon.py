"""The daemon's composition root: from a validated `DaemonConfig` to a running loop.

`build(cfg, outputs)` opens every axis' bus, its reference (the profile's trajectory; a
joystick from `axes[i].reference`; or the remote reference topic when the profile enables
it), its ports (grc_hil.runtime.axis.axis_from_profile) and the one `Loop` over all of them,
with the realtime settings of `realtime:` (applied by `Daemon.run`). Telemetry and logs are
built above this layer (grc_hil.telemetry.outputs.open_outputs) and handed in as
`DaemonOutputs`: their sinks get the loop's records, their CAN trace every bus' frames, and
`attach` gives them the daemon's status reply and reset request (the Zenoh queryables).

`grc-hil run` (grc_hil.commands.run) is argument parsing around `build` and `Daemon.run`.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from grc_hil.errors import ConfigError, unknown_key
from grc_hil.runtime.loop import Loop, LoopConfig

log = logging.getLogger(__name__)

#: default sys.setswitchinterval of the daemon (realtime.switch_interval_s)
SWITCH_INTERVAL_S = 0.0005


class DaemonOutputs(Protocol):
    """What the daemon needs of its telemetry and logs.

    `trace`: called with every CAN frame of every axis' bus, or None (open before the
    buses); `connect(references)` opens the record outputs once the axes' remote references
    exist (name → RemoteReference, which the Zenoh subscriber feeds) and returns the loop's
    sinks; `attach(status, reset)` hands over the status reply (`status(counters)`: the
    outputs' own counters go into it) and the reset request once the loop exists;
    `finish()` closes, after the loop, what the loop does not (it closes its sinks): the
    trace; `close()` releases everything when the build fails."""

    @property
    def trace(self) -> Callable[[Any], None] | None: ...

    def connect(self, references: dict) -> list: ...
    def attach(
        self, status: Callable[[dict | None], dict], reset: Callable[[str | None], tuple[bool, str]]
    ) -> None: ...
    def finish(self) -> None: ...
    def close(self) -> None: ...


@dataclass
class Daemon:
    """One built daemon: its loop, the realtime settings to apply, what to close after."""

    cfg: Any
    loop: Loop
    rt: Any  # grc_hil.runtime.rt.RTConfig
    closers: list = field(default_factory=list)  # reference inputs, closed after the loop
    inputs: dict = field(default_factory=dict)  # axis → its live reference (joystick, remote)
    outputs: DaemonOutputs | None = None

    def reference_status(self, axis: str) -> dict:
        """Where the axis' reference comes from, and the one its controller got last cycle
        (`value`: x_d, ẋ_d, ẍ_d, or None when the axis is not RUNNING)."""
        from grc_hil.inputs.axisref import LiveJoystickReference

        r = self.inputs.get(axis)
        if r is None:
            d: dict = {"kind": "trajectory"}
        elif isinstance(r, LiveJoystickReference):
            d = {"kind": "joystick", "starts": r.starts, **r.diagnostics()}
        else:
            d = {"kind": "remote", "starts": r.starts}
        d["value"] = self.loop.axis_reference(axis)
        return d

    def status(self, counters: dict | None = None) -> dict:
        """The status reply (`grc/<node>/status`): overall state, faults with their age,
        counters, and per axis its profile, state, fault and reference."""
        cfg, loop = self.cfg, self.loop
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
        return {
            "node": cfg.node,
            "state": overall,
            "profile": {a.name: a.profile.name for a in cfg.axes},
            "faults": faults,
            "counters": {"sink_drops": loop.sink_drops, **(counters or {})},
            "axes": {
                a.name: {
                    "profile": a.profile.name,
                    "state": states[a.name],
                    "fault": (vars(f) if (f := loop.axis_fault(a.name)) else None),
                    "reference": self.reference_status(a.name),
                }
                for a in cfg.axes
            },
            "references": {n: self.reference_status(n) for n in self.inputs},
            "summary": loop.summary(),
        }

    def reset(self, axis: str | None) -> tuple[bool, str]:
        """A reset request from another thread (Zenoh): waits for the loop's answer."""
        if axis is not None and axis not in {a.name for a in self.cfg.axes}:
            return False, f"no axis {axis!r} on node {self.cfg.node}"
        wait = self.loop.config.reset_wait_s + 2.0
        try:
            return self.loop.request_reset(axis).result(timeout=wait)
        except concurrent.futures.TimeoutError:
            return False, f"the loop did not answer within {wait:g} s"

    def close(self) -> None:
        """After the loop: close the reference inputs `build` opened (joystick devices, CAN
        buses) and what the outputs keep open beyond the loop (the trace)."""
        for c in self.closers:
            try:
                c()
            except Exception as exc:
                log.warning("closing a reference input failed: %s", exc)
        if self.outputs is not None:
            try:
                self.outputs.finish()
            except Exception as exc:
                log.warning("closing an output failed: %s", exc)

    def run(self, duration_s: float | None = None, report: Callable[[str], None] | None = None) -> int:
        """Apply the realtime settings (each line to `report`), install the signal handlers
        (main thread), run the loop until a signal or `duration_s`, then `close`."""
        from grc_hil.runtime.loop import install_signal_handlers
        from grc_hil.runtime.rt import apply

        applied = apply(self.rt)
        for line in applied.lines:
            if report is not None:
                report(line)
        install_signal_handlers(self.loop)
        try:
            return self.loop.run(duration_s=duration_s)
        finally:
            self.close()
            applied.release()  # settings held open (cpu_dma_latency) end with the loop


def _axis_reference(cfg, a, references: dict):
    """The live reference of one axis (None: the profile's trajectory) and the tap that
    lets it see the measured state."""
    from grc_hil.inputs.axisref import LiveJoystickReference, RemoteAxisReference, RemoteFeed, StateTap
    from grc_hil.inputs.remote import RemoteReference, RemoteReferenceConfig

    tap = StateTap()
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


def settings(cfg) -> tuple[Any, LoopConfig]:
    """The config's `realtime` and `loop` sections as the daemon runs them (RTConfig,
    LoopConfig), validated: what `build` uses and `grc-hil check` checks. An error names
    the config file and the key (`run.yaml: loop.rate_hz: must be > 0, got -1`)."""
    from grc_hil.runtime.rt import RTConfig

    rt = RTConfig.from_dict(cfg.realtime, cfg.source)
    if rt.switch_interval_s is None:
        rt.switch_interval_s = SWITCH_INTERVAL_S
    known = {f.name for f in dataclasses.fields(LoopConfig)} - {"node"}  # node: the config's own key
    for k in cfg.loop:
        if k not in known:
            raise ConfigError(cfg.source, f"loop.{k}", unknown_key(k, known))
    try:
        lcfg = LoopConfig(**cfg.loop, node=cfg.node)
    except ConfigError as exc:  # LoopConfig names its section, not the file it came from
        if exc.source != "loop":
            raise
        raise ConfigError(cfg.source, f"loop.{exc.path}", exc.message) from None
    return rt, lcfg


def build(cfg, outputs: DaemonOutputs | None = None) -> Daemon:
    """The daemon of a DaemonConfig (see the module docstring); `outputs` None: no
    telemetry, no logs. On an error nothing stays open (buses, inputs, `outputs`)."""
    from grc_hil.bus import open_bus
    from grc_hil.runtime.axis import axis_from_profile
    from grc_hil.runtime.rt import GCControl
    from grc_hil.runtime.safety import SafetyConfig
    from grc_hil.runtime.sdnotify import Notifier

    buses: list = []
    closers: list = []
    inputs: dict = {}
    try:
        rt, lcfg = settings(cfg)
        trace = outputs.trace if outputs is not None else None
        references: dict = {}  # axis → RemoteReference (the remote reference topic feeds it)
        ports = []
        for i, a in enumerate(cfg.axes):
            bus = open_bus(a.bus, a.profile.control.kind, "controller", source=f"{cfg.source}: axes[{i}].bus")
            buses.append(bus)
            if trace is not None and not bus.set_trace(trace):
                log.info("axis %s: %s carries no CAN frames; not in the trace", a.name, a.bus)
            ref, tap = _axis_reference(cfg, a, references)
            if ref is not None:
                closers.append(ref.close)
                inputs[a.name] = ref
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
                port.state = tap.wrap(port.state)  # the reference sees the measured x
            ports.append(port)
        for b in buses:  # every bus open: shared segments are configured once, for all axes
            b.start()
        sinks = outputs.connect(references) if outputs is not None else []
        loop = Loop(
            ports,
            lcfg,
            sinks=sinks,
            notifier=Notifier(),
            gc=GCControl(rt.gc, rt.gc_min_slack_s),
            close_buses=True,
        )
    except BaseException:
        for c in closers:
            try:
                c()
            except Exception as exc:
                log.warning("closing a reference input failed: %s", exc)
        for b in buses:
            b.close()
        if outputs is not None:
            outputs.close()
        raise
    daemon = Daemon(cfg, loop, rt, closers, inputs, outputs)
    if outputs is not None:
        outputs.attach(daemon.status, daemon.reset)
    return daemon
