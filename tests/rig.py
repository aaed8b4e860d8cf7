"""The multi-process test rig: `grc-hil run` and `grc-hil emulate` as child processes,
their configs and profiles at rates a loaded 2-core machine sustains, and readers of the
MCAP logs they write. Shared by the daemon tests; the `procs` fixture is in conftest.py."""

from __future__ import annotations

import json
import math
import os
import queue
import socket
import subprocess
import sys
import threading
import time

import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = [sys.executable, "-m", "grc_hil.cli"]
RATE = 200
V_MAX, A_MAX = 150.0, 100.0  # the wheel profile's reference limits (cm/s, cm/s²)
STICK = 0.6
DEAD_BAND = 0.05
TARGET = V_MAX * (STICK - DEAD_BAND) / (1 - DEAD_BAND)  # ≈ 86.8 cm/s


def free_port(kind=socket.SOCK_STREAM):
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def zenoh_matched(session, key: str, timeout: float = 10.0) -> bool:
    """True once a publisher on `key` in this Zenoh session would reach a subscriber: a
    subscription declared in another session has arrived (instead of a fixed sleep)."""
    pub = session.declare_publisher(key)
    try:
        end = time.monotonic() + timeout
        while not pub.matching_status.matching:
            if time.monotonic() > end:
                return False
            time.sleep(0.005)
        return True
    finally:
        pub.undeclare()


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
        # start-up's heap frozen, the young generation collected in the cycle's slack: with
        # the CAN stack imported (python-can loads asammdf where it is installed, as the test
        # extra does) a process holds ~10⁵ objects and a full collection takes 0.2 s on
        # these machines, more than a daemon in a pytest process that has run other tests;
        # such a pause inside a cycle faults the axis as stale, whatever the test is about
        "realtime": {"gc": "idle"},
        "axes": [axis],
        **extra,
    }
    if telemetry is not None:
        raw["telemetry"] = telemetry
    cfg = tmp_path / "run.yaml"
    cfg.write_text(yaml.safe_dump(raw))
    return str(cfg)


def wait_announced(emu: subprocess.Popen) -> None:
    """Block until a `grc-hil emulate --json` child (stderr piped, text) announces itself on
    stderr ("emulating ..."), past any log lines its imports print first."""
    assert emu.stderr is not None
    lines = []
    for line in emu.stderr:
        if line.startswith("emulating"):
            return
        lines.append(line)
    raise AssertionError("emulator did not start:\n" + "".join(lines))


def wait_ready(run: subprocess.Popen) -> list[str]:
    """Block until a `grc-hil run` child (stderr piped, text) logs that every axis is healthy
    (the loop's "ready:" line): its buses are up and its axes about to run, however long the
    start took on a loaded machine. Returns the stderr lines read."""
    lines = []
    assert run.stderr is not None
    for line in run.stderr:
        lines.append(line)
        if "ready:" in line:
            return lines
    raise AssertionError("the daemon ended before it was ready:\n" + "".join(lines))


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


def free_udp_port():
    return free_port(socket.SOCK_DGRAM)


def slow_profile(tmp_path, rate, max_age_periods=20, name="hda_wheel_motor", out="wheel.yaml"):
    """A shipped profile (the wheel's by default) at a rate a loaded 2-core machine (or the
    vcan rig) sustains, with sensor max ages of several periods."""
    raw = yaml.safe_load(open(os.path.join(ROOT, "profiles", f"{name}.yaml")))
    raw["rate_hz"] = rate
    for s in raw["signals"].values():
        s["max_age_ms"] = max_age_periods * 1000.0 / rate
    path = tmp_path / out
    path.write_text(yaml.safe_dump(raw))
    return str(path)


def mcap_states(path, axis):
    return mcap_messages(path, f"/grc/{axis}/state")


def closed_loop(
    tmp_path,
    emu_bus,
    run_bus,
    rate=200,
    seconds=4.0,
    max_age_periods=20,
    before_run=None,
    emu_args=(),
    lost_streak=3,
):
    prof = slow_profile(tmp_path, rate, max_age_periods)
    cfg = tmp_path / "run.yaml"
    cfg.write_text(
        yaml.safe_dump(
            {
                "node": "t",
                "loop": {"rate_hz": rate, "spin_s": 0.0},
                "realtime": {"gc": "idle"},
                "axes": [
                    {"name": "wheel", "profile": prof, "bus": run_bus, "safety": {"lost_streak": lost_streak}}
                ],
            }
        )
    )
    log = tmp_path / "run.mcap"
    cmd = [sys.executable, "-m", "grc_hil.cli"]
    # the emulator serves until the daemon is done (terminated below); its --duration only
    # bounds an orphan. A fixed margin over the run would not do: starting a CAN process
    # (python-can imports its file formats) takes seconds, and in the vcan rig's slow
    # one-CPU guest the daemon's start alone has taken over 10 s, after which an emulator
    # with an 8 s margin left mid-run and froze the sensors the loop was judged on
    emu = subprocess.Popen(
        cmd + ["emulate", prof, "--bus", emu_bus, "--duration", str(seconds + 600), *emu_args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        # the emulator announces itself once its bus is open
        assert emu.stdout.readline().startswith("emulating"), "emulator did not start"
        if before_run:
            before_run()
        run = subprocess.run(
            cmd + ["run", str(cfg), "--duration", str(seconds), "--mcap", str(log), "--json"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=seconds + 60,
        )
    finally:
        emu.terminate()
        emu.wait(timeout=10)
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    states = mcap_states(log, "wheel")
    summary["events"] = [
        e.get("message")
        for e in mcap_messages(log, "/grc/events")
        if e.get("level", 0) >= 3 and "overrun" not in e.get("message", "")
    ]
    return summary, states


def check_tracking(summary, states, rate, seconds, max_faults=0, statistic="rms", bound=8.0):
    """Ground-speed error (cm/s; the reference reaches 50 cm/s) over the second half of the
    RUNNING cycles: its RMS, or its median magnitude where stalls of the host make a few
    long excursions that say nothing about the controller."""
    running = [s for s in states if s["mode"] == "RUNNING"]
    # the loop closed for at least a second's worth of cycles (a loaded machine skips
    # deadlines; the count, not the timing, is the point)
    assert len(running) >= rate, (len(running), len(states), summary["events"])
    assert summary["faults"]["wheel"] <= max_faults, (summary["faults"], summary["events"])
    tail = running[len(running) // 2 :]
    ev = sorted(abs(s["e"][1]) for s in tail if s["e"][1] is not None)
    rms = math.sqrt(sum(e * e for e in ev) / len(ev))
    median = ev[len(ev) // 2]
    print(f"ground-speed error over {len(ev)} cycles: RMS {rms:.2f}, median {median:.2f} cm/s")
    value = rms if statistic == "rms" else median
    assert value < bound, (statistic, value, rms, median)


def errors(printed: str) -> tuple[float, float]:
    """RMS and median ground-speed error from check_tracking's line."""
    line = printed.split("ground-speed error over ")[1]
    return float(line.split("RMS ")[1].split(",")[0]), float(line.split("median ")[1].split(" ")[0])
