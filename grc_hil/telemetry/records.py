"""From the loop's records (grc_hil.runtime.records: flat tuples) to telemetry messages, off
the loop's time, and the sinks that do it.

`Decoder` turns START/AXIS/LOOP/EVENT tuples into `Message`s: the state and command payloads
of each axis, the loop payload and the events (schemas: grc_hil.telemetry.schemas). The
payload is encoded to JSON once (`Message.data`) and shared by every output.

`MessageSink` is the base of the Zenoh, MCAP and Foxglove sinks: a `RingSink` whose consumer
decodes each batch and hands the messages to `write`. `Tee` feeds several of them from one
ring and one decoder, so the loop offers each record once and each message is built once:
the daemon and `sim` use it.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from grc_hil.runtime.handoff import RingSink
from grc_hil.runtime.records import AXIS, EVENT, LOOP, START, AxisInfo
from grc_hil.telemetry.encoding import dumps
from grc_hil.telemetry.schemas import COMMAND, STATE
from grc_hil.telemetry.schemas import EVENT as EVENT_SCHEMA
from grc_hil.telemetry.schemas import LOOP as LOOP_SCHEMA

log = logging.getLogger(__name__)


class Message:
    """One telemetry message: kind (state, command, loop, event), axis (or None), log time
    `wall` (s), the payload dict and its JSON (`data`, encoded once, on first use)."""

    __slots__ = ("_data", "axis", "info", "kind", "own", "payload", "wall")

    def __init__(
        self,
        kind: str,
        axis: str | None,
        wall: float,
        payload: dict,
        info: AxisInfo | None = None,
        own: bool = False,
    ):
        self.own = own  # an event of a sink itself (e.g. a full disk), not of the loop
        self.kind = kind
        self.axis = axis
        self.wall = wall
        self.payload = payload
        self.info = info
        self._data: bytes | None = None

    @property
    def data(self) -> bytes:
        d = self._data
        if d is None:
            d = self._data = dumps(self.payload)
        return d

    def __repr__(self) -> str:
        return f"Message({self.kind!r}, {self.axis!r}, {self.wall!r})"

    def schema_names(self) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
        """(state names, control names, integral layers) a state channel's schema declares
        (grc_hil.telemetry.schemas.state_schema): the axis' own, from its ControlSpec and
        controller as the START record gave them (known before the first cycle), then any
        others this message carries (generic x1.., u0.. of an axis without a ControlSpec).
        So a channel declared from a message before RUNNING, which has no controls' values
        yet, still names every key a later message has. Empty for the other kinds."""
        if self.kind != "state":
            return (), (), ()
        p, info = self.payload, self.info
        s, u, i = (info.state_names, info.u_names, info.layer_names) if info is not None else ((), (), ())
        return (
            _union(s, p.get("state_names") or ()),
            _union(u, p.get("u_names") or ()),
            _union(i, p.get("integral_names") or ()),
        )


def _union(first: Sequence[str], more: Iterable[str]) -> tuple[str, ...]:
    """`first`, then the names of `more` it lacks, in order."""
    out = tuple(first)
    return out + tuple(n for n in dict.fromkeys(more) if n not in out)


def _names(prefix: str, n: int, first: int = 0) -> tuple[str, ...]:
    return tuple(f"{prefix}{j}" for j in range(first, first + n))


_NO_DIAG: tuple = ((), (), (), ())


class _Plan:
    """What every message of one axis shares, worked out once: names (generic ones when the
    record's lengths differ from the axis' description), how each x_jd is found, limits."""

    def __init__(self, info: AxisInfo, nx: int, nu: int):
        self.info = info
        self.axis = info.name
        self.names = info.state_names if len(info.state_names) == nx else _names("x", nx, 1)
        self.u_names = info.u_names if len(info.u_names) == nu else _names("u", nu)
        self.names_list, self.u_names_list = list(self.names), list(self.u_names)
        self.units = list(info.units) if len(info.units) == nx else [""] * nx
        self.error_state = info.error_state if info.error_state in self.names else None
        desired = info.desired if len(info.desired) == nx else ("ref",) * nx
        # (j, kind, value): 0 = the reference chain (x_1d, x_2d), 1 = Sat(u_d), 2 = a constant
        self.desired: list[tuple[int, int, Any]] = [
            (j, 0, None)
            if j < 2
            else (j, 1, d)
            if type(d) is int
            else (j, 2, d)
            if d != "ref"
            else (j, 2, None)
            for j, d in enumerate(desired)
        ]
        ok = len(info.u_lo) == len(info.u_hi) == nu
        self.lo, self.hi = (info.u_lo, info.u_hi) if ok else ((), ())
        self.cmds = info.commands
        inf = (-math.inf, math.inf)
        self.cmd_limits = [info.limits.get(c, inf) for c in self.cmds]
        self.limits = {c: list(lim) for c, lim in info.limits.items()}
        #: integral layers: names (keys beside u_names in z, chi_hat, u, u_sat, saturated)
        self.layers = info.layer_names
        self.layers_list = list(info.layer_names)
        self.layer_lim = list(zip(info.layer_lo, info.layer_hi))


class Decoder:
    """Records → messages. Keeps what START said (node, rate, log-time offset, axes); a
    record before any START is decoded with generic names (x1.., u0.., as in the paper) at
    1 kHz."""

    def __init__(self, node: str = "local", rename: Mapping[str, str] | None = None):
        self.node = node
        self.rename = dict(rename or {})  # axis name in the loop → name in the messages
        self.period = 1e-3
        self.offset = 0.0
        self.start = 0.0
        self.infos: Sequence[AxisInfo] = ()
        self._generic: dict[int, AxisInfo] = {}
        self._plans: dict[tuple[int, int, int], _Plan] = {}
        self.records = 0
        self.unknown = 0

    def info(self, i: int, n_u: int) -> AxisInfo:
        if i < len(self.infos):
            return self.infos[i]
        g = self._generic.get(i)
        if g is None:
            cmds = _names("u", n_u)
            g = self._generic[i] = AxisInfo.of(f"axis{i}", cmds, (-math.inf,) * n_u, (math.inf,) * n_u)
        return g

    def __call__(self, records: Iterable[tuple]) -> list[Message]:
        out: list[Message] = []
        for r in records:
            self.records += 1
            tag = r[0]
            if tag == AXIS:
                self._axis(r, out)
            elif tag == LOOP:
                self._loop(r, out)
            elif tag == EVENT:
                self._event(r, out)
            elif tag == START:
                _, node, rate, self.offset, self.start, infos = r
                self.infos = tuple(
                    dataclasses.replace(i, name=self.rename[i.name]) if i.name in self.rename else i
                    for i in infos
                )
                self.node = node or self.node
                self.period = 1.0 / rate
                self._plans.clear()
            else:
                self.unknown += 1
        return out

    def _plan(self, i: int, nx: int, nu: int, n_cmd: int) -> _Plan:
        key = (i, nx, nu)
        p = self._plans.get(key)
        if p is None:
            p = self._plans[key] = _Plan(self.info(i, n_cmd), nx, nu)
        return p

    def _axis(self, r: tuple, out: list[Message]) -> None:
        _, k, wake, i, k_run, st, fault, clipped, x, ref, u_raw, u, diag = r
        x = x or ()
        n_diag = len(diag)
        z, chi, uv, us = diag if n_diag == 4 else diag[:4] if n_diag == 5 else _NO_DIAG
        p = self._plan(i, len(x), max(len(chi), len(uv), len(us)), len(u))
        wall = wake + self.offset
        t = k * self.period
        mode = st.value
        running = mode == "RUNNING"
        names, u_names = p.names, p.u_names
        if running:
            x_d = [
                (ref[j] if ref is not None else None)
                if kind == 0
                else (us[d] if len(us) > d else None)
                if kind == 1
                else d
                for j, kind, d in p.desired
            ]
        else:
            x_d = [d if kind == 2 else None for _j, kind, d in p.desired]
        e = [None if di is None else xi - di for xi, di in zip(x, x_d)]
        lo, hi = p.lo, p.hi
        sat = {n: not (lo[v] < uv[v] < hi[v]) for v, n in enumerate(u_names)} if len(uv) == len(lo) else {}
        node, axis = self.node, p.axis
        state = {
            "schema": STATE,
            "node": node,
            "axis": axis,
            "t": t,
            "cycle": k,
            "wall": wall,
            "mode": mode,
            "fault": fault.code if fault is not None else None,
            "t_ctrl": (k - k_run) * self.period if running else None,
            "x": dict(zip(names, x)),
            "x_d": dict(zip(names, x_d)),
            "e": dict(zip(names, e)),
            "z": dict(zip(names, z)),
            "chi_hat": dict(zip(u_names, chi)),
            "u": dict(zip(u_names, uv)),
            "u_sat": dict(zip(u_names, us)),
            "saturated": sat,
            "state_names": p.names_list,
            "units": p.units,
            "u_names": p.u_names_list,
            "error_state": p.error_state,
        }
        if p.layers:
            self._layers(p, state, diag[4] if n_diag == 5 else None)
        out.append(Message("state", axis, wall, state, p.info))
        cmds, cl = p.cmds, p.cmd_limits
        out.append(
            Message(
                "command",
                axis,
                wall,
                {
                    "schema": COMMAND,
                    "node": node,
                    "axis": axis,
                    "t": t,
                    "cycle": k,
                    "wall": wall,
                    "commands": dict(zip(cmds, u)),
                    "u_raw": dict(zip(cmds, u_raw)) if u_raw is not None else {},
                    "limits": p.limits,
                    "saturated": {c: not (a < v < b) for c, v, (a, b) in zip(cmds, u, cl)},
                    "clipped": clipped,
                },
                p.info,
            )
        )

    @staticmethod
    def _layers(p: _Plan, state: dict, values: tuple | None) -> None:
        """The integral layers' z_I, χ̂_I, u_I, Sat(u_I) (and whether u_I is outside its
        limits) added to z, chi_hat, u, u_sat (and saturated) under each layer's name;
        `integral_names` gives their order. Absent values (not RUNNING) are left out, as
        the controls' are."""
        state["integral_names"] = p.layers_list
        if values is None or len(values) != 4 or any(len(v) != len(p.layers) for v in values):
            return
        names = p.layers
        zi, chi, ui, usi = values
        state["z"].update(zip(names, zi))
        state["chi_hat"].update(zip(names, chi))
        state["u"].update(zip(names, ui))
        state["u_sat"].update(zip(names, usi))
        state["saturated"].update((n, not (lo < v < hi)) for n, v, (lo, hi) in zip(names, ui, p.layer_lim))

    def _loop(self, r: tuple, out: list[Message]) -> None:
        _, k, stamp, wl, rd, up, wr, pb, tot, ovr, miss, late, drops = r
        wall = stamp + self.offset
        out.append(
            Message(
                "loop",
                None,
                wall,
                {
                    "schema": LOOP_SCHEMA,
                    "node": self.node,
                    "t": k * self.period,
                    "cycle": k,
                    "wall": wall,
                    "read_us": 1e6 * rd,
                    "update_us": 1e6 * up,
                    "write_us": 1e6 * wr,
                    "publish_us": 1e6 * pb,
                    "total_us": 1e6 * tot,
                    "wake_us": 1e6 * wl,
                    "overruns": ovr,
                    "missed": miss,
                    "late": late,
                    "drops": {"loop": drops},
                },
            )
        )

    def _event(self, r: tuple, out: list[Message]) -> None:
        _, stamp, level, axis, code, text = r
        if axis is not None and axis in self.rename:
            axis = self.rename[axis]
        out.append(self.event(stamp + self.offset, level, axis, code, text, t=stamp - self.start))

    def event(
        self, wall: float, level: str, axis: str | None, code: str, text: str, t: float | None = None
    ) -> Message:
        """An event message (also for the sinks' own events, e.g. a full disk)."""
        return Message(
            "event",
            axis,
            wall,
            {
                "schema": EVENT_SCHEMA,
                "node": self.node,
                "t": t if t is not None else wall - self.offset - self.start,
                "wall": wall,
                "level": str(level).lower(),
                "axis": axis,
                "message": str(text),
                "code": str(code),
            },
        )


