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


def _names(prefix: str, n: int, first: int = 0) -> tuple[str, ...]:
    return tuple(f"{prefix}{j}" for j in range(first, first + n))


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
            else:
                self.unknown += 1
        return out

    def _axis(self, r: tuple, out: list[Message]) -> None:
        _, k, wake, i, k_run, st, fault, clipped, x, ref, u_raw, u, diag = r
        info = self.info(i, len(u))
        wall = wake + self.offset
        t = k * self.period
        mode = st.value
        running = mode == "RUNNING"
        x = x or ()
        names = info.state_names if len(info.state_names) == len(x) else _names("x", len(x), 1)
        z, chi, uv, us = diag if len(diag) == 4 else ((), (), (), ())
        n_u = max(len(chi), len(uv), len(us))
        u_names = info.u_names if len(info.u_names) == n_u else _names("u", n_u)
        x_d: list[float | None] = []
        desired = info.desired if len(info.desired) == len(x) else ("ref",) * min(2, len(x))
        for j, d in enumerate(desired):
            if j < 2:
                x_d.append(ref[j] if ref is not None and running else None)
            elif type(d) is int:
                x_d.append(us[d] if running and len(us) > d else None)
            else:
                x_d.append(d)
        x_d += [None] * (len(x) - len(x_d))
        e = [None if di is None else xi - di for xi, di in zip(x, x_d)]
        lo, hi = info.u_lo, info.u_hi
        sat = (
            {n: not (lo[v] < uv[v] < hi[v]) for v, n in enumerate(u_names)}
            if len(uv) == len(lo) == len(u_names)
            else {}
        )
        node, axis = self.node, info.name
        out.append(
            Message(
                "state",
                axis,
                wall,
                {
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
                    "state_names": list(names),
                    "units": list(info.units) if len(info.units) == len(names) else [""] * len(names),
                    "u_names": list(u_names),
                },
                info,
            )
        )
        cmds = info.commands
        limits = info.limits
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
                    "limits": {c: list(lim) for c, lim in limits.items()},
                    "saturated": {
                        c: not (limits[c][0] < v < limits[c][1]) for c, v in zip(cmds, u) if c in limits
                    },
                    "clipped": clipped,
                },
                info,
            )
        )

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
