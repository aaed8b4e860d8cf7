"""`grc-hil service install --root DIR` stages an installation: a virtual environment with
grc-hil in it, units whose ExecStart is that environment's grc-hil (systemd-analyze verify
checks it inside the tree), the sysusers file, the example config, the docs the units link
to and a systemd-networkd file for each SocketCAN interface; `service uninstall` removes it."""

from __future__ import annotations

import configparser
import os
import shutil
import subprocess

import pytest
import yaml

from grc_hil.cli import main
from grc_hil.commands import _deploy

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ANALYZE = shutil.which("systemd-analyze")
VENV = "/opt/grc-hil"


def _clean_env():
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    return env


@pytest.fixture(scope="module")
def staged(tmp_path_factory):
    root = tmp_path_factory.mktemp("stage")
    # the dependencies are this machine's (system site packages): the test is about what
    # install writes; tests/test_wheel.py installs the wheel with its dependencies
    code = main(["service", "install", "--root", str(root), "--system-site-packages", "--no-deps"])
    assert code == 0
    return root


def _unit(root, name):
    cp = configparser.ConfigParser(strict=False, interpolation=None, delimiters=("=",))
    cp.optionxform = str
    cp.read(root / "etc/systemd/system" / name)
    return cp


@pytest.mark.slow
def test_staged_tree_has_every_file(staged):
    for path in (
        "etc/systemd/system/grc-hil.service",
        "etc/systemd/system/grc-hil-emulator.service",
        "usr/lib/sysusers.d/grc-hil.conf",
        "etc/grc-hil/grc-hil.yaml",
        "usr/share/doc/grc-hil/README.md",
        "etc/systemd/network/80-grc-hil-can0.network",
        "opt/grc-hil/bin/grc-hil",
        "opt/grc-hil/share/grc-hil/profiles/pmsm_linear_eda.yaml",
        "opt/grc-hil/share/grc-hil/drivers/electric_drive.dbc",
        "opt/grc-hil/share/grc-hil/systemd/grc-hil.service",
    ):
        assert (staged / path).is_file(), path
    for name in ("grc-hil.service", "grc-hil-emulator.service"):
        unit = _unit(staged, name)
        assert unit["Unit"]["Documentation"] == "file:///usr/share/doc/grc-hil/README.md"


