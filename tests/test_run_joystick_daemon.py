"""The wheel profile in `grc-hil run` on the emulator, driven by each joystick source:
a js device (a FIFO carrying js_event records), J1939 BJM1 over CAN, and the Zenoh
reference topic; `grc-hil sim --joystick`; config errors of `axes[i].reference`.

Each closed-loop test reads the MCAP log afterwards and checks that the velocity reference
x_d[1] reached the shaped stick value, that the measured ground speed followed it, and that
the deadman ramped the reference to zero (within the acceleration bound) once input stopped.
Sequencing uses sleeps; assertions are on counts and behaviour only.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time

import pytest
import yaml
from rig import (
    DEAD_BAND,
    ROOT,
    STICK,
    bus_of,
    check_followed_and_deadman,
    free_port,
    mcap_messages,
    start_daemon,
    start_emulator,
    summary_of,
    wheel_profile,
    write_config,
)

from grc_hil.cli import main

# -- helpers shared with test_run_telemetry_daemon.py -------------------------------------------


# -- js device: a FIFO carrying js_event records ---------------------------------------------------
@pytest.mark.slow
def test_wheel_follows_a_js_device_and_the_deadman_stops_it(tmp_path, procs):
    from grc_hil.inputs.jsdev import JS_EVENT_AXIS, JS_EVENT_BUTTON, JS_EVENT_INIT, encode

    fifo = tmp_path / "js0"
    os.mkfifo(fifo)
    prof = wheel_profile(tmp_path)
    port = free_port(socket.SOCK_DGRAM)
    cfg = write_config(
        tmp_path,
        prof,
        bus_of(port),
        reference={
            "kind": "joystick",
            "source": {"kind": "js", "device": str(fifo)},
            "axis": 0,
            "dead_band": DEAD_BAND,
            "deadman_ms": 200,
        },
    )
    start_emulator(procs, prof, port)
    # the writer end first (O_RDWR never blocks on a FIFO): a reader of a FIFO without a
    # writer gets EOF, which the source treats as a device gone
    w = os.open(fifo, os.O_RDWR | os.O_NONBLOCK)
    log = tmp_path / "run.mcap"
    d = start_daemon(procs, cfg, log)
    d.wait_for("ready")
    # the driver's init events (neutral), then garbage, then a deflection held
    os.write(
        w, encode(0, 0, JS_EVENT_AXIS | JS_EVENT_INIT, 0) + encode(0, 0, JS_EVENT_BUTTON | JS_EVENT_INIT, 0)
    )
    time.sleep(1.0)
    os.write(w, encode(10, 12345, 0x40, 0) + b"\x01\x02\x03")  # unknown type, then a short record
    os.write(w, b"\x04\x05\x06\x07\x08")  # completes the short record: garbage, never motion
    os.write(w, encode(20, int(STICK * 32767), JS_EVENT_AXIS, 0))
    time.sleep(3.5)
    os.close(w)  # the device goes away (EOF): the deadman ramps the reference to zero
    time.sleep(3.5)
    d.stop()
    summary_of(d)
    check_followed_and_deadman(mcap_messages(log, "/grc/wheel/state"))


# -- J1939 BJM1 over CAN (python-can virtual bus, daemon built in this process) ----------------------
@pytest.mark.slow
def test_wheel_follows_j1939_bjm1_and_the_deadman_stops_it(tmp_path, procs):
    import can

    from grc_hil.commands.run import build
    from grc_hil.config.daemon import load_config
    from grc_hil.inputs.j1939 import Bjm1Codec, can_id

    prof = wheel_profile(tmp_path)
    port = free_port(socket.SOCK_DGRAM)
    chan = f"joy-{os.getpid()}"
    cfg = write_config(
        tmp_path,
        prof,
        bus_of(port),
        reference={
            "kind": "joystick",
            "source": {"kind": "j1939", "bus": f"virtual:channel={chan}", "source_address": 0x13},
            "axis": "x",
            "dead_band": DEAD_BAND,
            "deadman_ms": 200,
        },
    )
    start_emulator(procs, prof, port)
    log = tmp_path / "run.mcap"
    daemon = build(load_config(cfg), str(log))
    loop = daemon.loop
    codec = Bjm1Codec()
    phase = {"sent": 0, "garbage": 0}

    def joystick():
        """A BJM1 sender at 50 Hz (J1939 joysticks send cyclically): neutral, deflected,
        garbage on the way, then silence; stops the loop after the deadman had time."""
        bus = can.Bus(interface="virtual", channel=chan)
        try:
            while loop.axis_state("wheel").value != "RUNNING":
                time.sleep(0.02)

            def send(x, n, raw=None):
                for _ in range(n):
                    bus.send(
                        can.Message(
                            arbitration_id=can_id(source_address=0x13),
                            data=codec.encode(x, 0.0, raw=raw),
                            is_extended_id=True,
                        )
                    )
                    phase["sent"] += 1
                    time.sleep(0.02)

            send(0.0, 50)
            # another source address and a short frame: ignored
            bus.send(
                can.Message(
                    arbitration_id=can_id(source_address=0x22), data=codec.encode(1.0), is_extended_id=True
                )
            )
            bus.send(
                can.Message(arbitration_id=can_id(source_address=0x13), data=b"\x00\x01", is_extended_id=True)
            )
            phase["garbage"] += 2
            send(STICK, 175)
            time.sleep(3.5)  # silence: stale BJM1 → deadman
        finally:
            bus.shutdown()
            loop.request_stop("test done")

    th = threading.Thread(target=joystick, daemon=True)
    th.start()
    try:
        loop.run(duration_s=90)
    finally:
        daemon.close()
        th.join(timeout=30)
    check_followed_and_deadman(mcap_messages(log, "/grc/wheel/state"))


# -- the Zenoh reference topic --------------------------------------------------------------------
@pytest.mark.slow
def test_wheel_follows_the_zenoh_reference_topic_and_the_deadman_stops_it(tmp_path, procs):
    import zenoh

    from grc_hil.telemetry.zenoh import zenoh_config_text

    prof = wheel_profile(tmp_path)
    port = free_port(socket.SOCK_DGRAM)
    zport = free_port()
    cfg = write_config(
        tmp_path,
        prof,
        bus_of(port),
        reference={
            "kind": "joystick",
            "source": {"kind": "zenoh"},
            "dead_band": DEAD_BAND,
            "deadman_ms": 200,
        },
        telemetry={"zenoh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{zport}"], "connect": []}},
    )
    start_emulator(procs, prof, port)
    log = tmp_path / "run.mcap"
    d = start_daemon(procs, cfg, log)
    d.wait_for("ready")
    s = zenoh.open(zenoh.Config.from_json5(zenoh_config_text("peer", [], [f"tcp/127.0.0.1:{zport}"])))
    try:
        pub = s.declare_publisher("grc/t/wheel/reference")

        def send(v, n):
            for _ in range(n):
                pub.put(v)
                time.sleep(0.02)

        send(json.dumps(0.0), 50)
        for junk in (b"nan", b"\xff\xfe", b'"fast"', b"NaN", b"1e300", b'{"value": true}'):
            pub.put(junk)
        send(json.dumps({"schema": "grc_hil.reference/1", "value": STICK}), 175)
        time.sleep(3.5)  # the publisher goes quiet: deadman
        pub.undeclare()
    finally:
        s.close()
    d.stop()
    summary_of(d)
    check_followed_and_deadman(mcap_messages(log, "/grc/wheel/state"))


# -- sim --joystick -----------------------------------------------------------------------------------
@pytest.mark.slow
def test_sim_replays_the_recorded_session_end_to_end(tmp_path, capsys):
    session = os.path.join(ROOT, "tests", "data", "joystick", "exp2_session.jsonl")
    log = tmp_path / "sim.mcap"
    assert (
        main(
            ["sim", "hda_wheel_motor", "--joystick", session, "--duration", "8", "--mcap", str(log), "--json"]
        )
        == 0
    )
    s = json.loads(capsys.readouterr().out)
    assert s["cycles"] == 8000 and s["error_unit"] == "cm/s"
    states = mcap_messages(log, "/grc/hda_wheel_motor/state")
    # the daemon's loop: one start-up cycle (INIT -> READY, the safe command), then RUNNING
    assert [st["mode"] for st in states] == ["READY"] + ["RUNNING"] * 8000
    vref = [st["x_d"][1] for st in states[1:]]
    assert max(abs(v) for v in vref) > 10.0  # the session moved the wheel
    assert s["rms_error"] < 5.0, s


def test_sim_joystick_malformed_file_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.jsonl"
    bad.write_text("{not json\n")
    assert main(["sim", "hda_wheel_motor", "--joystick", str(bad), "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert "bad.jsonl" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


# -- config errors -------------------------------------------------------------------------------------
def _joy(**kw):
    r = {"kind": "joystick", "source": {"kind": "js", "device": "/dev/input/js0"}}
    r.update(kw)
    return r


BAD = [
    ({"reference": "joy"}, "axes[0].reference", "expected a mapping"),
    ({"reference": {"kind": "quintic"}}, "axes[0].reference.kind", "expected 'joystick'"),
    ({"reference": _joy(colour=1)}, "axes[0].reference.colour", "unknown key"),
    ({"reference": _joy(source={"kind": "tty"})}, "axes[0].reference.source.kind", "must be one of"),
    ({"reference": _joy(source={"kind": "js"})}, "axes[0].reference.source.device", "missing device"),
    ({"reference": _joy(dead_band=0.9)}, "axes[0].reference.dead_band", "<= 0.5"),
    (
        {"reference": _joy(source={"kind": "j1939", "bus": "udp_multicast:channel=x"})},
        "axes[0].reference.source.bus",
        "not supported",
    ),
    ({"reference": _joy(source={"kind": "zenoh"})}, "axes[0].reference.source", "needs telemetry.zenoh"),
    (
        {"reference": _joy(source={"kind": "zenoh", "rate": 3}), "telemetry": {"zenoh": {"mode": "peer"}}},
        "axes[0].reference.source.rate",
        "unknown key",
    ),
    ({"telemetry": {"foxglove": {"port": "x"}}}, "telemetry.foxglove.port", "TCP port"),
    ({"telemetry": {"foxglove": {"enabled": 1}}}, "telemetry.foxglove.enabled", "true or false"),
    ({"telemetry": {"grafana": {}}}, "telemetry.grafana", "unknown key"),
]


@pytest.mark.parametrize("extra,path,msg", BAD, ids=[b[1] + ":" + b[2] for b in BAD])
def test_reference_config_errors_name_file_and_key(tmp_path, capsys, extra, path, msg):
    axis = {"name": "wheel", "profile": "hda_wheel_motor", "bus": "virtual"}
    raw = {"node": "n", "axes": [axis]}
    if "reference" in extra:
        axis["reference"] = extra.pop("reference")
    raw.update(extra)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump(raw))
    assert main(["run", str(cfg), "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert "c.yaml" in err and path in err and msg in err, err


def test_joystick_on_a_position_profile_is_refused(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(
        yaml.safe_dump(
            {
                "node": "n",
                "axes": [{"name": "a", "profile": "hda_cylinder", "bus": "virtual", "reference": _joy()}],
            }
        )
    )
    assert main(["run", str(cfg), "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert "axes[0].reference" in err and "velocity" in err, err


# -- J1939 over a real SocketCAN vcan0, the joystick a separate process -----------------------------
SENDER = r"""
import sys, time, can
from grc_hil.inputs.j1939 import Bjm1Codec, can_id
codec = Bjm1Codec()
bus = can.Bus(interface="socketcan", channel="vcan0")
print("ready", flush=True)
sys.stdin.readline()  # sends once told to: the loop runs without this start's CPU burst
def send(x, n):
    for _ in range(n):
        bus.send(can.Message(arbitration_id=can_id(source_address=0x13), data=codec.encode(x, 0.0),
                             is_extended_id=True))
        time.sleep(0.02)
