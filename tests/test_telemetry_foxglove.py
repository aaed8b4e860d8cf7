"""The Foxglove live view advertises the MCAP channels over the Foxglove WebSocket protocol."""

from __future__ import annotations

import json
import time

import pytest

pytest.importorskip("foxglove")

from wsclient import ws_connect, ws_frames

from grc_hil.runtime.records import AxisInfo, axis_record, event_record, start_record
from grc_hil.telemetry.foxglove import FoxgloveLive


def test_live_view_advertises_channels_with_schemas():
    live = FoxgloveLive("n1", port=0, axes=["ax1"])
    try:
        s = ws_connect(live.port)
        advertised = {}
        ops = []
        deadline = time.monotonic() + 10
        for opcode, data in ws_frames(s):
            if opcode == 1:
                msg = json.loads(data)
                ops.append(msg["op"])
                if msg["op"] == "advertise":
                    for ch in msg["channels"]:
                        advertised[ch["topic"]] = ch
            if {"/grc/ax1/state", "/grc/ax1/command", "/grc/loop", "/grc/events"} <= set(advertised):
                break
            assert time.monotonic() < deadline
        s.close()
    finally:
        live.close()
    assert ops[0] == "serverInfo"
    st = advertised["/grc/ax1/state"]
    assert st["encoding"] == "json" and st["schemaName"] == "grc_hil.state/2"
    assert st.get("schemaEncoding", "jsonschema") == "jsonschema"
    assert json.loads(st["schema"])["properties"]["x"]["type"] == "object"  # keyed by state name
    assert advertised["/grc/events"]["schemaName"] == "foxglove.Log"


def test_records_are_forwarded_and_new_axes_appear():
    live = FoxgloveLive("n1", port=0)
    try:
        b = AxisInfo("b", ("voltage",), (-1.0,), (1.0,), state_names=("position",), desired=("ref",))
        live.offer(start_record([b], node="n1"))
        for i in range(10):  # a state and a command message each
            live.offer(axis_record(i, i * 1e-3, x=[1.0], ref=[0.0, 0.0, 0.0], u=[0.0]))
        live.offer(event_record(0.0, "info", None, "c", "hello"))
        for _ in range(200):
            if live.counters["forwarded"] == 21:
                break
            time.sleep(0.01)
        assert live.counters["forwarded"] == 21 and live.counters["errors"] == 0
        assert "/grc/b/state" in live._channels
    finally:
        live.close()


def _advertised(port, topic, deadline_s=10.0):
    """The channel a client connecting now is advertised for `topic`."""
    s = ws_connect(port)
    try:
        deadline = time.monotonic() + deadline_s
        advertised: dict = {}
        for opcode, data in ws_frames(s):
            if opcode == 1:
                msg = json.loads(data)
                if msg["op"] == "advertise":
                    advertised.update({ch["topic"]: ch for ch in msg["channels"]})
                elif msg["op"] == "unadvertise":
                    advertised = {t: c for t, c in advertised.items() if c["id"] not in msg["channelIds"]}
            if topic in advertised:
                return advertised[topic]
            assert time.monotonic() < deadline
    finally:
        s.close()


def test_the_state_channel_names_the_axis_from_its_start_record():
    """Pre-declared before the loop starts, the state channel knows no names; the START
    record (pmsm_linear_eda's ControlSpec and GRC's integral layers) names its states,
    controls and layers, before any cycle: a live plot offers chi_hat.u0 and chi_hat.ui4."""
    from grc_hil.config.profile import load_profile
    from grc_hil.control import make_controller

    spec = load_profile("pmsm_linear_eda").control
    ctl = make_controller("grc", spec)
    info = AxisInfo.of("eda", spec.commands, *zip(*spec.command_limits), spec, ctl.integral_layers)
    live = FoxgloveLive("n1", port=0, axes=["eda"])
    try:
        before = json.loads(_advertised(live.port, "/grc/eda/state")["schema"])["properties"]
        assert "properties" not in before["chi_hat"]  # nothing known yet
        live.offer(start_record([info], node="n1"))
        for _ in range(200):
            if live._named:
                break
            time.sleep(0.01)
        ch = _advertised(live.port, "/grc/eda/state")
        props = json.loads(ch["schema"])["properties"]
        assert list(props["x"]["properties"]) == ["x_L", "xdot_L", "i_q", "i_d"]
        for field in ("chi_hat", "u", "u_sat", "saturated"):
            assert list(props[field]["properties"]) == ["u0", "u1", "u2", "u3", "ui3", "ui4"], field
        assert list(props["z"]["properties"]) == ["x_L", "xdot_L", "i_q", "i_d", "ui3", "ui4"]
        # a state message (READY: no controls' values) goes out on that channel
        live.offer(axis_record(0, 0.0, x=[0.0] * 4, ref=[0.0, 0.0, 0.0], u=[0.0, 0.0]))
        for _ in range(200):
            if live.counters["forwarded"] == 2:
                break
            time.sleep(0.01)
        assert live.counters["forwarded"] == 2 and live.counters["errors"] == 0
    finally:
        live.close()
