"""systemd units verify clean, the example config fits the loop's settings.

`systemd-analyze verify` checks that ExecStart= binaries exist and are executable. The units
name the installed path /usr/local/bin/grc-hil; the test copies each unit to a temporary
directory with that path replaced by the grc-hil actually installed here (`shutil.which`),
or, when the package is not installed as a command, by an executable stub in the temporary
directory. Nothing else in the unit is changed.
"""

from __future__ import annotations

import configparser
import os
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from grc_hil.runtime.loop import LoopConfig
from grc_hil.runtime.rt import RTConfig
from grc_hil.runtime.safety import SafetyConfig

UNITS = Path(__file__).resolve().parent.parent / "systemd"
INSTALLED = "/usr/local/bin/grc-hil"
ANALYZE = shutil.which("systemd-analyze")


def _binary(tmp_path: Path) -> str:
    exe = shutil.which("grc-hil")
    if exe:
        return os.path.realpath(exe)
    stub = tmp_path / "grc-hil"
    stub.write_text("#!/bin/sh\nexit 0\n")
    stub.chmod(0o755)
    return str(stub)


@pytest.mark.slow
@pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze not installed (Debian: apt-get install systemd)")
@pytest.mark.parametrize("unit", ["grc-hil.service", "grc-hil-emulator.service"])
def test_unit_verifies_clean(tmp_path, unit):
    text = (UNITS / unit).read_text()
    assert INSTALLED in text
    (tmp_path / unit).write_text(text.replace(INSTALLED, _binary(tmp_path)))
    env = dict(os.environ, SYSTEMD_LOG_COLOR="0", SYSTEMD_PAGER="")
    out = subprocess.run(
        [ANALYZE, "verify", "--man=no", str(tmp_path / unit)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        cwd=tmp_path,
    )
    assert out.stdout == "" and out.stderr == "", out.stdout + out.stderr
    assert out.returncode == 0


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("systemd-sysusers") is None, reason="systemd-sysusers missing")
def test_sysusers_creates_the_service_user(tmp_path):
    out = subprocess.run(
        ["systemd-sysusers", "--dry-run", f"--root={tmp_path}", str(UNITS / "grc-hil.sysusers.conf")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert "Creating user 'grc-hil'" in out.stdout + out.stderr


def _service(unit: str) -> dict[str, str]:
    cp = configparser.ConfigParser(strict=False, interpolation=None, delimiters=("=",))
    cp.optionxform = str
    cp.read(UNITS / unit)
    return dict(cp["Service"])


def test_service_contract():
    s = _service("grc-hil.service")
    assert s["Type"] == "notify"
    assert s["ExecStart"] == f"{INSTALLED} run /etc/grc-hil/grc-hil.yaml"
    assert s["Restart"] == "on-failure" and s["WatchdogSec"]
    assert s["CPUSchedulingPolicy"] == "fifo" and s["LimitMEMLOCK"] == "infinity"
    assert "LimitRTPRIO" in s
    caps = {"CAP_SYS_NICE", "CAP_IPC_LOCK", "CAP_NET_RAW"}
    assert set(s["AmbientCapabilities"].split()) == caps
    assert set(s["CapabilityBoundingSet"].split()) == caps
    assert s["User"] == "grc-hil" and s["ProtectSystem"] == "strict"
    assert s["ReadWritePaths"] == "/var/log/grc-hil" and s["NoNewPrivileges"] == "yes"
    assert {"AF_CAN", "AF_UNIX", "AF_INET", "AF_PACKET"} <= set(s["RestrictAddressFamilies"].split())
    assert "#CPUAffinity=" in (UNITS / "grc-hil.service").read_text()
    e = _service("grc-hil-emulator.service")
    assert " emulate ${GRC_HIL_PROFILE} --bus ${GRC_HIL_BUS}" in e["ExecStart"]


def test_example_config_loads_with_the_daemon_loader():
    from grc_hil.config.daemon import load_config

    cfg = load_config(str(UNITS / "grc-hil.yaml"))
    assert cfg.node == "rig1" and [a.name for a in cfg.axes] == ["x", "y", "wheel"]
    assert {a.group for a in cfg.axes} == {"gantry", None}


def test_example_config_fits_the_loop_settings():
    cfg = yaml.safe_load((UNITS / "grc-hil.yaml").read_text())
    LoopConfig(**cfg["loop"])
    rt = RTConfig.from_dict(cfg["realtime"], "grc-hil.yaml")
    assert rt.policy == "fifo" and rt.mlockall
    names = [a["name"] for a in cfg["axes"]]
    assert len(names) == len(set(names)) >= 2
    for a in cfg["axes"]:
        SafetyConfig(**a.get("safety", {}))
        assert a["profile"] and a["bus"]


@pytest.mark.slow
@pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze not installed (Debian: apt-get install systemd)")
@pytest.mark.parametrize("unit", ["grc-hil.service", "grc-hil-emulator.service"])
def test_exposure_score_at_most_2_5(unit):
    env = dict(os.environ, SYSTEMD_LOG_COLOR="0", SYSTEMD_PAGER="", SYSTEMD_COLORS="0")
    out = subprocess.run(
        [ANALYZE, "security", "--offline=yes", str(UNITS / unit)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    import re

    m = re.search(r"Overall exposure level for \S+: ([0-9.]+)", out.stdout + out.stderr)
    assert m, out.stdout + out.stderr
    assert float(m.group(1)) <= 2.5, out.stdout


def test_units_filter_syscalls_devices_proc_and_peers():
    for unit in ("grc-hil.service", "grc-hil-emulator.service"):
        text = (UNITS / unit).read_text()
        s = _service(unit)
        assert "SystemCallFilter=@system-service" in text and "SystemCallFilter=~@privileged" in text
        assert s["SystemCallArchitectures"] == "native" and s["SystemCallErrorNumber"] == "EPERM"
        assert s["PrivateDevices"] == "yes" and s["ProtectProc"] == "invisible"
        assert s["IPAddressDeny"] == "any" and s["IPAddressAllow"]
    # the daemon keeps real-time scheduling and sees joysticks read-only, nothing else
    d = _service("grc-hil.service")
    assert d["RestrictRealtime"] == "no"
    text = (UNITS / "grc-hil.service").read_text()
    assert "DeviceAllow=char-input r\n" in text and d["BindReadOnlyPaths"] == "-/dev/input"
    assert "DeviceAllow=/dev/cpu_dma_latency rw\n" in text  # realtime.cpu_dma_latency_us
