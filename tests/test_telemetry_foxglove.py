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
