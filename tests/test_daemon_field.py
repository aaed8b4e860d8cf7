"""The daemon in the field: journal priorities on its own lines, a silent slave named in the
log, --mcap failing early and saying where the log went, --can-log over a run."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

import pytest
import yaml
from rig import free_udp_port, slow_profile

from grc_hil.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CMD = [sys.executable, "-m", "grc_hil.cli"]


def _config(tmp_path, bus, rate=200, prof=None, **extra):
    cfg = tmp_path / "run.yaml"
    body = {
        "node": "t",
        "loop": {"rate_hz": rate, "spin_s": 0.0},
        "axes": [{"name": "wheel", "profile": prof or slow_profile(tmp_path, rate), "bus": bus}],
        **extra,
    }
    cfg.write_text(yaml.safe_dump(body))
    return str(cfg)


def _env(**kw):
    env = dict(os.environ, **kw)
    env["PYTHONPATH"] = os.pathsep.join([ROOT, env.get("PYTHONPATH", "")])
    return env


@pytest.mark.slow
def test_silent_slave_is_named_once_a_second_with_journal_priority(tmp_path):
    port = free_udp_port()  # nothing listens there
    cfg = _config(tmp_path, f"ecat-udp:host=127.0.0.1,port={port},timeout_ms=1")
    out = subprocess.run(
        CMD + ["run", cfg, "--duration", "3.5"],
        capture_output=True,
        text=True,
        timeout=120,
        env=_env(JOURNAL_STREAM="8:4242"),
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    silent = [ln for ln in out.stderr.splitlines() if f"no reply from 127.0.0.1:{port}" in ln]
    assert 2 <= len(silent) <= 4, out.stderr
    assert all(ln.startswith("<4>grc-hil run: WARNING ") for ln in silent), silent
    # every line the daemon writes, logged or printed (realtime report, status), has its priority
    lines = out.stderr.splitlines() + out.stdout.splitlines()
    assert lines and all(re.match(r"^<[2-7]>", ln) for ln in lines), [ln for ln in lines if ln[:1] != "<"]
    assert any(ln.startswith("<6>grc-hil run: realtime: ") for ln in lines)


@pytest.mark.slow
def test_a_fault_is_an_error_line_with_priority_3(tmp_path):
    import queue
    import threading

    rate = 200
    prof = slow_profile(tmp_path, rate, max_age_periods=10)
    port = free_udp_port()
    bus = f"ecat-udp:host=127.0.0.1,port={port}"
    cfg = _config(tmp_path, bus, rate=rate, prof=prof)
    emu = subprocess.Popen(
        CMD + ["emulate", prof, "--bus", bus, "--duration", "60"],
        stdout=subprocess.PIPE,
        text=True,
        env=_env(),
        cwd=tmp_path,
    )
    lines: queue.Queue = queue.Queue()
    err: list[str] = []
    try:
        assert emu.stdout.readline().startswith("emulating"), "emulator did not start"
        run = subprocess.Popen(
            CMD + ["run", cfg, "--duration", "20"],
            stderr=subprocess.PIPE,
            text=True,
            env=_env(JOURNAL_STREAM="8:4242"),
            cwd=tmp_path,
        )
        threading.Thread(target=lambda: [lines.put(ln) for ln in run.stderr], daemon=True).start()
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:  # until the axis runs
            try:
                err.append(lines.get(timeout=1))
            except queue.Empty:
                continue
            if "RUNNING" in err[-1] or "ready:" in err[-1]:
                break
        else:
            pytest.fail("the daemon never got ready:\n" + "".join(err))
        emu.send_signal(signal.SIGKILL)  # the drive goes silent: stale sensors -> FAULT
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not any(ln.startswith("<3>") for ln in err):
            try:
                err.append(lines.get(timeout=1))
            except queue.Empty:
                continue
        run.send_signal(signal.SIGTERM)
        run.wait(timeout=30)
    finally:
        emu.kill()
        emu.wait(timeout=10)
    errors = [ln for ln in err if ln.startswith("<3>")]
    assert any("FAULT" in ln or "stale" in ln for ln in errors), "".join(err)


def test_mcap_in_a_missing_directory_fails_early(tmp_path, capsys):
    cfg = _config(tmp_path, "ecat-udp:host=127.0.0.1,port=1")
    t0 = time.monotonic()
    code = main(["run", cfg, "--duration", "5", "--mcap", str(tmp_path / "missing" / "x.mcap")])
    err = capsys.readouterr().err
    assert code == 2 and time.monotonic() - t0 < 5
    assert err.strip().splitlines()[-1].endswith("does not exist") and "Traceback" not in err
    assert not (tmp_path / "missing").exists()


def test_sim_mcap_missing_directory_and_where_the_log_went(tmp_path, capsys):
    assert main(["sim", "pmsm_linear_eda", "--duration", "0.1", "--mcap", "/missing/x.mcap"]) == 2
    err = capsys.readouterr().err
    (line,) = err.strip().splitlines()
    assert line.startswith("grc-hil sim: error: ") and "/missing/x.mcap" in line and "--mcap" in line
    assert line.endswith("directory /missing does not exist")
    log = tmp_path / "x.mcap"
    assert main(["sim", "pmsm_linear_eda", "--duration", "0.1", "--mcap", str(log)]) == 0
    assert f"mcap: {log}" in capsys.readouterr().out and log.stat().st_size > 0


@pytest.mark.slow
def test_run_says_where_its_logs_went_and_traces_can(tmp_path):
    """Daemon and emulator over python-can's virtual bus cannot share a process, so the
    trace of a run is checked over ecat-udp (no CAN: says so) and the MCAP line is read."""
    port = free_udp_port()
    bus = f"ecat-udp:host=127.0.0.1,port={port}"
    prof = slow_profile(tmp_path, 200)
    cfg = _config(tmp_path, bus, prof=prof)
    emu = subprocess.Popen(
        CMD + ["emulate", prof, "--bus", bus, "--duration", "30", "--quiet"],
        stdout=subprocess.PIPE,
        text=True,
        env=_env(),
        cwd=tmp_path,
    )
    try:
        log = tmp_path / "r.mcap"
        run = subprocess.run(
            CMD + ["run", cfg, "--duration", "1", "--mcap", str(log), "--can-log", str(tmp_path / "t.asc")],
            capture_output=True,
            text=True,
            timeout=60,
            env=_env(),
            cwd=tmp_path,
        )
    finally:
        emu.kill()
        emu.wait(timeout=10)
    assert run.returncode == 0, run.stderr
    assert f"grc-hil run: mcap: {log}" in run.stderr and log.stat().st_size > 0
    assert "carries no CAN frames" in run.stderr
    assert "grc-hil run: can-log: " in run.stderr and "(0 frames, 0 dropped)" in run.stderr


def test_run_can_log_traces_the_daemons_frames(tmp_path):
    """`run --can-log`: the daemon's own command frames (a virtual bus with no drive on it:
    the axis waits in INIT and writes its safe command every cycle) end up in the trace."""
    import can
    import cantools

    from grc_hil.commands import run as run_cmd
    from grc_hil.config.daemon import load_config
    from grc_hil.data import data_dir

    cfg = load_config(_config(tmp_path, f"virtual:channel=field-{os.getpid()}", prof="pmsm_linear_eda"))
    path = tmp_path / "run.log"
    daemon = run_cmd.build(cfg, can_log=str(path))
    try:
        daemon.loop.run(duration_s=0.3)
    finally:
        daemon.close()
    trace = daemon.outputs.trace_file
    assert trace.frames > 10 and trace.dropped == 0
    db = cantools.database.load_file(os.path.join(data_dir("drivers"), "electric_drive.dbc"))
    frames = list(can.LogReader(str(path)))
    assert len(frames) == trace.frames
    for msg in frames:
        values = db.decode_message(msg.arbitration_id, bytes(msg.data))
        assert values["u_q"] == 0.0 and values["u_d"] == 0.0  # the safe command


@pytest.mark.vcan
def test_run_can_log_over_vcan0_against_the_emulator(tmp_path):
    """`run --can-log t.blf` against `grc-hil emulate` over vcan0 (two processes): the
    BLF trace reads back in python-can and every frame decodes with the shipped DBC."""
    import can
    import cantools

    from grc_hil.data import data_dir

    rate = 125
    prof = slow_profile(tmp_path, rate)
    bus = "socketcan:channel=vcan0"
    cfg = _config(tmp_path, bus, rate=rate, prof=prof)
    # the emulator serves until killed below (--duration bounds an orphan); the daemon starts
    # once it has announced itself: a Python start that imports python-can takes seconds in
    # the rig's guest, and a daemon started alongside could spend its 2 s before the first
    # sensor frame
    emu = subprocess.Popen(
        CMD + ["emulate", prof, "--bus", bus, "--duration", "300"],
        stdout=subprocess.PIPE,
        text=True,
        env=_env(),
        cwd=tmp_path,
    )
    trace = tmp_path / "t.blf"
    try:
        assert emu.stdout.readline().startswith("emulating"), "emulator did not start"
        run = subprocess.run(
            CMD + ["run", cfg, "--duration", "2", "--can-log", str(trace)],
            capture_output=True,
            text=True,
            timeout=120,
            env=_env(),
            cwd=tmp_path,
        )
    finally:
        emu.kill()
        emu.wait(timeout=10)
    assert run.returncode == 0, run.stderr
    m = re.search(r"can-log: \S+ \((\d+) frames, 0 dropped\)", run.stderr)
    assert m, run.stderr
    db = cantools.database.load_file(os.path.join(data_dir("drivers"), "hydraulic_valve.dbc"))
    frames = [f for f in can.BLFReader(str(trace)) if not f.is_error_frame]
    assert len(frames) == int(m[1]) > 2 * rate
    names = set()
    for f in frames:
        names.add(db.get_message_by_frame_id(f.arbitration_id).name)
        db.decode_message(f.arbitration_id, bytes(f.data))
    # both directions (python-can marks every frame sent from this host, the emulator's
    # too, as not received on SocketCAN, so the names tell them apart here)
    assert "CMD_VALVE" in names and "HV_STATUS" in names, names


@pytest.mark.parametrize("name,msg", [("missing/t.blf", "does not exist"), ("t.xyz", "unknown trace format")])
def test_run_can_log_bad_file_fails_early(tmp_path, capsys, name, msg):
    cfg = _config(tmp_path, "ecat-udp:host=127.0.0.1,port=1")
    t0 = time.monotonic()
    assert main(["run", cfg, "--duration", "5", "--can-log", str(tmp_path / name)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert time.monotonic() - t0 < 5 and msg in err[-1] and not any("Traceback" in ln for ln in err)