send(0.0, 50)
send(float(sys.argv[1]), 175)
bus.shutdown()
"""


@pytest.mark.slow
@pytest.mark.vcan
def test_wheel_follows_a_j1939_joystick_process_on_vcan0(tmp_path, procs):
    # the rig's one-CPU guest runs closed loops at 100–250 Hz and stalls for 100–300 ms now
    # and then (README, vcan test rig): 125 Hz, where the sensor max age of MAX_AGE_PERIODS
    # periods (320 ms) is above such a stall
    rate = 125
    prof = wheel_profile(tmp_path, rate=rate)
    port = free_port(socket.SOCK_DGRAM)
    cfg = write_config(
        tmp_path,
        prof,
        bus_of(port),
        rate=rate,
        reference={
            "kind": "joystick",
            "source": {"kind": "j1939", "bus": "socketcan:channel=vcan0", "source_address": 0x13},
            "axis": "x",
            "dead_band": DEAD_BAND,
            "deadman_ms": 200,
        },
    )
    # the joystick process starts (imports, opens vcan0) before the loop does: in the rig's
    # one-CPU guest a Python start that imports python-can takes seconds of the only CPU,
    # which the daemon and the emulator would otherwise share with it mid-run (ecat-udp
    # replies later than their timeout: lost cycles, a bus-error fault that says nothing
    # about the joystick path under test)
    sender = subprocess.Popen(
        [sys.executable, "-c", SENDER, str(STICK)],
        cwd=ROOT,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert sender.stdout.readline().strip() == "ready", "the joystick process did not start"
        start_emulator(procs, prof, port)
        log = tmp_path / "run.mcap"
        d = start_daemon(procs, cfg, log)
        d.wait_for("ready")
        sender.stdin.write("go\n")
        sender.stdin.flush()
        assert sender.wait(timeout=120) == 0
    finally:
        if sender.poll() is None:
            sender.kill()
            sender.wait(timeout=10)
    time.sleep(3.5)  # the joystick process is gone: stale BJM1 → deadman
    d.stop()
    summary_of(d)
    check_followed_and_deadman(mcap_messages(log, "/grc/wheel/state"), rate=rate)
