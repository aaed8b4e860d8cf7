"""Payload encoding: valid JSON whatever the loop hands over (NaN, numpy), same with or without
orjson; messages decoded from the loop's records carry their names."""

from __future__ import annotations

import json
import math

import numpy as np

from grc_hil.runtime.records import AxisInfo, axis_record, event_record, loop_record, start_record
from grc_hil.runtime.safety import AxisState, Fault
from grc_hil.telemetry.encoding import _dumps_std, dumps, key_of, to_foxglove_log
from grc_hil.telemetry.records import Decoder
from grc_hil.telemetry.schemas import SCHEMAS, STATE


def _strict(b):
    return json.loads(b, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))


def test_nonfinite_and_numpy_become_valid_json():
    obj = {
        "x": np.array([1.0, np.nan]),
        "x_d": [float("inf"), 0.0],
        "e": [np.float64(0.5), -0.0],
        "saturated": [np.bool_(True), False],
        "chi_hat": (0.1, 0.2),
    }
    for enc in (dumps, _dumps_std):
        msg = _strict(enc(obj))
        assert msg["x"] == [1.0, None] and msg["x_d"] == [None, 0.0] and msg["e"] == [0.5, -0.0]
        assert msg["saturated"] == [True, False] and msg["chi_hat"] == [0.1, 0.2]


INFO = AxisInfo(
    "a",
    ("u_q",),
    (-10.0,),
    (10.0,),
    state_names=("x_L", "xdot_L", "i_q"),
    units=("m", "m/s", "A"),
    desired=("ref", "ref", 1),
    u_names=("u0", "u1", "u2"),
    u_lo=(-1.0, -2.0, -10.0),
    u_hi=(1.0, 2.0, 10.0),
    limits={"u_q": (-10.0, 10.0)},
)


def test_decoded_messages_carry_names_times_and_nulls():
    d = Decoder()
    msgs = d(
        [
            start_record([INFO], node="n", rate_hz=500.0, wall_offset=1000.0, start=5.0),
            axis_record(
                7,
                5.014,
                k_run=2,
                x=[0.1, math.nan, 0.5],
                ref=[0.2, 0.0, 0.0],
                u_raw=[12.0],
                u=[10.0],
                clipped=1,
                diag=[(-0.1, 0.0, 0.1), (0.5, 0.6, 0.7), (0.3, 1.5, 12.0), (0.3, 1.5, 10.0)],
            ),
            loop_record(7, 5.014, read=1e-6, overruns=3, missed=4, late=1, sink_drops=2),
            event_record(5.02, "WARNING", "a", "lim", "near limit"),
        ]
    )
    st, cmd, lp, ev = msgs
    assert [m.kind for m in msgs] == ["state", "command", "loop", "event"]
    p = _strict(st.data)
    assert p["schema"] == STATE and p["node"] == "n" and p["axis"] == "a" and p["cycle"] == 7
    assert p["t"] == 7 / 500.0 and p["t_ctrl"] == 5 / 500.0 and p["wall"] == st.wall == 1005.014
    assert p["x"] == {"x_L": 0.1, "xdot_L": None, "i_q": 0.5}
    # x_d: the reference for x_L and xdot_L, Sat(u_1) for i_q (desired = 1)
    assert p["x_d"] == {"x_L": 0.2, "xdot_L": 0.0, "i_q": 1.5}
    assert p["e"]["x_L"] == 0.1 - 0.2 and p["e"]["xdot_L"] is None and p["e"]["i_q"] == 0.5 - 1.5
    assert p["chi_hat"] == {"u0": 0.5, "u1": 0.6, "u2": 0.7}
    assert p["saturated"] == {"u0": False, "u1": False, "u2": True}
    assert p["state_names"] == ["x_L", "xdot_L", "i_q"] and p["units"] == ["m", "m/s", "A"]
    assert set(SCHEMAS[STATE]["required"]) <= set(p)
    c = _strict(cmd.data)
    assert c["commands"] == {"u_q": 10.0} and c["u_raw"] == {"u_q": 12.0} and c["clipped"] == 1
    assert c["limits"] == {"u_q": [-10.0, 10.0]} and c["saturated"] == {"u_q": True}
    lpp = _strict(lp.data)
    assert (lpp["overruns"], lpp["missed"], lpp["late"], lpp["drops"]) == (3, 4, 1, {"loop": 2})
    assert lpp["read_us"] == 1.0
    e = _strict(ev.data)
    assert e["level"] == "warning" and e["axis"] == "a" and e["message"] == "near limit"
    assert e["t"] == 5.02 - 5.0 and ev.wall == 1005.02


def test_faulted_axis_has_no_desired_state():
    d = Decoder()
    d([start_record([INFO])])
    st, _ = d(
        [
            axis_record(
                3, 0.003, state=AxisState.FAULT, fault=Fault("stale", "old", 0.0), x=[0.0, 0.0, 0.0], u=[0.0]
            )
        ]
    )
    p = st.payload
    assert p["mode"] == "FAULT" and p["fault"] == "stale" and p["t_ctrl"] is None
    assert p["x_d"] == {"x_L": None, "xdot_L": None, "i_q": None} and p["z"] == {}


def test_keys_and_log_conversion():
    assert key_of("state", "n", "a") == "grc/n/a/state"
    assert key_of("command", "n", "a") == "grc/n/a/command"
    assert key_of("loop", "n") == "grc/n/loop" and key_of("event", "n") == "grc/n/events"
    assert key_of("?", "n") is None
    log = to_foxglove_log({"level": "fatal", "message": "m", "code": "c", "axis": None}, "n", 12.9999999999)
    assert log["level"] == 5 and log["name"] == "n" and log["file"] == "c" and log["line"] == 0
    assert log["timestamp"]["sec"] == 12 and 0 <= log["timestamp"]["nsec"] <= 999_999_999


def test_renamed_axes_in_every_message():
    d = Decoder(rename={"a": "pid"})
    msgs = d(
        [
            start_record([INFO], node="n"),
            axis_record(1, 0.001, x=[0.0, 0.0, 0.0], ref=[0.0, 0.0, 0.0], u=[0.0]),
            event_record(0.001, "info", "a", "running", "a: READY -> RUNNING"),
        ]
    )
    assert [(m.kind, m.axis, m.payload["axis"]) for m in msgs] == [
        ("state", "pid", "pid"),
        ("command", "pid", "pid"),
        ("event", "pid", "pid"),
    ]
