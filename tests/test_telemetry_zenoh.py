"""Zenoh telemetry on loopback: publications, status queryable, liveliness, remote reference, top."""

from __future__ import annotations

import json
import socket
import time

import pytest
import zenoh

from grc_hil.cli import main
from grc_hil.inputs.remote import RemoteReference, RemoteReferenceConfig
from grc_hil.telemetry.zenoh import (
    ZenohTelemetry,
    query_status,
    zenoh_config_text,
)


def free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def wait_for(pred, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return pred()


def state(i, axis="a"):
    return {
        "kind": "state",
        "axis": axis,
        "t": i * 1e-3,
        "wall": time.time(),
        "cycle": i,
        "mode": "RUNNING",
        "x": [0.1, float("nan")],
        "x_d": [0.0, 0.0],
        "e": [0.1, 0.0],
        "z": [0.1, 0.0],
        "chi_hat": [0.2, 0.3],
        "u": [0.0, 1.0],
        "u_sat": [0.0, 1.0],
        "saturated": [False, False],
        "state_names": ["position", "velocity"],
        "units": ["m", "m/s"],
    }


@pytest.fixture
def pair():
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    ref = RemoteReference(
        RemoteReferenceConfig.from_dict(
            {"enabled": True, "min": -1, "max": 1, "max_rate": 1e9, "deadman_ms": 5000}
        )
    )
    off = RemoteReference(RemoteReferenceConfig.from_dict({}))
    tel = ZenohTelemetry(
        "n1",
        zenoh_config_text("peer", listen=[ep]),
        status=lambda: {"profile": "eda", "state": "RUNNING", "faults": [], "counters": {"cycles": 7}},
        references={"a": ref, "b": off},
    ).start()
    sub = zenoh.open(zenoh.Config.from_json5(zenoh_config_text("peer", listen=[], connect=[ep])))
    try:
        yield tel, sub, ref, off, ep
    finally:
        sub.close()
        tel.close()


def test_publications_status_and_liveliness(pair):
    tel, sub, _ref, _off, _ep = pair
    got: dict[str, list] = {}
    s = sub.declare_subscriber(
        "grc/n1/**",
        lambda smp: got.setdefault(str(smp.key_expr), []).append(json.loads(smp.payload.to_bytes())),
    )
    assert wait_for(
        lambda: [str(r.ok.key_expr) for r in sub.liveliness().get("grc/*/alive") if r.ok] == ["grc/n1/alive"]
    )
    time.sleep(0.3)  # let the subscription reach the publisher
    for i in range(50):
        assert tel.offer(state(i))
        assert tel.offer(
            {
                "kind": "command",
                "axis": "a",
                "t": i * 1e-3,
                "cycle": i,
                "commands": {"voltage": 2.0},
                "limits": {"voltage": [-24.0, 24.0]},
                "saturated": {"voltage": False},
            }
        )
    tel.offer({"kind": "loop", "t": 0.05, "cycle": 50, "total_us": 40.0, "drops": {"mcap": 0}})
    tel.offer(
        {"kind": "event", "t": 0.05, "level": "WARNING", "axis": "a", "message": "near limit", "code": "lim"}
    )
    assert wait_for(lambda: len(got.get("grc/n1/a/state", [])) == 50 and "grc/n1/events" in got)
    st = got["grc/n1/a/state"]
    assert [m["cycle"] for m in st] == list(range(50))
    assert st[0]["schema"] == "grc_hil.state/1" and st[0]["node"] == "n1" and st[0]["x"] == [0.1, None]
    assert len(got["grc/n1/a/command"]) == 50 and got["grc/n1/a/command"][0]["schema"] == "grc_hil.command/1"
    lp = got["grc/n1/loop"][0]
    assert lp["schema"] == "grc_hil.runtime.loop/1" and lp["telemetry"]["dropped"] == 0
    ev = got["grc/n1/events"][0]
    assert ev == {**ev, "schema": "grc_hil.event/1", "level": "warning", "code": "lim", "axis": "a"}
    status = query_status(sub, "n1")
    assert set(status) == {"n1"}
    body = status["n1"]
    assert (
        body["schema"] == "grc_hil.status/1"
        and body["profile"] == "eda"
        and body["counters"] == {"cycles": 7}
    )
    assert body["versions"]["grc_hil"] and body["telemetry"]["published"] >= 102
    assert body["telemetry"]["references"]["b"]["enabled"] is False
    s.undeclare()


def test_remote_reference_only_where_enabled(pair):
    _tel, sub, ref, off, _ep = pair
    time.sleep(0.3)
    sub.put("grc/n1/a/reference", b"0.5")
    sub.put("grc/n1/a/reference", b"garbage")
    sub.put("grc/n1/a/reference", b'{"schema": "grc_hil.reference/1", "value": 7}')  # huge: 3 spans out
    sub.put("grc/n1/a/reference", b'{"value": 1.2}')  # clamped to 1
    sub.put("grc/n1/b/reference", b"0.5")  # axis b is not enabled: no subscriber at all
    assert wait_for(lambda: ref.received == 4)
    assert ref.counters["accepted"] == 2 and ref.garbage == 1 and ref.huge == 1 and ref.clamped == 1
    ref.value(time.monotonic())
    assert ref.value(time.monotonic()) == 1.0
    assert off.received == 0


def test_full_ring_drops_are_counted_and_published(pair):
    _tel, _sub, _ref, _off, ep = pair
    small = ZenohTelemetry("n2", zenoh_config_text("peer", listen=[], connect=[ep]), ring_size=4)
    # not started: nothing drains, so the ring fills and the loop-side offer returns False
    assert [small.offer(state(i)) for i in range(6)] == [True] * 4 + [False] * 2
    assert small.counters["dropped"] == 2
    small.close()


def test_top_once_shows_a_snapshot(pair, capsys):
    tel, _sub, _ref, _off, ep = pair
    import threading

    stop = threading.Event()

    def produce():
        i = 0
        while not stop.is_set():
            tel.offer(state(i))
            tel.offer(
                {
                    "kind": "command",
                    "axis": "a",
                    "t": i * 1e-3,
                    "cycle": i,
                    "commands": {"voltage": 24.0},
                    "limits": {"voltage": [-24.0, 24.0]},
                    "saturated": {"voltage": True},
                }
            )
            tel.offer(
                {"kind": "loop", "t": i * 1e-3, "cycle": i, "total_us": 41.5, "overruns": 2, "missed": 1}
            )
            i += 1
            time.sleep(0.01)

    th = threading.Thread(target=produce, daemon=True)
    th.start()
    try:
        rc = main(["top", "--once", "--connect", ep, "--wait", "8"])
    finally:
        stop.set()
        th.join(5)
    out = capsys.readouterr().out
    assert rc == 0
    assert "node n1 RUNNING" in out and "axis a" in out
    assert "position" in out and "velocity" in out and "chi_hat" in out
    assert "cmd voltage" in out and "SAT" in out and "overruns 2" in out and "missed 1" in out


def test_top_needs_an_endpoint(capsys):
    assert main(["top", "--once"]) == 2
    assert "--connect" in capsys.readouterr().err