@pytest.mark.slow
def test_execstart_is_the_environments_grc_hil_and_runs(staged):
    exec_start = _unit(staged, "grc-hil.service")["Service"]["ExecStart"]
    assert exec_start == f"{VENV}/bin/grc-hil run /etc/grc-hil/grc-hil.yaml"
    exe = staged / exec_start.split()[0].lstrip("/")
    assert exe.is_file() and os.access(exe, os.X_OK)
    assert exe.read_text().startswith(f"#!{VENV}/bin/python")  # where it runs, not the staging path
    # run it with the staged interpreter: the environment's own grc-hil, its own data
    py = str(staged / "opt/grc-hil/bin/python")
    out = subprocess.run(
        [py, str(exe), "check", str(staged / "etc/grc-hil/grc-hil.yaml"), "--json"],
        capture_output=True,
        text=True,
        env=_clean_env(),
        cwd="/",
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    where = subprocess.run(
        [
            py,
            "-c",
            "import grc_hil, grc_hil.data as d; print(grc_hil.__file__); print(d.data_dir('profiles'))",
        ],
        capture_output=True,
        text=True,
        env=_clean_env(),
        cwd="/",
        timeout=60,
    ).stdout.split()
    assert where[0].startswith(str(staged / "opt/grc-hil/lib")) and where[1].startswith(
        str(staged / "opt/grc-hil")
    )


@pytest.mark.slow
@pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze not installed (Debian: apt-get install systemd)")
@pytest.mark.parametrize("unit", ["grc-hil.service", "grc-hil-emulator.service"])
def test_installed_units_verify_inside_the_tree(staged, unit, tmp_path):
    # systemd-analyze --root needs the distribution's own units (sysinit.target, ...) in the
    # tree: a copy of this machine's, with their symlinks as they are
    units = staged / "usr/lib/systemd/system"
    if not units.exists():
        shutil.copytree("/usr/lib/systemd/system", units, symlinks=True)
    env = dict(os.environ, SYSTEMD_LOG_COLOR="0", SYSTEMD_PAGER="")
    out = subprocess.run(
        [ANALYZE, "verify", "--man=no", f"--root={staged}", f"/etc/systemd/system/{unit}"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert out.stdout == "" and out.stderr == "", out.stdout + out.stderr
    assert out.returncode == 0
    # and the same check fails when ExecStart names a file the tree does not have
    broken = tmp_path / "broken"
    shutil.copytree(staged / "etc", broken / "etc")
    (broken / "usr/lib/systemd").mkdir(parents=True)
    os.symlink(units, broken / "usr/lib/systemd/system")
    bad = broken / "etc/systemd/system" / unit
    bad.write_text(bad.read_text().replace(f"{VENV}/bin/grc-hil", "/opt/nowhere/grc-hil"))
    out = subprocess.run(
        [ANALYZE, "verify", "--man=no", f"--root={broken}", f"/etc/systemd/system/{unit}"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert out.returncode != 0 and "/opt/nowhere/grc-hil" in out.stderr


@pytest.mark.slow
def test_loop_unit_waits_for_can0_which_networkd_brings_up_as_the_config_says(staged):
    unit = (staged / "etc/systemd/system/grc-hil.service").read_text()
    assert "BindsTo=sys-subsystem-net-devices-can0.device" in unit
    assert "After=sys-subsystem-net-devices-can0.device systemd-networkd.service" in unit
    net = configparser.ConfigParser(strict=False, interpolation=None)
    net.optionxform = str
    net.read(staged / "etc/systemd/network/80-grc-hil-can0.network")
    assert net["Match"]["Name"] == "can0"
    assert dict(net["CAN"]) == {
        "BitRate": "1000000",
        "DataBitRate": "5000000",
        "FDMode": "yes",
        "RestartSec": "100ms",
    }
    # the same rates as the config's bus spec, which `grc-hil check` computes the load with
    cfg = yaml.safe_load((staged / "etc/grc-hil/grc-hil.yaml").read_text())
    assert "bitrate=1000000,data_bitrate=5000000" in cfg["axes"][0]["bus"]


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("systemd-sysusers") is None, reason="systemd-sysusers missing")
def test_sysusers_file_in_the_tree_creates_the_user(staged):
    out = subprocess.run(
        ["systemd-sysusers", "--dry-run", f"--root={staged}"], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    assert "Creating user 'grc-hil'" in out.stdout + out.stderr


@pytest.mark.slow
def test_uninstall_removes_what_install_wrote_but_an_edited_config(staged, tmp_path):
    root = tmp_path / "root"
    shutil.copytree(staged, root, symlinks=True, ignore=shutil.ignore_patterns("systemd"))
    shutil.copytree(staged / "etc/systemd", root / "etc/systemd")
    cfg = root / "etc/grc-hil/grc-hil.yaml"
    cfg.write_text(cfg.read_text() + "# edited\n")
    assert main(["service", "uninstall", "--root", str(root)]) == 0
    left = sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())
    assert left == ["etc/grc-hil/grc-hil.yaml"], left
    assert not (root / "opt/grc-hil").exists() and not (root / "usr/share/doc/grc-hil").exists()
    assert main(["service", "uninstall", "--root", str(root)]) == 2  # nothing there any more


def test_a_bad_config_is_one_line_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("node: x\naxes: [{name: a, profile: pmsm_linear_eda, bus: 'virtual:chanel=x'}]\n")
    code = main(["service", "install", "--root", str(tmp_path / "r"), "--config", str(bad)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "chanel" in err
    assert not (tmp_path / "r").exists()


def test_joystick_device_puts_the_service_in_the_input_group():
    text = _deploy.unit_text("grc-hil.service", "/opt/x/bin/grc-hil", ["can0", "can1"], ["input"])
    assert "SupplementaryGroups=input\n" in text
    assert "ExecStart=/opt/x/bin/grc-hil run" in text
    assert "BindsTo=sys-subsystem-net-devices-can0.device sys-subsystem-net-devices-can1.device" in text


def test_network_file_for_classical_can():
    text = _deploy.network_file("can1", {"bitrate": 250000})
    assert "BitRate=250000" in text and "FDMode" not in text and "Name=can1" in text
    assert "ip link set can1 up type can bitrate 250000 restart-ms 100" in text


def test_vcan_needs_no_bring_up(tmp_path):
    from grc_hil.config.daemon import load_config

    path = tmp_path / "c.yaml"
    path.write_text(
        "node: x\naxes:\n"
        "  - {name: a, profile: pmsm_linear_eda, bus: 'socketcan:channel=vcan0'}\n"
        "  - {name: b, profile: pmsm_linear_eda, bus: 'socketcan:channel=can1,bitrate=500000'}\n"
    )
    assert list(_deploy.can_links(load_config(str(path)))) == ["can1"]


def test_ip_allow_list_holds_the_configs_peers(tmp_path):
    from grc_hil.config.daemon import load_config

    path = tmp_path / "c.yaml"
    path.write_text(
        "node: x\naxes:\n"
        "  - {name: a, profile: hda_wheel_motor, bus: 'ecat-udp:host=192.168.10.7,port=34980'}\n"
        "  - {name: b, profile: hda_wheel_motor, bus: 'ecat-udp:host=127.0.0.1,port=34981'}\n"
        "telemetry: {zenoh: {mode: client, connect: ['tcp/10.0.0.2:7447']}}\n"
    )
    peers = _deploy.ip_peers(load_config(str(path)))
    assert peers == ["192.168.10.7", "10.0.0.2"]
    text = _deploy.unit_text("grc-hil.service", "/opt/x/bin/grc-hil", [], [], peers)
    assert "IPAddressDeny=any\nIPAddressAllow=localhost 192.168.10.7 10.0.0.2\n" in text


@pytest.mark.slow
def test_install_again_follows_the_edited_config(staged, tmp_path):
    root = tmp_path / "root"
    shutil.copytree(staged, root, symlinks=True, ignore=shutil.ignore_patterns("system"))
    shutil.copytree(staged / "etc/systemd/system", root / "etc/systemd/system")
    cfg = root / "etc/grc-hil/grc-hil.yaml"
    raw = yaml.safe_load(cfg.read_text())
    for a in raw["axes"]:
        if "can0" in a["bus"]:
            a["bus"] = (
                a["bus"].replace("can0", "can1").replace(",data_bitrate=5000000", "").replace(",fd=true", "")
            )
    cfg.write_text(yaml.safe_dump(raw))
    code = main(["service", "install", "--root", str(root), "--system-site-packages", "--no-deps"])
    assert code == 0
    assert not (root / "etc/systemd/network/80-grc-hil-can0.network").exists()
    assert "FDMode" not in (root / "etc/systemd/network/80-grc-hil-can1.network").read_text()
    unit = (root / "etc/systemd/system/grc-hil.service").read_text()
    assert "BindsTo=sys-subsystem-net-devices-can1.device" in unit and "can0" not in unit
    assert yaml.safe_load(cfg.read_text()) == raw  # the edited config is kept
