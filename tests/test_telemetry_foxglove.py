"""The Foxglove live view advertises the MCAP channels over the Foxglove WebSocket protocol."""

from __future__ import annotations

import base64
import json
import os
import socket
import struct
import time

import pytest

pytest.importorskip("foxglove")

from grc_hil.foxglove_ws import FoxgloveLive  # noqa: E402


def ws_connect(port: int) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port), timeout=5)
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
               f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
               f"Sec-WebSocket-Protocol: foxglove.websocket.v1, foxglove.sdk.v1\r\n\r\n").encode())
    head = b""
    while b"\r\n\r\n" not in head:
        chunk = s.recv(1)
        assert chunk, "server closed during the handshake"
        head += chunk
    assert b" 101 " in head.split(b"\r\n")[0]
    # foxglove-sdk >= 0.2x speaks foxglove.sdk.v1, older servers foxglove.websocket.v1
    assert b"foxglove.websocket.v1" in head or b"foxglove.sdk.v1" in head
    return s


def recv_exact(s, n):
    buf = b""
    while len(buf) < n:
        c = s.recv(n - len(buf))
        assert c, "connection closed"
        buf += c
    return buf


def ws_frames(s):
    while True:
        b0, b1 = recv_exact(s, 2)
        n = b1 & 0x7F
        if n == 126:
            n = struct.unpack(">H", recv_exact(s, 2))[0]
        elif n == 127:
            n = struct.unpack(">Q", recv_exact(s, 8))[0]
        yield b0 & 0x0F, recv_exact(s, n)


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
            live.offer({"kind": "state", "axis": "b", "t": i * 1e-3, "cycle": i, "x": [1.0], "x_d": [0.0], "e": [1.0]})
        live.offer({"kind": "event", "t": 0.0, "level": "info", "message": "hello", "code": "c"})
        for _ in range(200):
            if live.counters["forwarded"] == 11:
                break
            time.sleep(0.01)
        assert live.counters["forwarded"] == 11 and live.counters["errors"] == 0
        assert "/grc/b/state" in live._channels
    finally:
        live.close()
