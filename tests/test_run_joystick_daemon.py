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
import queue
import socket
import subprocess
import sys
import threading
import time

import pytest
import yaml

from grc_hil.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = [sys.executable, "-m", "grc_hil.cli"]
RATE = 200
V_MAX, A_MAX = 150.0, 100.0  # the wheel profile's reference limits (cm/s, cm/s²)
STICK = 0.6
DEAD_BAND = 0.05
TARGET = V_MAX * (STICK - DEAD_BAND) / (1 - DEAD_BAND)  # ≈ 86.8 cm/s


# -- helpers shared with test_run_telemetry_daemon.py -------------------------------------------
def free_port(kind=socket.SOCK_STREAM):
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


#: This shared 2-core machine stalls a process for up to ~100 ms now and then (measured in
#: 3-minute daemon runs). These tests are about the reference inputs, so the sensor max age
#: (40 periods = 200 ms), the lost-cycle streak and the emulated drive's fieldbus watchdog
#: (1 s) sit above such stalls; the stale, lost-cycle and watchdog faults themselves are
#: tested deterministically in test_safety_triggers.py, test_drive_faults_in_loop.py and
#: test_bus_ecat.py.
MAX_AGE_PERIODS = 40
SLAVE_WATCHDOG_MS = 1000
#: likewise, lost replies (20 ms timeout) in 20 consecutive cycles before a lost_cycles fault
SAFETY = {"lost_streak": 20}


def wheel_profile(tmp_path, rate=RATE, remote=None, name="wheel.yaml"):
    """The wheel profile at a rate a loaded 2-core machine sustains (max ages of
    MAX_AGE_PERIODS periods); `remote` sets reference.remote."""
    raw = yaml.safe_load(open(os.path.join(ROOT, "profiles", "hda_wheel_motor.yaml")))
    raw["rate_hz"] = rate
    for s in raw["signals"].values():
        s["max_age_ms"] = MAX_AGE_PERIODS * 1000.0 / rate
    if remote is not None:
        raw["reference"]["remote"] = remote
    path = tmp_path / name
    path.write_text(yaml.safe_dump(raw))
    return str(path)


def write_config(tmp_path, prof, bus, reference=None, telemetry=None, rate=RATE, node="t", **extra):
    axis = {"name": "wheel", "profile": prof, "bus": bus, "safety": SAFETY}
    if reference is not None:
        axis["reference"] = reference
    raw = {
        "node": node,
        "loop": {"rate_hz": rate, "spin_s": 0.0, "status_interval_s": 0.5},
        "axes": [axis],
        **extra,
    }
    if telemetry is not None:
        raw["telemetry"] = telemetry
    cfg = tmp_path / "run.yaml"
    cfg.write_text(yaml.safe_dump(raw))
    return str(cfg)


