"""The Foxglove live view advertises the MCAP channels over the Foxglove WebSocket protocol."""

from __future__ import annotations

import json
import time

import pytest

pytest.importorskip("foxglove")

from wsclient import ws_connect, ws_frames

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
    assert st["encoding"] == "json" and st["schemaName"] == "grc_hil.state/1"
    assert st.get("schemaEncoding", "jsonschema") == "jsonschema"
    assert json.loads(st["schema"])["properties"]["x"]["type"] == "array"
    assert advertised["/grc/events"]["schemaName"] == "foxglove.Log"


def test_records_are_forwarded_and_new_axes_appear():
    live = FoxgloveLive("n1", port=0)
    try:
        for i in range(10):
            live.offer(
                {
                    "kind": "state",
                    "axis": "b",
                    "t": i * 1e-3,
                    "cycle": i,
                    "x": [1.0],
                    "x_d": [0.0],
                    "e": [1.0],
                }
            )
        live.offer({"kind": "event", "t": 0.0, "level": "info", "message": "hello", "code": "c"})
        for _ in range(200):
            if live.counters["forwarded"] == 11:
                break
            time.sleep(0.01)
        assert live.counters["forwarded"] == 11 and live.counters["errors"] == 0
        assert "/grc/b/state" in live._channels
    finally:
        live.close()
