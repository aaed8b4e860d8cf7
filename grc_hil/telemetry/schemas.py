"""JSON Schemas (draft-07) of the telemetry payloads: Zenoh, MCAP and Foxglove use the same.

Payloads (`grc/<node>/...` on Zenoh, `/grc/...` in MCAP and the live view):

    grc/<node>/<axis>/state    "grc_hil.state/2"  per cycle: x, x_d, e, z keyed by state
                               name; chi_hat, u, u_sat, saturated keyed by control (u0, u1, ..);
                               state_names, units, u_names give the order;
                               error_state names the state the metrics report;
                               a law with integral layers adds each layer's z_I,
                               chi_hat_I, u_I, Sat(u_I) to z, chi_hat, u, u_sat, saturated
                               under its law's name (ui3, ui4), in integral_names' order
    grc/<node>/<axis>/command  "grc_hil.command/1" per cycle: commands written, limits,
                               saturated, u_raw (before the final limit), clipped
    grc/<node>/loop            "grc_hil.runtime.loop/1" per cycle: stage times (µs), wake
                               latency, and the loop's overruns, missed deadlines and late
                               wake-ups so far (the last message equals the run summary)
    grc/<node>/events          "grc_hil.event/1" (Zenoh); MCAP and Foxglove: foxglove.Log
    grc/<node>/status          "grc_hil.status/1" (queryable)
    grc/<node>/reset           "grc_hil.reset/1" (queryable reply)
    grc/<node>/<axis>/reference  "grc_hil.reference/1" (input)

Times: `t` is s of loop time since the loop started (nominal, k/rate for cycle k); `wall` is
the log time: Unix time in the daemon, simulated time in a simulation. Non-finite numbers
are written as JSON null (JSON has no NaN), so every number a cycle computes is declared
nullable.

Why vectors keyed by name: Foxglove's plot panel and PlotJuggler both turn an object's keys
into the path they show (`/grc/wheel/state.x.x_L`, `/grc/wheel/state/x/x_L`), while an array
becomes `x[0]`; neither labels an array from a parallel name list. The order is kept in
`state_names` and `u_names`. `state_schema(info)` also lists each axis' names as
properties, so Foxglove offers them when a path is typed.
"""

from __future__ import annotations

from typing import Any

from grc_hil.inputs.remote import REFERENCE

STATE = "grc_hil.state/2"
COMMAND = "grc_hil.command/1"
LOOP = "grc_hil.runtime.loop/1"
EVENT = "grc_hil.event/1"
STATUS = "grc_hil.status/1"
RESET = "grc_hil.reset/1"
SCHEMA_OF_KIND = {"state": STATE, "command": COMMAND, "loop": LOOP, "event": EVENT}

NUM: dict = {"type": ["number", "null"], "description": "null when not finite"}
_STRS = {"type": "array", "items": {"type": "string"}}
_COMMON = {
    "schema": {"type": "string", "description": "payload schema name and version"},
    "node": {"type": "string", "description": "daemon node name"},
    "t": {"type": "number", "description": "s of loop time since the loop started"},
    "wall": {"type": "number", "description": "log time, s: Unix time (daemon), simulated time (sim)"},
    "cycle": {"type": "integer", "description": "loop cycle counter"},
}


def _keyed(desc: str, names: tuple[str, ...] = (), item: dict = NUM) -> dict:
    out: dict[str, Any] = {"type": "object", "additionalProperties": item, "description": desc}
    if names:
        out["properties"] = {n: item for n in names}
    return out


def _schema(title: str, props: dict, required: list[str], desc: str) -> dict:
    return {
        "$schema": "http://json-schema.org/draft-07/schema#",
        "title": title,
        "description": desc,
        "type": "object",
        "properties": {**_COMMON, **props},
        "required": required,
    }


def state_schema(
    state_names: tuple[str, ...] = (), u_names: tuple[str, ...] = (), integral_names: tuple[str, ...] = ()
) -> dict:
    """The state payload's schema; with names, each axis' keys are listed as properties
    (an integral layer's name in z, chi_hat, u, u_sat and saturated)."""
    s, u, i = tuple(state_names), tuple(u_names), tuple(integral_names)
    return _schema(
        STATE,
        {
            "axis": {"type": "string"},
            "mode": {"type": "string", "description": "axis state, e.g. RUNNING, READY, FAULT"},
            "fault": {"type": ["string", "null"], "description": "code of the latched fault"},
            "t_ctrl": {**NUM, "description": "control time since entry to RUNNING, s (null otherwise)"},
            "x": _keyed("measured state x_j (units in the same order)", s),
            "x_d": _keyed("desired state x_jd (reference chain)", s),
            "e": _keyed("tracking error e_j = x_j - x_jd (eq. 20)", s),
            "z": _keyed("GRC error variables z_j (eq. 20), and z_I of each integral layer", s + i),
            "chi_hat": _keyed(
                "adaptive gains chi_hat_v (eq. 22), and chi_hat_I of each integral layer", u + i
            ),
            "u": _keyed(
                "virtual and real inputs u_v before saturation, and u_I of each integral layer", u + i
            ),
            "u_sat": _keyed("inputs after the clip Sat(u_v) (eq. 19), and Sat(u_I)", u + i),
            "saturated": _keyed("u_v (or u_I) outside its limits", u + i, {"type": "boolean"}),
            "state_names": _STRS,
            "units": _STRS,
            "u_names": _STRS,
            "integral_names": {
                **_STRS,
                "description": "the law's integral layers (README 'Readings of the paper'), "
                "keys of z, chi_hat, u, u_sat, saturated; absent when it has none",
            },
            "error_state": {
                "type": ["string", "null"],
                "description": "the state whose error the metrics report (the profile's error_state)",
            },
        },
        ["schema", "node", "axis", "t", "cycle", "wall", "mode", "x", "x_d", "e"],
        "Per-cycle state of one axis under GRC",
    )


