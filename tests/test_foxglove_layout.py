"""The shipped Foxglove layout matches the channels, and the live view's WebSocket protocol
versions are the ones the README names."""

from __future__ import annotations

import base64
import json
import os
import runpy
import socket

import pytest

from grc_hil.cli import main
from grc_hil.config.daemon import load_config
from grc_hil.telemetry.schemas import LOOP, SCHEMAS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TOOL = runpy.run_path(os.path.join(ROOT, "tools", "foxglove", "layout.py"))
SHIPPED = os.path.join(ROOT, "tools", "foxglove", "grc-hil-layout.json")


def _panels(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    return _panels(node["first"]) + _panels(node["second"])


def _paths(lay) -> list[str]:
    out = []
    for pid, cfg in lay["configById"].items():
        if pid.startswith("Plot!"):
            out += [p["value"] for p in cfg["paths"]]
        elif pid.startswith("RawMessages!"):
            out.append(cfg["topicPath"])
        elif pid.startswith("RosOut!"):
            out.append(cfg["topicToRender"])
    return out


def _resolve(msg, fields: str):
    """Follow `a.b[2]` into a decoded message."""
    cur = msg
    for part in fields.replace("]", "").split("."):
        name, _, idx = part.partition("[")
        cur = cur[name]
        if idx:
            cur = cur[int(idx)]
    return cur


def test_shipped_layout_is_the_example_configs():
    cfg = load_config(os.path.join(ROOT, "systemd", "grc-hil.yaml"))
    want = TOOL["layout"]([(a.name, a.profile) for a in cfg.axes])
    with open(SHIPPED, encoding="utf-8") as f:
        shipped = json.load(f)
    assert shipped == want, (
        "regenerate: python tools/foxglove/layout.py systemd/grc-hil.yaml --out " + SHIPPED
    )
    assert sorted(_panels(shipped["layout"])) == sorted(shipped["configById"])
    topics = {p.split(".")[0] for p in _paths(shipped)}
    assert topics == {"/grc/loop", "/grc/events"} | {
        f"/grc/{a.name}/{k}" for a in cfg.axes for k in ("state", "command")
    }
    for p in _paths(shipped):  # the loop record's fields exist in its schema
        if p.startswith("/grc/loop."):
            assert p.split(".", 1)[1] in SCHEMAS[LOOP]["properties"], p


def test_every_plotted_path_resolves_in_a_logged_run(tmp_path, capsys):
    log = tmp_path / "sim.mcap"
    assert main(["sim", "pmsm_linear_eda", "--duration", "0.2", "--mcap", str(log)]) == 0
    out = tmp_path / "lay.json"
    assert TOOL["main"](["--profile", "pmsm_linear_eda", "--out", str(out)]) == 0
    lay = json.loads(out.read_text())
    from mcap.reader import make_reader

    last = {}
    with open(log, "rb") as f:
        for _, ch, m in make_reader(f).iter_messages():
            last[ch.topic] = json.loads(m.data)
    checked = 0
    for p in _paths(lay):
        topic, _, fields = p.partition(".")
        assert topic in last, (p, sorted(last))
        if fields:  # a plotted field: a number in the logged message
            v = _resolve(last[topic], fields)
            assert isinstance(v, (int, float)) and not isinstance(v, bool), (p, v)
            checked += 1
    # x, x_d of two states, four e, two commands, four chi_hat, four loop fields
    assert checked >= 18


def _handshake(port: int, offer: str) -> str:
    s = socket.create_connection(("127.0.0.1", port), timeout=10)
    try:
        key = base64.b64encode(os.urandom(16)).decode()
        s.sendall(
            (
                f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: {offer}\r\n\r\n"
            ).encode()
        )
        head = b""
        while b"\r\n\r\n" not in head:
            c = s.recv(1)
            if not c:
                break
            head += c
        return head.decode("latin-1")
    finally:
        s.close()


def test_live_view_protocol_versions_are_the_readmes():
    pytest.importorskip("foxglove")
    from grc_hil.telemetry.foxglove import FoxgloveLive

    readme = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    assert "`foxglove.sdk.v1`" in readme and "`foxglove.websocket.v1`" in readme
    live = FoxgloveLive("n1", host="127.0.0.1", port=0, axes=["a"])
    try:
        ok = _handshake(live.port, "foxglove.sdk.v1")
        assert " 101 " in ok.split("\r\n")[0] and "foxglove.sdk.v1" in ok.lower(), ok
        both = _handshake(live.port, "foxglove.websocket.v1, foxglove.sdk.v1")
        assert " 101 " in both.split("\r\n")[0] and "foxglove.sdk.v1" in both.lower(), both
        old = _handshake(live.port, "foxglove.websocket.v1")  # a client that knows only the old one
        assert " 101 " not in old.split("\r\n")[0], old
    finally:
        live.close()