class Proc:
    """A child process whose stderr lines are collected by a thread (wait_for a line)."""

    def __init__(self, args, stdout=subprocess.PIPE):
        self.p = subprocess.Popen(args, cwd=ROOT, stdout=stdout, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._q: queue.Queue = queue.Queue()
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self):
        for line in self.p.stderr:
            self.lines.append(line)
            self._q.put(line)
        self._q.put(None)

    def wait_for(self, text, timeout=60.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                line = self._q.get(timeout=0.2)
            except queue.Empty:
                continue
            if line is None:
                break
            if text in line:
                return line
        raise AssertionError(f"no {text!r} from {self.p.args[3:5]}; stderr:\n{''.join(self.lines)}")

    def stop(self, sig=None, timeout=30):
        if self.p.poll() is None:
            if sig is None:
                self.p.terminate()
            else:
                self.p.send_signal(sig)
        try:
            self.p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait(timeout=10)
        return self.p.returncode

    def kill(self):
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(timeout=10)


@pytest.fixture
def procs():
    started: list[Proc] = []
    yield started
    for p in reversed(started):
        p.kill()


def start_emulator(procs, prof, port, seconds=90, watchdog_ms=SLAVE_WATCHDOG_MS):
    emu = subprocess.Popen(
        CLI
        + [
            "emulate",
            prof,
            "--bus",
            f"ecat-udp:host=127.0.0.1,port={port},watchdog_ms={watchdog_ms}",
            "--duration",
            str(seconds),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )

    class _E(Proc):
        def __init__(self, p):
            self.p = p

        def kill(self):
            if self.p.poll() is None:
                self.p.kill()
                self.p.wait(timeout=10)

    e = _E(emu)
    procs.append(e)
    assert emu.stdout.readline().startswith("emulating"), "emulator did not start"
    return e


def start_daemon(procs, cfg, mcap, seconds=90, extra=()):
    d = Proc(CLI + ["run", cfg, "--duration", str(seconds), "--mcap", str(mcap), "--json", *extra])
    procs.append(d)
    return d


def bus_of(port):
    return f"ecat-udp:host=127.0.0.1,port={port},timeout_ms=20"


def mcap_messages(path, topic):
    from mcap.reader import make_reader

    out = []
    with open(path, "rb") as f:
        for _s, _c, msg in make_reader(f).iter_messages(topics=[topic]):
            out.append(positional(json.loads(msg.data)))
    return out


def positional(m):
    """A state message (grc_hil.state/2: vectors keyed by name) with its vectors as lists in
    the order of state_names / u_names, as these tests index them."""
    if isinstance(m.get("x"), dict):
        for k, names in (
            ("x", "state_names"),
            ("x_d", "state_names"),
            ("e", "state_names"),
            ("z", "state_names"),
            ("chi_hat", "u_names"),
            ("u", "u_names"),
            ("u_sat", "u_names"),
            ("saturated", "u_names"),
        ):
            if isinstance(m.get(k), dict):
                m[k] = [m[k].get(n) for n in m.get(names, [])]
    return m


def check_followed_and_deadman(states, target=TARGET, rate=RATE, a_max=A_MAX):
    """From the wheel's state records: the reference reached `target` and the wheel followed
    it; after the input stopped, the reference ramped (|Δẋ_d| ≤ a_max·Δt) to exactly zero and
    the wheel stopped."""
    run = [s for s in states if s["mode"] == "RUNNING"]
    assert len(run) >= 2 * rate, (len(run), len(states))
    vref = [s["x_d"][1] for s in run]
    top = max(range(len(run)), key=lambda i: vref[i])
    assert abs(vref[top] - target) < 0.01, (vref[top], target)  # js quantises to 1/32767
    plateau = [i for i, v in enumerate(vref) if abs(v - vref[top]) < 1e-9]
    assert len(plateau) >= rate // 2, len(plateau)  # held for ≥ 0.5 s worth of cycles
    # the wheel followed: measured ground speed in the second half of the plateau
    late = plateau[len(plateau) // 2 :]
    v_meas = [run[i]["x"][1] for i in late]
    # (within 15 %: at 200 Hz on a loaded machine the spool layer chatters, see test_run_daemon)
    assert abs(sum(v_meas) / len(v_meas) - target) < 0.15 * target, (sum(v_meas) / len(v_meas), target)
    # deadman: after the plateau, ẋ_d only falls, within the acceleration bound, to zero
    after = run[plateau[-1] :]
    for a, b in zip(after, after[1:]):
        dt = (b["cycle"] - a["cycle"]) / rate
        assert b["x_d"][1] <= a["x_d"][1] + 1e-9, (a["x_d"][1], b["x_d"][1])
        assert a["x_d"][1] - b["x_d"][1] <= a_max * dt * (1 + 1e-6) + 1e-9
    zero = [s for s in after if s["x_d"][1] == 0.0]
    assert len(zero) >= rate // 2, len(zero)
    assert after[-1]["x_d"][1] == 0.0
    tail = [s["x"][1] for s in after[-rate // 2 :]]
    assert abs(sum(tail) / len(tail)) < 5.0, tail[-5:]
    return run


def summary_of(daemon):
    """The daemon's --json summary, after checking that no axis faulted (a failure shows the
    daemon's log, which says why)."""
    out, _ = daemon.p.communicate(timeout=60)
    assert daemon.p.returncode == 0, "".join(daemon.lines)
    summary = json.loads(out)
    assert not any(summary["faults"].values()), (summary["faults"], "".join(daemon.lines)[-4000:])
    return summary


# -- js device: a FIFO carrying js_event records ---------------------------------------------------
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
def test_wheel_follows_j1939_bjm1_and_the_deadman_stops_it(tmp_path, procs):
    import can

    from grc_hil.commands.run import build, close_inputs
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
    loop, _rt = build(load_config(cfg), str(log))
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
        close_inputs(loop)
        th.join(timeout=30)
    check_followed_and_deadman(mcap_messages(log, "/grc/wheel/state"))


# -- the Zenoh reference topic --------------------------------------------------------------------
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
def send(x, n):
    for _ in range(n):
        bus.send(can.Message(arbitration_id=can_id(source_address=0x13), data=codec.encode(x, 0.0),
                             is_extended_id=True))
        time.sleep(0.02)
send(0.0, 50)
send(float(sys.argv[1]), 175)
bus.shutdown()
"""


@pytest.mark.vcan
def test_wheel_follows_a_j1939_joystick_process_on_vcan0(tmp_path, procs):
    prof = wheel_profile(tmp_path)
    port = free_port(socket.SOCK_DGRAM)
    cfg = write_config(
        tmp_path,
        prof,
        bus_of(port),
        reference={
            "kind": "joystick",
            "source": {"kind": "j1939", "bus": "socketcan:channel=vcan0", "source_address": 0x13},
            "axis": "x",
            "dead_band": DEAD_BAND,
            "deadman_ms": 200,
        },
    )
    start_emulator(procs, prof, port)
    log = tmp_path / "run.mcap"
    d = start_daemon(procs, cfg, log)
    d.wait_for("ready")
    sender = subprocess.run([sys.executable, "-c", SENDER, str(STICK)], cwd=ROOT, timeout=120)
    assert sender.returncode == 0
    time.sleep(3.5)  # the joystick process is gone: stale BJM1 → deadman
    d.stop()
    summary_of(d)
    check_followed_and_deadman(mcap_messages(log, "/grc/wheel/state"))