SCHEMAS: dict[str, dict] = {
    STATE: state_schema(),
    COMMAND: _schema(
        COMMAND,
        {
            "axis": {"type": "string"},
            "commands": _keyed("real inputs written to the bus (after the final limit)"),
            "u_raw": _keyed("the controller's commands before the final limit"),
            "limits": {
                "type": "object",
                "additionalProperties": {
                    "type": "array",
                    "items": {"type": "number"},
                    "minItems": 2,
                    "maxItems": 2,
                },
                "description": "[min, max] of each command from the profile",
            },
            "saturated": _keyed("command at or beyond its limit", item={"type": "boolean"}),
            "clipped": {"type": "integer", "description": "commands the final limit clipped"},
        },
        ["schema", "node", "axis", "t", "cycle", "wall", "commands"],
        "Commands written to the bus for one axis",
    ),
    LOOP: _schema(
        LOOP,
        {
            **{
                k: {"type": "number", "description": "µs, this cycle"}
                for k in ("read_us", "update_us", "write_us", "publish_us", "total_us", "wake_us")
            },
            "overruns": {
                "type": "integer",
                "description": "cycles that ended after the next deadline, so far",
            },
            "missed": {"type": "integer", "description": "deadlines skipped after overruns, so far"},
            "late": {"type": "integer", "description": "wake-ups a period or more late, so far"},
            "drops": {
                "type": "object",
                "additionalProperties": {"type": "integer"},
                "description": "records refused because a hand-off was full (loop: all sinks)",
            },
            "telemetry": {"type": "object", "description": "this publisher's counters (Zenoh)"},
        },
        ["schema", "node", "t", "cycle", "wall", "total_us", "overruns", "missed", "late"],
        "Timing and health counters of one loop cycle",
    ),
    EVENT: _schema(
        EVENT,
        {
            "level": {"type": "string", "enum": ["debug", "info", "warning", "error", "fatal"]},
            "axis": {"type": ["string", "null"]},
            "message": {"type": "string"},
            "code": {"type": "string", "description": "stable machine-readable event code"},
        },
        ["schema", "node", "t", "wall", "level", "message", "code"],
        "An event of the daemon (mode change, fault, overrun, logging trouble, ...)",
    ),
    STATUS: {
        "$schema": "http://json-schema.org/draft-07/schema#",
        "title": STATUS,
        "type": "object",
        "properties": {
            "schema": {"type": "string"},
            "node": {"type": "string"},
            "profile": {},
            "state": {},
            "faults": {"type": "array"},
            "counters": {"type": "object"},
            "versions": {"type": "object"},
            "telemetry": {"type": "object"},
        },
        "required": ["schema", "node", "versions"],
    },
    RESET: {
        "$schema": "http://json-schema.org/draft-07/schema#",
        "title": RESET,
        "description": "the reply to a reset request on grc/<node>/reset",
        "type": "object",
        "properties": {
            "schema": {"const": RESET},
            "node": {"type": "string"},
            "axis": {
                "type": ["string", "null"],
                "description": "the axis asked for; null: every faulted axis",
            },
            "accepted": {"type": "boolean"},
            "text": {"type": "string", "description": "what happened, or why not"},
        },
        "required": ["schema", "node", "axis", "accepted", "text"],
        "additionalProperties": False,
    },
    REFERENCE: {
        "$schema": "http://json-schema.org/draft-07/schema#",
        "title": REFERENCE,
        "type": "object",
        "properties": {"schema": {"const": REFERENCE}, "value": {"type": "number"}},
        "required": ["value"],
    },
}

# foxglove.Log, as published by foxglove/schemas, for the MCAP and live `events` channels.
LOG_SCHEMA_NAME = "foxglove.Log"
FOXGLOVE_LOG_SCHEMA: dict = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
            },
            "description": "Timestamp of log message",
        },
        "level": {
            "title": "foxglove.LogLevel",
            "description": "Log level",
            "oneOf": [
                {"title": "UNKNOWN", "const": 0},
                {"title": "DEBUG", "const": 1},
                {"title": "INFO", "const": 2},
                {"title": "WARNING", "const": 3},
                {"title": "ERROR", "const": 4},
                {"title": "FATAL", "const": 5},
            ],
        },
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
}
LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}


def channel_schema(
    kind: str,
    state_names: tuple[str, ...] = (),
    u_names: tuple[str, ...] = (),
    integral_names: tuple[str, ...] = (),
) -> tuple[str, dict]:
    """(schema name, JSON Schema) of a channel: state, command, loop or events (foxglove.Log)."""
    if kind == "event":
        return LOG_SCHEMA_NAME, FOXGLOVE_LOG_SCHEMA
    if kind == "state":
        return STATE, state_schema(state_names, u_names, integral_names)
    return SCHEMA_OF_KIND[kind], SCHEMAS[SCHEMA_OF_KIND[kind]]
