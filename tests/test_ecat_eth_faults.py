"""Faults on a real EtherCAT segment: `grc-hil run` over soem: against `grc-hil emulate` over
ecat-eth: on a veth pair. The slave process killed (the working counter drops, the axis
faults), the daemon stalled past the slaves' sync manager watchdog (AL status code 0x001B in
the fault text), and malformed frames (dropped and counted by the slave, no fault)."""

import json
import os
import signal
import socket
import struct
import subprocess
import sys
import time

import pytest
import yaml
from rig import MAX_AGE_PERIODS, SAFETY, mcap_messages, slow_profile, wait_announced, wait_ready
from vethrig import ROOT, needs_veth, veth_pair

pytest.importorskip("pysoem")

CLI = [sys.executable, "-m", "grc_hil.cli"]
RATE = 200


#: sensors stale only after 2 s: longer than any fault a test provokes takes to be named, so
#: the bus's own diagnosis names it, however the machine's load delays the processes
PATIENT_MAX_AGE_PERIODS = 400


def faulted_run(
    tmp_path,
    slave_watchdog_ms,
    during,
    seconds=6.0,
    lost_streak=SAFETY["lost_streak"],
    max_age_periods=MAX_AGE_PERIODS,
):
    """Run the daemon against the emulator while `during(master_if, emu, run)` acts (once
    the daemon is ready: buses up, axes healthy); returns (daemon summary, error events'
    texts, emulator summary or None)."""
    prof = slow_profile(tmp_path, RATE, max_age_periods)
    with veth_pair() as (master, slave, _):
        cfg = tmp_path / "run.yaml"
        cfg.write_text(
            yaml.safe_dump(
                {
                    "node": "t",
                    "loop": {"rate_hz": RATE, "spin_s": 0.0},
                    "realtime": {"gc": "idle"},
                    "axes": [
                        {
                            "name": "wheel",
                            "profile": prof,
                            # bring-up timeouts (SDOs, states) for a loaded machine
                            "bus": f"soem:ifname={master},timeout_ms=20,state_timeout_ms=5000",
                            "safety": {"lost_streak": lost_streak},
                        }
                    ],
                }
            )
        )
        log = tmp_path / "run.mcap"
        emu = subprocess.Popen(
            CLI
            + ["emulate", prof, "--bus", f"ecat-eth:ifname={slave},watchdog_ms={slave_watchdog_ms}"]
            + ["--duration", str(seconds + 30), "--json"],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            wait_announced(emu)
            run = subprocess.Popen(
                CLI + ["run", str(cfg), "--duration", str(seconds), "--mcap", str(log), "--json"],
                cwd=ROOT,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            started = wait_ready(run)
            during(master, emu, run)
            out, err = run.communicate(timeout=seconds + 60)
            err = "".join(started) + err
        finally:
            if emu.poll() is None:
                emu.send_signal(signal.SIGTERM)
            emu_out = emu.communicate(timeout=20)[0]
    assert run.returncode == 0, err
    events = [
        e.get("message", "")
        for e in mcap_messages(log, "/grc/events")
        if e.get("level", 0) >= 3 and "overrun" not in e.get("message", "")
    ]
    emu_summary = json.loads(emu_out) if emu_out.strip() else None
    print("events:", events)
    return json.loads(out), events, emu_summary


def first_fault(events):
    return next((e for e in events if "-> FAULT:" in e), "no fault")


def wait_running(run, seconds=0.5):
    """A little RUNNING time after ready (the loop's first cycles)."""
    time.sleep(seconds)
    assert run.poll() is None, "the daemon stopped"


@needs_veth
@pytest.mark.slow
def test_slave_killed_drops_the_wkc_and_faults_the_axis(tmp_path):
    def kill_slave(master, emu, run):
        wait_running(run)
        emu.kill()

    # five cycles without a frame (20 ms receive timeout each), long before the sensors'
    # 2 s max age: the bus diagnosis, not staleness, names the fault
    summary, events, _ = faulted_run(
        tmp_path, 1000, kill_slave, lost_streak=5, max_age_periods=PATIENT_MAX_AGE_PERIODS
    )
    assert summary["faults"]["wheel"] >= 1, (summary, events)
    # no frame comes back: lost cycles (the AL states are read only if the silence goes on)
    assert "FAULT: lost_cycles: lost cycles reported in 5 consecutive cycles" in first_fault(events), events


@needs_veth
@pytest.mark.slow
def test_daemon_stalled_past_the_sm_watchdog_reports_al_status_code_0x001b(tmp_path):
    def stall_master(master, emu, run):
        wait_running(run)
        os.kill(run.pid, signal.SIGSTOP)
        time.sleep(1.0)  # > the slaves' 300 ms process data watchdog
        os.kill(run.pid, signal.SIGCONT)

    # the 1 s stall within the sensors' 2 s max age: the slave's watchdog, not staleness,
    # names the fault when the daemon goes on
    summary, events, emu_summary = faulted_run(
        tmp_path, 300, stall_master, lost_streak=1000, max_age_periods=PATIENT_MAX_AGE_PERIODS
    )
    assert summary["faults"]["wheel"] >= 1, (summary, events)
    text = " | ".join(events)
    assert "SAFE-OP + ERROR, AL status code 0x001b (sync manager watchdog)" in first_fault(events), text
    slave = emu_summary["slaves"][0]
    assert slave["watchdog_trips"] >= 1 and slave["drive_state"] in (
        "fault",
        "switch_on_disabled",
        "ready_to_switch_on",
        "switched_on",
        "operation_enabled",
    )


def corrupted_frames(dst_if):
    """Two EtherCAT frames a slave must drop: a datagram longer than its frame, and a
    frame header that claims more bytes than follow."""
    eth = b"\xff" * 6 + b"\x02\x00\x00\x00\x00\x01" + struct.pack(">H", 0x88A4)
    dg = struct.pack("<BBIHH", 12, 0x80, 0, 200, 0) + bytes(20) + b"\x00\x00"  # says 200 data bytes
    f1 = eth + struct.pack("<H", len(dg) | 0x1000) + dg
    f2 = eth + struct.pack("<H", 400 | 0x1000) + struct.pack("<BBIHH", 7, 0x81, 0, 2, 0) + bytes(4)
    with socket.socket(socket.AF_PACKET, socket.SOCK_RAW) as s:
        s.bind((dst_if, 0))
        for f in (f1, f2):
            s.send(f.ljust(60, b"\x00"))


@needs_veth
@pytest.mark.slow
def test_corrupted_datagrams_are_dropped_and_counted_without_a_fault(tmp_path):
    def corrupt(master, emu, run):
        wait_running(run)
        corrupted_frames(master)

    summary, events, emu_summary = faulted_run(tmp_path, 1000, corrupt, seconds=4.0)
    assert summary["faults"]["wheel"] == 0, events
    slave = emu_summary["slaves"][0]
    assert slave["decode_errors"] == 2 and slave["frames_dropped"] == 2, slave
