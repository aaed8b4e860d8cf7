"""Malformed files and numbers on the command line: one line, exit 2, within 10 s, no file lost.

Each case is an input that once broke that promise (a traceback, a hang or a clobbered file):
non-UTF-8 text, nesting 20,000 deep, `rate_hz: 10**400`, a `stats_window` of 10^12, an MCAP
path under /dev/full, a FIFO, /dev/zero, `rate_hz: 1e9`, and `recover` over an existing file.
Every case runs the real command in a subprocess, so a hang is a timeout and a traceback is
seen on stderr.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "profiles" / "pmsm_linear_eda.yaml"
TEXT = PROFILE.read_text(encoding="utf-8")

pytestmark = pytest.mark.slow


def grc(*args, timeout=10.0):
    return subprocess.run(
        [sys.executable, "-m", "grc_hil.cli", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,  # a hang fails the test
        stdin=subprocess.DEVNULL,
    )


def one_line_exit_2(*args) -> str:
    r = grc(*args)
    assert "Traceback" not in r.stderr, r.stderr
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    return lines[0]


def profile_with(tmp_path, old: str, new: str, name="p.yaml") -> Path:
    assert re.search(old, TEXT, re.M), old
    p = tmp_path / name
    p.write_text(re.sub(old, new, TEXT, count=1, flags=re.M), encoding="utf-8")
    return p


@pytest.fixture
def fifo(tmp_path):
    p = tmp_path / "fifo.yaml"
    os.mkfifo(p)
    return p


# -- profiles (grc-hil check) ---------------------------------------------------------------


def test_non_utf8_profile_names_the_byte(tmp_path):
    p = tmp_path / "latin1.yaml"
    p.write_bytes(TEXT.encode("utf-8").replace(b"description:", b"# caf\xe9\ndescription:", 1))
    line = one_line_exit_2("check", p)
    assert "0xe9" in line and "UTF-8" in line


def test_nesting_20000_deep(tmp_path):
    p = tmp_path / "deep.yaml"
    p.write_text("name: " + "[" * 20000 + "]" * 20000 + "\n")
    assert "nested deeper" in one_line_exit_2("check", p)


def test_rate_hz_10_pow_400(tmp_path):
    p = profile_with(tmp_path, r"^rate_hz: [0-9.e]+", "rate_hz: " + "1" + "0" * 400)
    assert "out of range" in one_line_exit_2("check", p)


def test_integer_of_5000_digits(tmp_path):
    p = profile_with(tmp_path, r"^rate_hz: [0-9.e]+", "rate_hz: " + "9" * 5000)
    assert "out of range" in one_line_exit_2("check", p)


def test_float_overflow(tmp_path):
    p = profile_with(tmp_path, r"^rate_hz: [0-9.e]+", "rate_hz: 1e400")
    assert "overflows" in one_line_exit_2("check", p)


def test_rate_hz_1e9_rejected_by_check_and_sim(tmp_path):
    p = profile_with(tmp_path, r"^rate_hz: [0-9.e]+", "rate_hz: 1e9")
    assert "rate_hz: must be within ±10000" in one_line_exit_2("check", p)
    assert "rate_hz: must be within ±10000" in one_line_exit_2("sim", p, "--bus", "inproc", "--json")


def test_many_aliases(tmp_path):
    lines = ["a0: &a0 [1, 2, 3, 4, 5, 6, 7, 8, 9]"]
    lines += [f"a{i}: &a{i} [*a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}]" for i in range(1, 100)]
    p = tmp_path / "laughs.yaml"
    p.write_text("\n".join(lines) + "\n")
    assert "more than 256 aliases" in one_line_exit_2("check", p)


def test_fifo_profile(fifo):
    assert "FIFO" in one_line_exit_2("check", fifo)


def test_dev_zero_profile():
    assert "character device" in one_line_exit_2("check", "/dev/zero")


def test_directory_profile(tmp_path):
    d = tmp_path / "d.yaml"
    d.mkdir()
    assert "is a directory, not a regular file" in one_line_exit_2("check", d)


def test_reference_file_on_dev_zero(tmp_path):
    raw = yaml.safe_load(TEXT)
    raw["reference"] = {"kind": "file", "path": "/dev/zero"}
    p = tmp_path / "ref.yaml"
    p.write_text(yaml.safe_dump(raw))
    assert "character device" in one_line_exit_2("check", p)


def test_huge_file_is_refused_unread(tmp_path):
    p = tmp_path / "big.yaml"
    with open(p, "wb") as f:
        f.truncate(64 * 1024 * 1024)  # sparse: 64 MB of zeros
    assert "larger than" in one_line_exit_2("check", p)


def test_tiny_quintic_duration(tmp_path):
    p = profile_with(tmp_path, r"^  duration: .*$", "  duration: 1e-300")
    assert "duration: must be ≥ 0.001" in one_line_exit_2("check", p)


# -- sim outputs and joystick sessions --------------------------------------------------------


def test_sim_mcap_under_dev_full():
    line = one_line_exit_2("sim", "pmsm_linear_eda", "--bus", "inproc", "--mcap", "/dev/full/x.mcap")
    assert "not a directory" in line


def test_sim_plot_checked_before_the_run(tmp_path):
    r = grc("sim", "pmsm_linear_eda", "--bus", "inproc", "--plot", tmp_path / "missing" / "p.png")
    assert r.returncode == 2 and "does not exist" in r.stderr, r.stderr
    assert r.stdout == ""  # nothing ran (a run prints its summary before it plots)
    assert "Traceback" not in r.stderr


def test_sim_joystick_fifo(fifo):
    assert "FIFO" in one_line_exit_2("sim", "hda_wheel_motor", "--bus", "inproc", "--joystick", fifo)


def _session(tmp_path, event_line: str) -> Path:
    p = tmp_path / "s.jsonl"
    head = '{"schema": "grc_hil.joystick_session/1", "axes": 1, "buttons": 0}'
    p.write_text(head + "\n" + event_line + "\n")
    return p


def test_session_deep_json(tmp_path):
    p = _session(tmp_path, '{"t": 0, "axes": ' + "[" * 20000 + "]" * 20000 + "}")
    assert "nested deeper" in one_line_exit_2("joystick", "show", p)


def test_session_huge_integer_time(tmp_path):
    p = _session(tmp_path, '{"t": 1' + "0" * 400 + ', "axes": [0]}')
    assert "t must be a number" in one_line_exit_2("joystick", "show", p)


def test_session_non_utf8(tmp_path):
    p = tmp_path / "s.jsonl"
    p.write_bytes(b'{"schema": "grc_hil.joystick_session/1", "axes": 1, "buttons": 0, "note": "\xff"}\n')
    assert "0xff" in one_line_exit_2("joystick", "show", p)


# -- the daemon config (grc-hil run) ------------------------------------------------------------


def _config(tmp_path, **extra) -> Path:
    raw = {
        "node": "t",
        "axes": [{"name": "x", "profile": str(PROFILE), "bus": "ecat-udp:host=127.0.0.1,port=9"}],
    }
    raw.update(extra)
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(raw))
    return p


def test_stats_window_10_pow_12(tmp_path):
    cfg = _config(tmp_path, loop={"stats_window": 10**12})
    assert f"{cfg}: loop.stats_window: must be ≤ 1e+06" in one_line_exit_2("run", cfg, "--duration", "1")


def test_error_window_10_pow_12(tmp_path):
    cfg = _config(tmp_path)
    raw = yaml.safe_load(cfg.read_text())
    raw["axes"][0]["safety"] = {"error_window": 10**12}
    cfg.write_text(yaml.safe_dump(raw))
    assert "safety.error_window: must be ≤ 1000000" in one_line_exit_2("run", cfg, "--duration", "1")


def test_loop_rate_hz_1e9(tmp_path):
    cfg = _config(tmp_path, loop={"rate_hz": 1e9, "spin_s": 0.0})
    assert f"{cfg}: loop.rate_hz: must be ≤ 10000" in one_line_exit_2("run", cfg, "--duration", "1")


def test_loop_number_of_wrong_type(tmp_path):
    cfg = _config(tmp_path, loop={"spin_s": "fast"})
    assert f"{cfg}: loop.spin_s: expected a number" in one_line_exit_2("run", cfg, "--duration", "1")


def test_run_log_dir_under_dev_full(tmp_path):
    cfg = _config(tmp_path)
    assert "not a directory" in one_line_exit_2("run", cfg, "--duration", "1", "--mcap", "/dev/full/logs")


def test_run_mcap_path_checked_before_buses_open(tmp_path):
    cfg = _config(tmp_path)
    line = one_line_exit_2("run", cfg, "--duration", "1", "--mcap", tmp_path / "no" / "x.mcap")
    assert "does not exist" in line


# -- recover and report -------------------------------------------------------------------------


@pytest.fixture
def small_log(tmp_path):
    from grc_hil.telemetry.mcap import McapLogger

    path = tmp_path / "run.mcap"
    log = McapLogger(path, node="n", profile_text="name: x\n")
    log.offer({"kind": "state", "axis": "a", "t": 0.0, "wall": 1.7e9, "cycle": 0, "x": [0.0], "x_d": [0.0]})
    log.close()
    return path


def test_recover_never_overwrites_without_force(small_log):
    out = small_log.with_name("run.recovered.mcap")
    out.write_bytes(b"precious")
    assert "--force" in one_line_exit_2("recover", small_log)
    assert out.read_bytes() == b"precious"
    r = grc("recover", small_log, "--force")
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:8] == b"\x89MCAP0\r\n"


def test_recover_fifo(fifo):
    assert "FIFO" in one_line_exit_2("recover", fifo, "-o", fifo.with_name("o.mcap"))


def test_report_dev_zero(tmp_path):
    assert "character device" in one_line_exit_2("report", "/dev/zero", "--out", tmp_path / "r")


# -- DBC and process-image overrides, Zenoh configs ----------------------------------------------


def test_dbc_override_fifo(fifo):
    line = one_line_exit_2("sim", "pmsm_linear_eda", "--bus", f"virtual:dbc={fifo}")
    assert "DBC file is a FIFO" in line


def test_dbc_override_not_utf8(tmp_path):
    dbc = (ROOT / "drivers" / "electric_drive.dbc").read_bytes().replace(b"Device fault", b"Ger\xe4t", 1)
    p = tmp_path / "latin1.dbc"
    p.write_bytes(dbc)
    assert "byte 0xe4" in one_line_exit_2("sim", "pmsm_linear_eda", "--bus", f"virtual:dbc={p}")


def test_process_image_on_dev_zero():
    line = one_line_exit_2("sim", "hda_wheel_motor", "--bus", "ecat-udp:image=/dev/zero")
    assert "process image file is a character device" in line


def test_zenoh_config_fifo(fifo):
    assert "Zenoh config file is a FIFO" in one_line_exit_2("top", "--zenoh-config", fifo, "--once")


def test_plant_parameter_1e300(tmp_path):
    raw = yaml.safe_load((ROOT / "profiles" / "hda_wheel_motor.yaml").read_text())
    raw["plant"] = {**raw["plant"], "params": {**(raw["plant"].get("params") or {}), "D": 1e300}}
    p = tmp_path / "wheel.yaml"
    p.write_text(yaml.safe_dump(raw))
    assert "plant.params.D: must be within ±1e+12" in one_line_exit_2("check", p)
