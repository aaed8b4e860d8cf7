"""From the loop's cycle records (grc_hil.runtime.loop.Loop) to the telemetry/log records
(grc_hil.telemetry.zenoh: state, command, loop, event), so Zenoh, MCAP and Foxglove carry the
same channels whether the source is `grc-hil run` or `grc-hil sim`.
"""

from __future__ import annotations

import logging
import time

log = logging.getLogger(__name__)


class AxisMeta:
    """What a record needs of a profile, taken once."""

    def __init__(self, profile):
        spec = profile.control
        self.state_names = [s.name for s in spec.states]
        self.units = [s.unit for s in spec.states]
        self.u_names = [f"u{c.v}" for c in spec.controls]
        self.limits = dict(zip(spec.commands, ([lo, hi] for lo, hi in spec.command_limits)))
        self.lo = [c.u_min for c in spec.controls]
        self.hi = [c.u_max for c in spec.controls]
        self.desired = [s.desired for s in spec.states]


def _as_list(v) -> list:
    """Diagnostics as lists: controllers may report a scalar (a PID's single u)."""
    if v is None:
        return []
    if isinstance(v, (int, float)):
        return [float(v)]
    return list(v)


def state_record(meta: AxisMeta, node, axis, t, cycle, mode, x, ref, diag, wall=None):
    u_sat = _as_list(diag.get("u_sat"))
    x_d = []
    for j, d in enumerate(meta.desired):
        if j < 2:
            x_d.append(ref[j] if ref is not None else None)
        elif type(d) is int:
            x_d.append(u_sat[d] if len(u_sat) > d else None)
        else:
            x_d.append(d)
    e = [None if (xi is None or di is None) else xi - di for xi, di in zip(x or [], x_d)]
    u = _as_list(diag.get("u"))
    return {
        "kind": "state",
        "node": node,
        "axis": axis,
        "t": t,
        "cycle": cycle,
        "wall": wall if wall is not None else time.time(),
        "mode": mode,
        "x": list(x) if x is not None else [],
        "x_d": x_d,
        "e": e,
        "z": _as_list(diag.get("z")),
        "chi_hat": _as_list(diag.get("chi_hat")),
        "u": u,
        "u_sat": u_sat,
        "saturated": [not (lo < v < hi) for v, lo, hi in zip(u, meta.lo, meta.hi)],
        "state_names": meta.state_names,
        "units": meta.units,
        "u_names": meta.u_names,
    }


def command_record(meta: AxisMeta, axis, t, cycle, commands, wall=None):
    return {
        "kind": "command",
        "axis": axis,
        "t": t,
        "cycle": cycle,
        "wall": wall if wall is not None else time.time(),
        "commands": dict(commands),
        "limits": meta.limits,
        "saturated": {
            n: not (meta.limits[n][0] < v < meta.limits[n][1])
            for n, v in commands.items()
            if n in meta.limits
        },
    }


class LoopRecordAdapter:
    """A loop Sink that turns each loop record into telemetry records for `sinks`."""

    def __init__(self, sinks, metas: dict[str, AxisMeta], node: str, external=None):
        self.sinks, self.metas, self.node = list(sinks), metas, node
        self.t0 = None
        self.drops = 0
        # events of other threads (e.g. the MCAP writer's `on_event`): a deque they append
        # to; the loop thread forwards them, so every sink keeps a single producer
        self.external = external
        self.forwarded = 0

    def _emit(self, rec):
        for s in self.sinks:
            if not s.offer(rec):
                self.drops += 1

    def _forward_external(self):
        ext = self.external
        while ext:
            ev = dict(ext.popleft())
            t = ev.get("t")
            if self.t0 is not None and isinstance(t, (int, float)) and t >= self.t0:
                ev["t"] = t - self.t0  # monotonic → seconds since the loop started
            self.forwarded += 1
            self._emit(ev)

    def offer(self, rec: dict) -> bool:
        if self.external:
            self._forward_external()
        kind = rec.get("kind")
        if kind == "cycle":
            if self.t0 is None:
                self.t0 = rec.get("stamp", 0.0)
            t, k = rec.get("t", 0.0), rec.get("k", 0)
            wall = time.time()
            for name, a in rec.get("axes", {}).items():
                meta = self.metas.get(name)
                if meta is None:
                    continue
                self._emit(
                    state_record(
                        meta,
                        self.node,
                        name,
                        t,
                        k,
                        a.get("state"),
                        a.get("x"),
                        a.get("ref"),
                        a.get("diagnostics") or {},
                        wall,
                    )
                )
                self._emit(command_record(meta, name, t, k, a.get("u") or {}, wall))
            tm = rec.get("timing", {})
            wl = rec.get("wake_latency")
            self._emit(
                {
                    "kind": "loop",
                    "t": t,
                    "cycle": k,
                    "wall": wall,
                    "read_us": 1e6 * tm.get("read", 0.0),
                    "update_us": 1e6 * tm.get("update", 0.0),
                    "write_us": 1e6 * tm.get("write", 0.0),
                    "publish_us": 0.0,
                    "total_us": 1e6 * sum(tm.values()),
                    "wake_us": 1e6 * wl if wl is not None else 0.0,
                    "overruns": rec.get("overruns", 0),
                    "missed": rec.get("missed", 0),
                    "drops": {"adapter": self.drops},
                }
            )
        elif kind == "event":
            stamp = rec.get("stamp", 0.0)
            self._emit(
                {
                    "kind": "event",
                    "t": stamp - (self.t0 or stamp),
                    "wall": time.time(),
                    "level": rec.get("level", "info"),
                    "axis": rec.get("axis"),
                    "message": rec.get("text", ""),
                    "code": rec.get("code", ""),
                }
            )
        return True

    def close(self):
        if self.external:
            self._forward_external()
        for s in self.sinks:
            try:
                s.close()
            except Exception as exc:
                log.warning("s.close() failed: %s", exc)


class SimRecorder(LoopRecordAdapter):
    """`sim` sink: the loop's records of a simulation as telemetry records for `sinks`, like
    the daemon's adapter. Simulated time can wait for the writer, so a sim log loses
    nothing: a record a sink refuses is offered again until it is taken."""

    def __init__(self, sinks, profile, node="sim", axis=None):
        self.axis = axis or profile.name
        super().__init__(sinks, {self.axis: AxisMeta(profile)}, node)

    def offer(self, rec: dict) -> bool:
        # one axis: its records carry the recorder's axis name (e.g. the controller's)
        kind = rec.get("kind")
        if kind == "cycle":
            (a,) = rec["axes"].values()
            rec = {**rec, "axes": {self.axis: a}}
        elif kind == "event" and rec.get("axis") is not None:
            rec = {**rec, "axis": self.axis}
        return super().offer(rec)

    def _emit(self, rec):
        for s in self.sinks:
            while not s.offer(rec):
                time.sleep(0.001)
