"""Watching `grc-hil run` on the emulator: `grc-hil top` over Zenoh, the Foxglove live view,
the MCAP file afterwards (`grc-hil report`), recovery after SIGKILL (`grc-hil recover`),
the remote reference topic of a profile that enables it (garbage, NaN, huge values and
floods ignored end to end), and logger trouble forwarded as events."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import struct
import subprocess
import time

import pytest
from rig import (
    CLI,
    ROOT,
    bus_of,
    free_port,
    mcap_messages,
    start_daemon,
    start_emulator,
    summary_of,
    wheel_profile,
    write_config,
)
from wsclient import ws_connect, ws_frames, ws_send_text


def zenoh_session(port):
    import zenoh

    from grc_hil.telemetry.zenoh import zenoh_config_text

    return zenoh.open(zenoh.Config.from_json5(zenoh_config_text("peer", [], [f"tcp/127.0.0.1:{port}"])))


def zen_telemetry(port):
    return {"zenoh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{port}"], "connect": []}}


def foxglove_first_state(port, topic="/grc/wheel/state", max_frames=5000):
    """Connect, check the advertised channels, subscribe to `topic`, return (advertised
    channels by topic, the first message's JSON payload)."""
    s = ws_connect(port)
    try:
        advertised = {}
        sub_sent = False
        for n, (opcode, data) in enumerate(ws_frames(s)):
            assert n < max_frames, "no message on the subscribed channel"
            if opcode == 1:
                msg = json.loads(data)
                if msg["op"] == "advertise":
                    for ch in msg["channels"]:
                        advertised[ch["topic"]] = ch
                if topic in advertised and not sub_sent:
                    ws_send_text(
                        s,
                        json.dumps(
                            {
                                "op": "subscribe",
                                "subscriptions": [{"id": 7, "channelId": advertised[topic]["id"]}],
                            }
                        ),
                    )
                    sub_sent = True
            elif opcode == 2 and data[0] == 0x01:  # MessageData: op, subscription id, log time, payload
                sub_id = struct.unpack("<I", data[1:5])[0]
                assert sub_id == 7
                return advertised, json.loads(data[13:])
    finally:
        s.close()


# -- daemon watched live: top, Foxglove; then report ---------------------------------------------------
@pytest.mark.slow
def test_daemon_watched_in_top_and_foxglove_then_reported(tmp_path, procs, check_mcap_schemas):
    pytest.importorskip("foxglove")
    prof = wheel_profile(tmp_path)
    port = free_port(socket.SOCK_DGRAM)
    zport = free_port()
    tel = {**zen_telemetry(zport), "foxglove": {"enabled": True, "host": "127.0.0.1", "port": 0}}
    cfg = write_config(tmp_path, prof, bus_of(port), telemetry=tel)
    start_emulator(procs, prof, port)
    log = tmp_path / "run.mcap"
    d = start_daemon(procs, cfg, log)
    line = d.wait_for("foxglove live view on ws://")
    fport = int(re.search(r"ws://127\.0\.0\.1:(\d+)", line).group(1))
    d.wait_for("ready")
    # top: one snapshot over Zenoh on loopback
    top = subprocess.run(
        CLI + ["top", "--once", "--connect", f"tcp/127.0.0.1:{zport}", "--wait", "20"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=90,
    )
    assert top.returncode == 0, top.stderr
    out = top.stdout
    assert "== node t RUNNING" in out, out  # the status queryable's state
    assert "axis wheel  mode RUNNING" in out, out
    for text in ("v_ground", "chi_hat", "cmd valve", "loop  cycle", "wake"):
        assert text in out, (text, out)
    assert re.search(r"cmd valve .*\[\s*-10,\s*10\]", out), out  # command against its limits
    # the status queryable, directly
    s = zenoh_session(zport)
    try:
        from grc_hil.telemetry.zenoh import query_status

        st = {}
        for _ in range(20):
            st = query_status(s, "t", timeout=3.0)
            if st:
                break
        body = st["t"]
        assert body["state"] == "RUNNING" and body["profile"] == {"wheel": "hda_wheel_motor"}
        assert body["faults"] == [] and "mcap" in body["counters"] and "zenoh" in body["counters"]
    finally:
        s.close()
    # Foxglove: channels advertised, a state message arrives
    channels, msg = foxglove_first_state(fport)
    assert {"/grc/wheel/state", "/grc/wheel/command", "/grc/loop", "/grc/events"} <= set(channels)
    assert msg["schema"] == "grc_hil.state/2" and msg["axis"] == "wheel" and len(msg["x"]) == 4
    assert set(msg["x"]) == set(msg["state_names"])  # keyed by state name
    # the live state channel's schema names the axis' states and controls, as the log's
    from grc_hil.config.profile import load_profile

    spec = load_profile(prof).control
    props = json.loads(channels["/grc/wheel/state"]["schema"])["properties"]
    assert list(props["x"]["properties"]) == [st.name for st in spec.states] == msg["state_names"]
    assert list(props["chi_hat"]["properties"]) == [f"u{c.v}" for c in spec.controls]
    d.stop()
    summary = summary_of(d)
    assert summary["states"]["wheel"] == "STOPPING"
    # the MCAP file afterwards
    rep = subprocess.run(
        CLI + ["report", str(log), "--out", str(tmp_path / "rep"), "--json"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert rep.returncode == 0, rep.stderr
    json.loads(rep.stdout)
    pngs = [f for f in os.listdir(tmp_path / "rep") if f.endswith(".png")]
    assert pngs and os.path.exists(tmp_path / "rep" / "summary.md"), os.listdir(tmp_path / "rep")
    states = mcap_messages(log, "/grc/wheel/state")
    assert sum(1 for s in states if s["mode"] == "RUNNING") >= 20
    # every message of the daemon's log validates against its channel's schema
    counts = check_mcap_schemas(log)
    assert {t.rsplit("/", 1)[-1] for t in counts} == {"state", "command", "loop", "events"}
    # the loop's health counters in the log are the summary's
    last = mcap_messages(log, "/grc/loop")[-1]
    t = summary["timing"]
    assert (last["overruns"], last["missed"], last["late"]) == (t["overruns"], t["missed"], t["late"])
    assert summary["sink_drops"] == 0 and counts["/grc/loop"] == t["cycles"]


@pytest.mark.slow
def test_an_overrunning_daemon_logs_the_counts_of_its_summary(tmp_path, procs, check_mcap_schemas):
    """At 10 kHz (the highest rate a profile may ask for) an ecat-udp round trip between two
    processes plus the cycle take longer than a period: the loop overruns in most cycles. The
    last `/grc/loop` message of its log carries the summary's counts."""
    rate = 10000
    prof = wheel_profile(tmp_path, rate=rate)
    port = free_port(socket.SOCK_DGRAM)
    cfg = write_config(tmp_path, prof, bus_of(port), rate=rate)
    start_emulator(procs, prof, port)
    log = tmp_path / "over.mcap"
    d = start_daemon(procs, cfg, log, seconds=2)
    out, _ = d.p.communicate(timeout=120)
    assert d.p.returncode == 0, "".join(d.lines)
    t = json.loads(out)["timing"]
    assert t["overruns"] > 100 and t["missed"] > 100, t
    counts = check_mcap_schemas(log)
    assert counts["/grc/loop"] == t["cycles"]
    last = mcap_messages(log, "/grc/loop")[-1]
    assert (last["overruns"], last["missed"], last["late"]) == (t["overruns"], t["missed"], t["late"])


# -- recovered from a killed daemon ------------------------------------------------------------------
@pytest.mark.slow
def test_mcap_of_a_sigkilled_daemon_is_recovered(tmp_path, procs):
    from mcap.reader import make_reader

    prof = wheel_profile(tmp_path)
    port = free_port(socket.SOCK_DGRAM)
    cfg = write_config(tmp_path, prof, bus_of(port), logging={"fsync": "chunk"})
    start_emulator(procs, prof, port)
    log = tmp_path / "killed.mcap"
    d = start_daemon(procs, cfg, log)
    d.wait_for("ready")
    # let several chunks complete: the file grows past a few 256 kB chunks
    for _ in range(600):
        if log.exists() and log.stat().st_size > 600_000:
            break
        time.sleep(0.05)
    assert log.stat().st_size > 600_000
    d.stop(signal.SIGKILL)
    assert d.p.returncode == -signal.SIGKILL
    with pytest.raises(Exception):  # no footer, no summary: not a complete MCAP file
        with open(log, "rb") as f:
            list(make_reader(f).iter_messages())
    out = tmp_path / "fixed.mcap"
    rec = subprocess.run(
        CLI + ["recover", str(log), "-o", str(out), "--json"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert rec.returncode == 0, rec.stderr
    json.loads(rec.stdout)
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        n = sum(1 for _ in reader.iter_messages(topics=["/grc/wheel/state"]))
    assert summary is not None and n >= 200, n
    cycles = [m["cycle"] for m in mcap_messages(out, "/grc/wheel/state")]
    assert cycles == sorted(cycles)


# -- remote reference of a profile that enables it ------------------------------------------------------
REMOTE = {
    "enabled": True,
    "min": -60.0,
    "max": 60.0,
    "max_rate": 50.0,
    "deadman_ms": 200,
    "max_msgs_per_s": 200,
}


@pytest.mark.slow
def test_remote_reference_drives_the_wheel_and_garbage_never_moves_it(tmp_path, procs):
    from grc_hil.telemetry.zenoh import query_status

    prof = wheel_profile(tmp_path, remote=REMOTE)
    port = free_port(socket.SOCK_DGRAM)
    zport = free_port()
    cfg = write_config(tmp_path, prof, bus_of(port), telemetry=zen_telemetry(zport))
    start_emulator(procs, prof, port)
    log = tmp_path / "run.mcap"
    d = start_daemon(procs, cfg, log)
    d.wait_for("remote reference on grc/t/wheel/reference")
    d.wait_for("ready")
    s = zenoh_session(zport)
    try:
        pub = s.declare_publisher("grc/t/wheel/reference")
        time.sleep(0.5)
        junk = [
            b"nan",
            b"NaN",
            b"Infinity",
            b'{"value": NaN}',
            b"\xff\xfe",
            b'"40"',
            b"true",
            b'{"value": true}',
            b'{"schema": "other/1", "value": 40}',
            b"[40]",
            b"1e300",
            b"-5000",
            b"4" * 300,
        ]
        for _ in range(20):
            for j in junk:
                pub.put(j)
            time.sleep(0.05)
        time.sleep(1.0)
        # a flood of valid values: the excess over max_msgs_per_s is counted and dropped
        for _ in range(1500):
            pub.put(b"40")
        for _ in range(150):
            pub.put(json.dumps({"schema": "grc_hil.reference/1", "value": 40.0}))
            time.sleep(0.02)
        body = {}
        for _ in range(20):
            body = query_status(s, "t", timeout=3.0).get("t", {})
            if body:
                break
        counters = body["telemetry"]["references"]["wheel"]
        pub.undeclare()
        time.sleep(3.5)  # silence: the deadman ramps the reference to the safe value 0
    finally:
        s.close()
    d.stop()
    summary_of(d)
    assert counters["garbage"] > 0 and counters["nonfinite"] > 0 and counters["huge"] > 0, counters
    assert counters["flood"] > 0 and counters["accepted"] > 0, counters
    states = [st for st in mcap_messages(log, "/grc/wheel/state") if st["mode"] == "RUNNING"]
    vref = [st["x_d"][1] for st in states]
    first = next(i for i, v in enumerate(vref) if v != 0.0)
    # nothing before the valid values moved the reference (garbage phase ≥ 1 s of cycles)
    assert first >= 200, first
    assert max(vref) == pytest.approx(40.0, abs=1e-9) and min(vref) >= 0.0
    for a, b in zip(states, states[1:]):  # slew-limited at max_rate, both ways
        # the limit runs on the monotonic clock: allow for the cycles' wake-up jitter
        dt = max((b["cycle"] - a["cycle"]) / 200, b["wall"] - a["wall"]) + 0.01
        assert abs(b["x_d"][1] - a["x_d"][1]) <= 50.0 * dt
    # the longest stretch held at 40 (a loaded machine may delay messages past the deadman
    # and break the plateau): the wheel has followed by its second half
    runs, cur = [], []
    for st in states:
        if st["x_d"][1] == 40.0:
            cur.append(st)
        elif cur:
            runs.append(cur)
            cur = []
    runs.append(cur)
    plateau = max(runs, key=len)
    assert len(plateau) >= 100, [len(r) for r in runs]
    late = plateau[len(plateau) // 2 :]
    assert abs(sum(st["x"][1] for st in late) / len(late) - 40.0) < 6.0, [len(r) for r in runs]
    assert vref[-1] == 0.0 and sum(1 for v in vref[vref.index(40.0) :] if v == 0.0) >= 100


# -- logger trouble becomes an event -------------------------------------------------------------------
@pytest.mark.slow
def test_an_mcap_log_that_becomes_unwritable_is_an_event_not_a_crash(tmp_path, procs):
    # an output path that is wrong at start is refused before the run (test_bad_inputs);
    # here the log directory disappears under a running daemon, so its next segment cannot open
    zport = free_port()
    prof = wheel_profile(tmp_path)
    cfg = write_config(tmp_path, prof, "virtual", telemetry=zen_telemetry(zport), logging={"rotate_s": 0.5})
    logs = tmp_path / "logs"
    logs.mkdir()
    d = start_daemon(procs, cfg, logs / "run.mcap")
    d.wait_for("MCAP log:")
    shutil.rmtree(logs)
    logs.write_text("no longer a directory")
    s = zenoh_session(zport)
    events = []
    try:
        from grc_hil.telemetry.zenoh import query_status

        sub = s.declare_subscriber(
            "grc/t/events", lambda smp: events.append(json.loads(smp.payload.to_bytes()))
        )
        body = {}
        for _ in range(20):
            body = query_status(s, "t", timeout=3.0).get("t", {})
            if body.get("counters", {}).get("sink_events"):
                break
            time.sleep(0.2)
        sub.undeclare()
    finally:
        s.close()
    assert d.p.poll() is None  # the loop keeps running without its log
    d.stop()
    assert d.p.returncode == 0, "".join(d.lines)
    assert body["counters"]["sink_events"] >= 1, body  # mcap.open_failed went to every output
    assert body["counters"]["mcap"]["dropped"] >= 0
    assert any("mcap.open_failed" in ln for ln in d.lines), "".join(d.lines)
