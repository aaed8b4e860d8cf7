"""The loop's records: one flat tuple per axis per cycle, one per cycle, one per event.

The loop (grc_hil.runtime.loop.Loop) hands these to every sink (grc_hil.runtime.handoff.Sink)
and builds nothing else in the cycle: no dict, no JSON. Each record is a tuple whose first
item is its tag; every other item is a number, a string, None, an immutable object of the
loop (an `AxisState`, a `Fault`) or a tuple of numbers, all snapshots the loop never mutates
afterwards. What a tool wants (a Zenoh payload, an MCAP message, a test's dict) is built
from them outside the cycle: grc_hil.telemetry.records for the telemetry messages,
`as_dicts` here for tests and short runs.

Layouts (times in s on the loop's clock unless said otherwise):

    (START, node, rate_hz, wall_offset, start, axes)
        once, before the first cycle. `wall_offset` + a loop stamp = log time: Unix time on
        the monotonic clock of the daemon, simulated time on a FakeClock (offset 0).
        `axes`: one `AxisInfo` per axis, in the order of `AXIS` records' index.
    (AXIS, k, wake, i, k_run, state, fault, clipped, x, ref, u_raw, u, diag)
        every cycle and axis, in the publish stage. `k_run`: cycle of the last entry to
        RUNNING (control time t = (k - k_run)/rate_hz while RUNNING); `state`: AxisState;
        `fault`: the latched Fault or None; x, ref, u_raw, u: tuples (or None when not
        computed this cycle); `diag`: the controller's `snapshot()`, a tuple of tuples in the
        order of `DIAG` (empty when the axis is not RUNNING or has no diagnostics), and a
        fifth, (z_I, chi_hat_I, u_I, Sat(u_I)), for a law with integral layers (each a tuple
        in the order of `AxisInfo.layer_names`).
    (LOOP, k, stamp, wake_latency, read, update, write, publish, total, overruns, missed,
     late, sink_drops)
        every cycle, after the cycle (outside its timed stages), so it carries that cycle's
        whole timing and the counters including that cycle's overrun: the last one of a run
        equals `Loop.summary()`'s counters.
    (EVENT, stamp, level, axis, code, text)
        transitions, faults, resets, rate-limited overruns, sink trouble.
    (TIMING, stamp, status, summary, states, sink_drops)
        every `status_interval_s` and at stop: the `LoopTiming` summary (µs) and the status
        line; `states` is a tuple of (axis, state) pairs.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from grc_hil.control.base import SNAPSHOT

START, AXIS, LOOP, EVENT, TIMING = 0, 1, 2, 3, 4
KIND = {START: "start", AXIS: "axis", LOOP: "loop", EVENT: "event", TIMING: "timing"}
#: what a controller's snapshot() holds, in order (grc_hil.control.base.Controller.snapshot)
DIAG = SNAPSHOT


@dataclass(frozen=True)
class AxisInfo:
    """What a consumer needs to name and judge one axis' numbers, taken once at start.

    `state_names`/`units`/`desired` describe x (desired: "ref", a control index whose
    Sat(u) is the desired value, or a constant; see grc_hil.control.spec.Kind);
    `u_names`/`u_lo`/`u_hi` the controls u_v of the law (virtual and real inputs);
    `error_state` the state whose error the metrics report; `layer_names`/`layer_lo`/
    `layer_hi` the law's integral layers (named after their law, e.g. `ui4`; none for most
    profiles), in the order of the fifth item of an AXIS record's `diag`."""

    name: str
    commands: tuple[str, ...]
    u_min: tuple[float, ...]
    u_max: tuple[float, ...]
    state_names: tuple[str, ...] = ()
    units: tuple[str, ...] = ()
    desired: tuple[Any, ...] = ()
    u_names: tuple[str, ...] = ()
    u_lo: tuple[float, ...] = ()
    u_hi: tuple[float, ...] = ()
    limits: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: name of the state whose error the metrics report (the profile's `error_state`)
    error_state: str = ""
    layer_names: tuple[str, ...] = ()
    layer_lo: tuple[float, ...] = ()
    layer_hi: tuple[float, ...] = ()

    @classmethod
    def of(cls, name: str, commands, u_min, u_max, spec=None, layers=()) -> AxisInfo:
        """From an axis' commands and limits and, when known, its ControlSpec and its
        controller's integral layers (`Controller.integral_layers`: (name, u_min, u_max) each)."""
        commands, u_min, u_max = tuple(commands), tuple(u_min), tuple(u_max)
        limits = {c: (lo, hi) for c, lo, hi in zip(commands, u_min, u_max)}
        if spec is None:
            return cls(name, commands, u_min, u_max, limits=limits)
        return cls(
            name,
            commands,
            u_min,
            u_max,
            state_names=tuple(s.name for s in spec.states),
            units=tuple(s.unit for s in spec.states),
            desired=tuple(s.desired for s in spec.states),
            u_names=tuple(f"u{c.v}" for c in spec.controls),
            u_lo=tuple(c.u_min for c in spec.controls),
            u_hi=tuple(c.u_max for c in spec.controls),
            limits=limits,
            error_state=spec.states[spec.error_state].name,
            layer_names=tuple(n for n, _, _ in layers),
            layer_lo=tuple(lo for _, lo, _ in layers),
            layer_hi=tuple(hi for _, _, hi in layers),
        )


def _l(v: Any) -> list | None:
    return list(v) if v is not None else None


def as_dicts(records: Iterable[tuple]) -> list[dict]:
    """Records as plain dicts, one per cycle (all axes of a cycle in one `cycle` dict), event
    and timing record, in order: for tests and short runs, never for the loop's thread.

    cycle: {"kind": "cycle", "k", "t" (k/rate), "stamp", "wake_latency", "timing": {"read",
    "update", "write", "publish", "total"}, "overruns", "missed", "late", "axes": {name:
    {"state", "t_ctrl", "x", "ref", "u_raw", "u": {command: value}, "clipped", "fault",
    "diagnostics": {z, chi_hat, u, u_sat[, "integral": {layer: {z, chi_hat, u, u_sat}}]}}}}
    (`integral` only for a law with integral layers, as in its `diagnostics()`)."""
    out: list[dict] = []
    infos: Sequence[AxisInfo] = ()
    period = math.nan
    cur: dict | None = None
    for r in records:
        tag = r[0]
        if tag == START:
            _, _node, rate, _off, _start, infos = r
            period = 1.0 / rate
        elif tag == AXIS:
            _, k, wake, i, k_run, state, fault, clipped, x, ref, u_raw, u, diag = r
            if cur is None or cur["k"] != k:
                cur = {"kind": "cycle", "k": k, "t": k * period, "stamp": wake, "axes": {}}
                out.append(cur)
            info = infos[i] if i < len(infos) else None
            name = info.name if info else f"axis{i}"
            running = state.value == "RUNNING"
            cur["axes"][name] = {
                "state": state.value,
                "t_ctrl": (k - k_run) * period if running else None,
                "x": _l(x),
                "ref": _l(ref),
                "u_raw": _l(u_raw),
                "u": dict(zip(info.commands, u)) if info else list(u),
                "clipped": clipped,
                "fault": fault.as_dict() if fault is not None else None,
                "diagnostics": {n: list(v) for n, v in zip(DIAG, diag)},
            }
            if len(diag) > len(DIAG) and info is not None:
                layers = zip(info.layer_names, *diag[len(DIAG)])
                cur["axes"][name]["diagnostics"]["integral"] = {
                    n: dict(zip(DIAG, vals)) for n, *vals in layers
                }
        elif tag == LOOP:
            _, k, stamp, wl, rd, up, wr, pb, tot, ovr, miss, late, drops = r
            if cur is None or cur["k"] != k:
                cur = {"kind": "cycle", "k": k, "t": k * period, "stamp": stamp, "axes": {}}
                out.append(cur)
            cur.update(
                wake_latency=wl,
                timing={"read": rd, "update": up, "write": wr, "publish": pb, "total": tot},
                overruns=ovr,
                missed=miss,
                late=late,
                sink_drops=drops,
            )
        elif tag == EVENT:
            _, stamp, level, axis, code, text = r
            out.append(
                {"kind": "event", "stamp": stamp, "level": level, "axis": axis, "code": code, "text": text}
            )
        elif tag == TIMING:
            _, stamp, status, summary, states, drops = r
            out.append(
                {
                    "kind": "timing",
                    "stamp": stamp,
                    "status": status,
                    "summary": summary,
                    "states": dict(states),
                    "sink_drops": drops,
                }
            )
    return out


# -- builders (tests, tools, simulations whose cycle is not the loop's; the loop builds its
#    tuples inline) ---------------------------------------------------------------------------
def start_record(
    axes: Sequence[AxisInfo],
    node: str = "local",
    rate_hz: float = 1000.0,
    wall_offset: float = 0.0,
    start: float = 0.0,
) -> tuple:
    return (START, node, float(rate_hz), float(wall_offset), float(start), tuple(axes))


def axis_record(
    k: int,
    wake: float,
    i: int = 0,
    *,
    state: Any = None,
    fault: Any = None,
    clipped: int = 0,
    k_run: int = 0,
    x: Sequence[float] | None = None,
    ref: Sequence[float] | None = None,
    u_raw: Sequence[float] | None = None,
    u: Sequence[float] = (),
    diag: Sequence[Sequence[Any]] = (),
) -> tuple:
    """An AXIS record; `state` defaults to RUNNING, `diag` is (z, chi_hat, u, u_sat) and,
    for integral layers, (z_I, chi_hat_I, u_I, Sat(u_I))."""
    if state is None:
        from grc_hil.runtime.safety import AxisState

        state = AxisState.RUNNING
    return (
        AXIS,
        k,
        wake,
        i,
        k_run,
        state,
        fault,
        clipped,
        None if x is None else tuple(x),
        None if ref is None else tuple(ref),
        None if u_raw is None else tuple(u_raw),
        tuple(u),
        tuple(tuple(d) for d in diag[: len(DIAG)])
        + tuple(tuple(tuple(v) for v in d) for d in diag[len(DIAG) :]),
    )


def loop_record(
    k: int,
    stamp: float,
    *,
    wake_latency: float = 0.0,
    read: float = 0.0,
    update: float = 0.0,
    write: float = 0.0,
    publish: float = 0.0,
    total: float | None = None,
    overruns: int = 0,
    missed: int = 0,
    late: int = 0,
    sink_drops: int = 0,
) -> tuple:
    tot = read + update + write + publish if total is None else total
    return (
        LOOP,
        k,
        stamp,
        wake_latency,
        read,
        update,
        write,
        publish,
        tot,
        overruns,
        missed,
        late,
        sink_drops,
    )


def event_record(stamp: float, level: str, axis: str | None, code: str, text: str) -> tuple:
    return (EVENT, stamp, level, axis, code, text)
