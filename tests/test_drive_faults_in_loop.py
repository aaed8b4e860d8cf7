"""A drive's own fault reaches the safety supervisor.

EtherCAT (CiA 402): the loop over a real ecat-udp master and an emulated slave (thread
mode, 127.0.0.1).

* while the drive is being enabled, the axis waits in INIT (``drive_disabled``);
* a drive fault (the slave's fieldbus watchdog, an injected fault) latches ``device_fault``
  with the drive's error code in the cycle whose reply carries it — the axis does not stay RUNNING
  while the drive ignores its commands;
* a drive that leaves Operation enabled on its own (quick stop done, STO) latches
  ``drive_disabled``;
* a reset request asks the drive for a fault reset and waits for it to be enabled again;
  a drive that cannot recover gets the reset refused, with the reason.

CAN: the DBC's GrcFault signal (``fault_code``) carries the device's fault code over python-can's
virtual bus; the emulator reports its command timeout there.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import time

import pytest
from fakes import Driver, FakeController, make_axis

from grc_hil.bus import cia402, drivers_dir, open_bus
from grc_hil.bus.ecat import EcatUdpBus, EcatUdpSlave
from grc_hil.bus.image import load_image
from grc_hil.runtime.clock import FakeClock
from grc_hil.runtime.handoff import ListSink
from grc_hil.runtime.loop import Loop, LoopConfig

SENSORS = {"position": 0.01, "velocity": 0.0}


class Rig(Driver):
    """Loop (fake clock, 1 kHz) ↔ EcatUdpBus ↔ UDP ↔ EcatUdpSlave (its own thread)."""

    def __init__(self, reset_wait_s=1.0, watchdog_ms=60_000):
        img = load_image(os.path.join(drivers_dir(), "cia402_drive.yaml"))
        self.dev = EcatUdpSlave(img, port=0, watchdog_ms=watchdog_ms)
        self.dev.write_sensors(SENSORS, 0.0)
        self.dev.start()
        self.bus = EcatUdpBus(img, port=self.dev.address[1], timeout_ms=500)
        self.ctl = FakeController()
        self.ctl.output = [3.0]
        super().__init__(
            [make_axis("d", bus=self.bus, controller=self.ctl, safe=0.0, max_age=1.0)],
            reset_wait_s=reset_wait_s,
        )

    def column(self, key):
        return [r["axes"]["d"][key] for r in self.sink.of("cycle")]

    def events(self, code):
        return [e for e in self.sink.of("event") if e["code"] == code]

    def close(self):
        self.bus.close()
        self.dev.close()


@pytest.fixture
def rig():
    made = []

    def make(**kw):
        r = Rig(**kw)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def _applied(rig):
    return rig.dev.read_commands(time.monotonic())["voltage"].value


def _at(r, n, fn):
    """Run fn at the idle time after cycle n (one loop.run: it ends in STOPPING)."""
    r.hooks[n] = fn


def test_axis_waits_in_init_until_the_drive_is_enabled_then_runs(rig):
    r = rig()
    seen = {}
    _at(r, 39, lambda: seen.__setitem__("applied", _applied(r)))
    r.run(40)
    states = r.column("state")
    assert states[0] == "INIT"  # first exchange: drive Switch on disabled
    assert "RUNNING" in states
    assert states.index("RUNNING") >= 3  # disabled -> ready -> switched on -> enabled
    assert "FAULT" not in states
    assert r.dev.sm.state == cia402.OPERATION_ENABLED
    assert seen["applied"] == pytest.approx(3.0)  # the controller's command reaches the drive


def _trip_watchdog(r):
    r.dev.watchdog = 0.02
    r.dev.check_watchdog(time.monotonic())  # arms on the last frame...
    time.sleep(0.05)
    r.dev.check_watchdog(time.monotonic())  # ...and 50 ms without one trips it
    r.dev.watchdog = 60.0


@pytest.mark.parametrize("how", ["watchdog", "injected"])
def test_a_drive_fault_latches_device_fault_with_the_error_code(rig, how):
    r = rig()
    code = cia402.ERR_FIELDBUS if how == "watchdog" else 0x2310
    _at(r, 30, (lambda: _trip_watchdog(r)) if how == "watchdog" else (lambda: r.dev.inject_fault(code)))
    r.run(40)
    states = r.column("state")
    assert states[29] == "RUNNING"
    # the reply in flight was made before the fault: the next exchange carries it
    assert states[31] == "FAULT"
    assert set(states[31:]) == {"FAULT"}  # latched: the drive stays faulted
    f = r.loop.axis_fault("d")
    assert f.code == "device_fault" and f"{code:#06x}" in f.text, f
    assert r.bus.health.extra["drive_state"] == cia402.FAULT


def test_a_drive_that_switches_itself_off_latches_drive_disabled(rig):
    r = rig()

    def switched_off():
        with r.dev._lock:  # its quick stop ramp done (option code 2), or its STO input
            r.dev.sm.state = cia402.SWITCH_ON_DISABLED

    _at(r, 30, switched_off)
    r.run(40)
    states = r.column("state")
    assert states[29] == "RUNNING" and states[31] == "FAULT"
    assert set(states[31:]) == {"FAULT"}  # even though the master enables it again
    f = r.loop.axis_fault("d")
    assert f.code == "drive_disabled" and cia402.SWITCH_ON_DISABLED in f.text, f


def test_reset_asks_the_drive_for_a_fault_reset_and_waits_for_it(rig):
    r = rig()
    seen = {}
    _at(r, 30, lambda: r.dev.inject_fault(0x2310))
    _at(r, 40, lambda: seen.__setitem__("fut", r.loop.request_reset("d")))
    _at(r, 79, lambda: seen.__setitem__("applied", _applied(r)))
    r.run(80)
    ok, text = seen["fut"].result(timeout=0)
    assert ok, text
    states = r.column("state")
    assert set(states[31:41]) == {"FAULT"}
    assert states[-1] == "RUNNING"
    assert r.events("device_reset")  # the loop asked the drive
    assert seen["applied"] == pytest.approx(3.0)


def test_reset_is_refused_with_the_reason_when_the_drive_stays_faulted(rig):
    r = rig(reset_wait_s=0.02)  # 20 cycles of the fake 1 kHz clock
    seen = {}

    def broken_for_good():
        orig = r.dev.sm.process

        def process(cw):  # re-enters Fault after every reset
            orig(cw)
            if r.dev.sm.state not in (cia402.FAULT, cia402.FAULT_REACTION):
                r.dev.sm.fault(0x2310)

        r.dev.sm.process = process
        r.dev.inject_fault(0x2310)

    _at(r, 30, broken_for_good)
    _at(r, 40, lambda: seen.__setitem__("fut", r.loop.request_reset("d")))
    _at(r, 99, lambda: seen.__setitem__("applied", _applied(r)))
    r.run(100)
    ok, text = seen["fut"].result(timeout=0)
    assert not ok
    assert "reset refused" in text and "0x2310" in text, text
    assert set(r.column("state")[31:]) == {"FAULT"}
    assert seen["applied"] == 0.0  # safe output all along


# -- CAN: the GrcFault signal ------------------------------------------------------------------
_ch = itertools.count()


def _can_pair(kind="hydraulic_valve"):
    spec = f"virtual:channel=test-fault-{os.getpid()}-{next(_ch)}"
    dev = open_bus(spec, kind, "device")
    return open_bus(spec, kind, "controller"), dev


@pytest.mark.parametrize("kind", ["electric_drive", "hydraulic_valve", "pneumatic_valve"])
def test_can_fault_code_sets_and_clears_drive_fault(kind):
    bus, dev = _can_pair(kind)
    try:
        assert dev.fault_signals == ("fault_code",)
        dev.write_sensors({"position": 0.1}, 0.0)  # fault_code not given: sent as 0
        bus.read(0.0)
        assert bus.read(0.0)["fault_code"].value == 0
        assert not bus.health.extra.get("drive_fault")
        dev.write_sensors({"position": 0.1, "fault_code": 0x2310}, 1.0)
        bus.read(1.0)
        assert bus.health.extra["drive_fault"] == "fault_code 0x2310"
        dev.write_sensors({"position": 0.1, "fault_code": float("nan")}, 2.0)  # not available
        bus.read(2.0)
        assert bus.health.extra["drive_fault"] == "fault_code 0x2310"  # kept
        dev.write_sensors({"position": 0.1, "fault_code": 0}, 3.0)
        bus.read(3.0)
        assert bus.health.extra["drive_fault"] == 0
    finally:
        bus.close()
        dev.close()


def test_emulator_reports_its_command_timeout_as_a_fault_code_after_commands_came():
    from grc_hil.emulation.emulator import ERR_COMMAND_TIMEOUT, Emulator

    class Still:  # a plant that does nothing
        def step(self, u, dt):
            self.u = u

        def measure(self):
            return {"position": 0.0, "velocity": 0.0}

    bus, dev = _can_pair()
    try:
        emu = Emulator(Still(), dev, {"valve": 0.0}, period=0.01, watchdog_s=0.05)
        emu.cycle(0.0)  # no command yet: not a timeout
        bus.read(0.0)
        assert bus.health.extra.get("drive_fault", 0) == 0
        bus.write({"valve": 1.0}, 0.01)
        emu.cycle(0.01)
        bus.read(0.01)
        assert emu.applied == {"valve": 1.0} and bus.health.extra.get("drive_fault", 0) == 0
        emu.cycle(0.2)  # 190 ms without a command
        bus.read(0.2)
        assert emu.applied == {"valve": 0.0}
        assert bus.health.extra["drive_fault"] == f"fault_code {ERR_COMMAND_TIMEOUT:#06x}"
        bus.write({"valve": 1.0}, 0.21)
        emu.cycle(0.21)
        bus.read(0.21)
        assert bus.health.extra["drive_fault"] == 0  # the device recovered by itself
    finally:
        bus.close()
        dev.close()


def test_a_can_device_fault_latches_the_axis_in_the_loop():
    bus, dev = _can_pair()
    seen = {}
    try:
        ctl = FakeController()
        ctl.output = [2.0]
        axis = dataclasses.replace(
            make_axis("v", bus=bus, controller=ctl, max_age=1.0), commands=["valve"], safe={"valve": 0.0}
        )
        sink = ListSink()
        n = [0]

        def hook(_deadline):
            n[0] += 1
            code = 0x2310 if n[0] >= 20 else 0
            dev.write_sensors({"position": 0.0, "velocity": 0.0, "fault_code": code}, 0.0)
            if n[0] == 30:
                seen["valve"] = dev.read_commands(0.0)["valve"].value

        hook(None)
        n[0] = 0
        loop = Loop(
            [axis],
            LoopConfig(rate_hz=1000.0, spin_s=0.0),
            clock=FakeClock(start=1.0),
            sinks=[sink],
            idle_hooks=[hook],
        )
        loop.run(max_cycles=30)
        states = [r["axes"]["v"]["state"] for r in sink.of("cycle")]
        assert states[19] == "RUNNING" and states[20] == "FAULT", states
        assert set(states[20:]) == {"FAULT"}
        f = loop.axis_fault("v")
        assert f.code == "device_fault" and "0x2310" in f.text, f
        assert seen["valve"] == 0.0  # the safe command since the fault
    finally:
        bus.close()
        dev.close()


# -- two processes: the daemon stalls past the drive's watchdog ---------------------------------
@pytest.mark.slow
def test_a_stalled_daemon_faults_and_a_reset_brings_the_drive_back(tmp_path, procs):
    """`grc-hil run` against `grc-hil emulate` over ecat-udp; the daemon is stopped (SIGSTOP)
    for 400 ms, four times the drive's 100 ms fieldbus watchdog. The daemon must fault
    rather than run on: the reply it finds is 400 ms old (stale) and the drive is in Fault
    with 0x8130, holding its safe output. SIGUSR1 then resets the drive (CiA 402 fault
    reset) and the axis, and the wheel runs again."""
    import signal
    import socket

    from rig import (
        bus_of,
        free_port,
        mcap_messages,
        start_daemon,
        start_emulator,
        wheel_profile,
        write_config,
    )

    prof = wheel_profile(tmp_path)
    port = free_port(socket.SOCK_DGRAM)
    cfg = write_config(tmp_path, prof, bus_of(port))
    start_emulator(procs, prof, port, watchdog_ms=100)
    log = tmp_path / "run.mcap"
    d = start_daemon(procs, cfg, log, seconds=30)
    d.wait_for("ready")
    time.sleep(1.0)
    d.p.send_signal(signal.SIGSTOP)
    time.sleep(0.4)
    d.p.send_signal(signal.SIGCONT)
    d.wait_for("-> FAULT")
    time.sleep(0.3)
    d.p.send_signal(signal.SIGUSR1)
    d.wait_for("FAULT -> READY")
    time.sleep(1.0)
    d.stop()
    d.p.communicate(timeout=60)
    assert d.p.returncode == 0, "".join(d.lines)
    text = "".join(d.lines)
    assert "0x8130" in text, text[-3000:]  # the drive's fieldbus watchdog code
    assert "asking the device to clear its fault" in text, text[-3000:]
    modes = [s["mode"] for s in mcap_messages(log, "/grc/wheel/state")]
    first_fault = modes.index("FAULT")
    assert "RUNNING" in modes[:first_fault]
    assert modes[first_fault:].count("RUNNING") >= 100  # running again after the reset


@pytest.mark.slow
def test_a_drive_left_in_fault_by_a_previous_run_latches_at_start_until_reset(tmp_path, procs):
    """The service restarts against a drive whose fieldbus watchdog tripped when the last
    daemon stopped: the fault is not reset behind the operator's back. The axis latches
    device_fault at start, and SIGUSR1 (after checking the drive) resets drive and axis."""
    import signal
    import socket

    from rig import (
        bus_of,
        free_port,
        mcap_messages,
        start_daemon,
        start_emulator,
        wheel_profile,
        write_config,
    )

    prof = wheel_profile(tmp_path)
    port = free_port(socket.SOCK_DGRAM)
    cfg = write_config(tmp_path, prof, bus_of(port))
    start_emulator(procs, prof, port, watchdog_ms=100)
    first = start_daemon(procs, cfg, tmp_path / "first.mcap", seconds=1.5)
    first.wait_for("ready")
    first.p.communicate(timeout=60)
    assert first.p.returncode == 0, "".join(first.lines)
    time.sleep(0.5)  # > 100 ms: the drive's watchdog trips
    log = tmp_path / "second.mcap"
    d = start_daemon(procs, cfg, log, seconds=30)
    line = d.wait_for("-> FAULT")
    assert "INIT -> FAULT: device_fault" in line and "0x8130" in line, line
    time.sleep(0.5)
    assert d.p.poll() is None  # latched, and the loop goes on
    d.p.send_signal(signal.SIGUSR1)
    d.wait_for("FAULT -> READY")
    d.wait_for("ready")
    time.sleep(1.0)
    d.stop()
    d.p.communicate(timeout=60)
    assert d.p.returncode == 0, "".join(d.lines)
    modes = [s["mode"] for s in mcap_messages(log, "/grc/wheel/state")]
    assert "RUNNING" not in modes[: modes.index("FAULT")]
    assert modes[modes.index("FAULT") :].count("RUNNING") >= 100