class MessageSink(RingSink):
    """A sink that writes telemetry messages: the ring and consumer of `RingSink`, a
    `Decoder`, and `write(messages)` for subclasses. A sink's own events (its
    `pending_events`) are written after each batch, here and, in a `Tee`, to every output."""

    def __init__(self, node: str = "local", ring_size: int = 65536, name: str = "sink", mode: str = "thread"):
        super().__init__(ring_size, name=name, mode=mode)
        self.decoder = Decoder(node)
        self.pending_events: list[Message] = []

    def _handle(self, batch: list[tuple]) -> None:
        self.write(self.decoder(batch))
        if self.pending_events:
            evs, self.pending_events = self.pending_events, []
            self.write(evs)

    def write(self, messages: list[Message]) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def own_event(self, wall: float, level: str, code: str, message: str) -> None:
        """Queue an event of this sink (consumer thread); written after the current batch."""
        ev = self.decoder.event(wall, level, None, code, message)
        ev.own = True
        self.pending_events.append(ev)


class Tee(MessageSink):
    """Several message sinks fed from one ring and one decoder (each message built once).

    The outputs' own rings and threads are not used; their counters report this ring.
    `rename` maps loop axis names to the names in the messages (reproduce: the controller)."""

    sink_name = "telemetry"

    def __init__(
        self,
        outputs: Iterable[MessageSink],
        node: str = "local",
        ring_size: int = 1 << 17,
        mode: str = "gated",
        start: bool = True,
        rename: Mapping[str, str] | None = None,
    ):
        super().__init__(node, ring_size, name=f"telemetry-{node}", mode=mode)
        self.decoder.rename = dict(rename or {})
        self.outputs = list(outputs)
        for o in self.outputs:
            o._ring = self._ring  # counters (dropped, queued) of the ring that feeds them
            o.decoder = self.decoder
        self.sink_events = 0  # the outputs' own events (e.g. a full disk) sent to every output
        if start:
            self._start_thread()

    def write(self, messages: list[Message]) -> None:
        for o in self.outputs:
            try:
                o.write(messages)
            except Exception as exc:
                o.handler_errors += 1
                o.last_handler_error = f"{type(exc).__name__}: {exc}"
        evs: list[Message] = []
        for o in self.outputs:
            if o.pending_events:
                evs += o.pending_events
                o.pending_events = []
        if evs:
            self.sink_events += len(evs)
            self.write(evs)

    def _handle(self, batch: list[tuple]) -> None:
        self.write(self.decoder(batch))

    def _idle(self) -> None:
        for o in self.outputs:
            o._safe(o._idle)

    @property
    def counters(self) -> dict[str, Any]:
        return {
            "dropped": self._ring.drops,
            "queued": len(self._ring),
            "offered": self._ring.accepted,
            "windows": self.windows,
            "sink_events": self.sink_events,
            **{o.sink_name: o.counters for o in self.outputs},
        }

    def close(self) -> None:
        """Drain the ring through every output, then close each (joined threads, files)."""
        self._join(timeout=None)
        for o in self.outputs:
            try:
                o.close()
            except Exception as exc:
                log.warning("telemetry output %s did not close cleanly: %s", o.sink_name, exc)


def open_telemetry(
    outputs: Sequence[MessageSink], node: str, mode: str = "gated", rename: Mapping[str, str] | None = None
) -> Tee | None:
    """The one sink the loop gets for these outputs (None when there are none): `gated` for
    the daemon, `inline` for a simulation (drained every cycle; a sim log loses nothing)."""
    return Tee(outputs, node=node, mode=mode, rename=rename) if outputs else None
