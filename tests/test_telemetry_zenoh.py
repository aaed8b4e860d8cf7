"""Zenoh telemetry on loopback: publications, status queryable, liveliness, remote reference, top."""

from __future__ import annotations

import json
import time

import pytest
import zenoh
from rig import free_port, zenoh_matched

from grc_hil.cli import main
from grc_hil.inputs.remote import RemoteReference, RemoteReferenceConfig
from grc_hil.runtime.records import AxisInfo, axis_record, event_record, loop_record, start_record
from grc_hil.telemetry.zenoh import (
    ZenohTelemetry,
    query_status,
    zenoh_config_text,
)


def wait_for(pred, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return pred()


AX = AxisInfo(
    "a",
    ("voltage",),
    (-24.0,),
    (24.0,),
    state_names=("position", "velocity"),
    units=("m", "m/s"),
    desired=("ref", "ref"),
    u_names=("u0", "u1"),
    u_lo=(-1.0, -1.0),
    u_hi=(1.0, 1.0),
    limits={"voltage": (-24.0, 24.0)},
)


def start():
    return start_record([AX], node="n1", rate_hz=1000.0, wall_offset=time.time() - time.monotonic())


def state(i, voltage=2.0):
    """One cycle of axis a: a state and a command publication."""
    return axis_record(
        i,
        time.monotonic(),
        x=[0.1, float("nan")],
        ref=[0.0, 0.0, 0.0],
        u_raw=[voltage],
        u=[voltage],
        diag=[(0.1, 0.0), (0.2, 0.3), (0.0, 1.0), (0.0, 1.0)],
    )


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
    assert zenoh_matched(tel._session, "grc/n1/a/state")  # the subscription reaches the publisher
    assert tel.offer(start())
    for i in range(50):
        assert tel.offer(state(i))
    tel.offer(loop_record(50, time.monotonic(), total=40e-6))
    tel.offer(event_record(time.monotonic(), "WARNING", "a", "lim", "near limit"))
    assert wait_for(lambda: len(got.get("grc/n1/a/state", [])) == 50 and "grc/n1/events" in got)
    st = got["grc/n1/a/state"]
    assert [m["cycle"] for m in st] == list(range(50))
    assert st[0]["schema"] == "grc_hil.state/2" and st[0]["node"] == "n1"
    assert st[0]["x"] == {"position": 0.1, "velocity": None}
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
    assert zenoh_matched(sub, "grc/n1/a/reference")  # axis a's subscription has arrived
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
    # no consumer thread: nothing drains, so the ring fills and the loop-side offer returns False
    assert [small.offer(state(i)) for i in range(6)] == [True] * 4 + [False] * 2
    assert small.counters["dropped"] == 2
    small.close()


def test_top_once_shows_a_snapshot(pair, capsys):
    tel, _sub, _ref, _off, ep = pair
    import threading

    stop = threading.Event()

    def produce():
        i = 0
        tel.offer(start())
        while not stop.is_set():
            tel.offer(state(i, voltage=24.0))
            tel.offer(loop_record(i, time.monotonic(), total=41.5e-6, overruns=2, missed=1, late=3))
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
    assert "late 3" in out


def test_top_needs_an_endpoint(capsys):
    assert main(["top", "--once"]) == 2
    assert "--connect" in capsys.readouterr().err
