"""The built wheel: its metadata and data files, and `sim` from a fresh environment.

The wheel is built from this checkout (`pip wheel`), installed with its declared
dependencies into a new virtual environment of each supported interpreter found here (this
one, and Python 3.10 where installed), and run from a folder outside the checkout, without
matplotlib: the plot extra is optional and the daemon never imports it.
"""

from __future__ import annotations

import email
import glob
import json
import os
import shutil
import subprocess
import sys
import zipfile

import pytest
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _env():
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    build = tmp_path_factory.mktemp("build")
    # a copy of the tree, so the build leaves nothing (build/, *.egg-info) in the checkout
    src = build / "src"
    shutil.copytree(
        ROOT,
        src,
        ignore=shutil.ignore_patterns(
            ".git", "*.egg-info", "build", "dist", "__pycache__", ".*_cache", "out"
        ),
    )
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(src)],
        capture_output=True,
        text=True,
        timeout=600,
        env=_env(),
    )
    assert r.returncode == 0, r.stderr[-3000:]
    (whl,) = glob.glob(str(out / "grc_hil-*.whl"))
    return whl


def _interpreters():
    found = [sys.executable]
    for cand in [
        shutil.which("python3.10"),
        *sorted(glob.glob(os.path.expanduser("~/.pyenv/versions/3.10*/bin/python3.10"))),
    ]:
        if not cand:
            continue
        ok = subprocess.run(
            [cand, "-c", "import sys; assert sys.version_info[:2] == (3, 10)"], capture_output=True
        )
        if ok.returncode == 0:
            found.append(cand)
            break
    return found


@pytest.mark.slow
def test_wheel_metadata_and_data_files(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        meta_name = next(n for n in names if n.endswith(".dist-info/METADATA"))
        meta = email.message_from_bytes(z.read(meta_name))
    data = [n.split(".data/data/", 1)[1] for n in names if ".data/data/" in n]
    for want in (
        "share/grc-hil/systemd/grc-hil.service",
        "share/grc-hil/systemd/grc-hil-emulator.service",
        "share/grc-hil/systemd/grc-hil.sysusers.conf",
        "share/grc-hil/systemd/grc-hil.yaml",
        "share/grc-hil/doc/README.md",
        "share/grc-hil/profiles/pmsm_linear_eda.yaml",
        "share/grc-hil/drivers/electric_drive.dbc",
        "share/grc-hil/drivers/devices.yaml",
    ):
        assert want in data, want
    assert meta["Requires-Python"] == ">=3.10"
    assert meta["License-Expression"] == "MIT" and meta["Author"] == "The grc-hil authors"
    classifiers = meta.get_all("Classifier")
    assert (
        "Programming Language :: Python :: 3.10" in classifiers
        and "Operating System :: POSIX :: Linux" in classifiers
    )
    requires = [r for r in meta.get_all("Requires-Dist") if "extra ==" not in r]
    assert requires and all("<" in r for r in requires), requires  # every range stops before a major
    assert not any(r.startswith("matplotlib") for r in requires)  # an extra, not a dependency
    assert any(r.startswith("matplotlib") and 'extra == "plot"' in r for r in meta.get_all("Requires-Dist"))


@pytest.mark.slow
@pytest.mark.parametrize("python", _interpreters(), ids=lambda p: os.path.basename(p))
def test_wheel_in_a_fresh_environment_runs_sim_outside_the_checkout(wheel, python, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([python, "-m", "venv", str(venv)], check=True, timeout=300)
    py = str(venv / "bin" / "python")
    r = subprocess.run(
        [py, "-m", "pip", "install", "-q", "--disable-pip-version-check", wheel],
        capture_output=True,
        text=True,
        timeout=900,
        env=_env(),
    )
    assert r.returncode == 0, r.stderr[-3000:]
    exe = str(venv / "bin" / "grc-hil")
    work = tmp_path / "elsewhere"
    work.mkdir()

    def grc(*args, timeout=300):
        return subprocess.run(
            [exe, *args], capture_output=True, text=True, timeout=timeout, env=_env(), cwd=work
        )

    out = grc("sim", "pmsm_linear_eda", "--duration", "1", "--json")
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    # one second at the shipped profile's rate (Experiment 1 runs at 6 kHz)
    with open(os.path.join(ROOT, "profiles", "pmsm_linear_eda.yaml")) as f:
        rate = yaml.safe_load(f)["rate_hz"]
    assert summary["cycles"] == rate and summary["max_error"] < 0.05  # cm: Exp. 1 tracks to 0.2 mm
    where = subprocess.run(
        [
            py,
            "-c",
            "import grc_hil, grc_hil.data as d; print(grc_hil.__file__); print(d.data_dir('profiles'))",
        ],
        capture_output=True,
        text=True,
        env=_env(),
        cwd=work,
    ).stdout.split()
    assert all(w.startswith(str(venv)) for w in where), where

    # the shipped example config from the environment's share/, bus load included
    example = venv / "share" / "grc-hil" / "systemd" / "grc-hil.yaml"
    out = grc("check", str(example), "--json")
    assert out.returncode == 0, out.stderr
    assert all(b["load"] < 1.0 for b in json.loads(out.stdout)["buses"])

    # no matplotlib in this environment: plotting says how to get it, the daemon runs
    out = grc("sim", "pmsm_linear_eda", "--duration", "0.1", "--plot", str(work / "p.png"))
    assert out.returncode == 2 and "pip install 'grc-hil[plot]'" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    cfg = work / "run.yaml"
    cfg.write_text(
        yaml.safe_dump(
            {
                "node": "w",
                "loop": {"rate_hz": 100, "spin_s": 0.0},
                "axes": [
                    {"name": "x", "profile": "pmsm_linear_eda", "bus": f"virtual:channel=w{os.getpid()}"}
                ],
            }
        )
    )
    out = grc("run", str(cfg), "--duration", "0.5")
    assert out.returncode == 0, out.stderr


@pytest.mark.slow
def test_service_install_from_the_installed_wheel(wheel, tmp_path):
    """`grc-hil service install` run from an installed wheel (no checkout anywhere): units,
    example config and README come from the environment's share/grc-hil/."""
    venv = tmp_path / "venv"
    subprocess.run(
        [sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True, timeout=300
    )
    r = subprocess.run(
        [
            str(venv / "bin/python"),
            "-m",
            "pip",
            "install",
            "-q",
            "--no-deps",
            "--disable-pip-version-check",
            wheel,
        ],
        capture_output=True,
        text=True,
        timeout=600,
        env=_env(),
    )
    assert r.returncode == 0, r.stderr[-2000:]
    root = tmp_path / "root"
    out = subprocess.run(
        [str(venv / "bin/grc-hil"), "service", "install", "--root", str(root), "--package", wheel,
         "--system-site-packages", "--no-deps"],
        capture_output=True,
        text=True,
        timeout=600,
        env=_env(),
        cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    shipped_readme = (venv / "share/grc-hil/doc/README.md").read_text()
    assert (root / "usr/share/doc/grc-hil/README.md").read_text() == shipped_readme
    assert (root / "etc/grc-hil/grc-hil.yaml").read_text() == (
        venv / "share/grc-hil/systemd/grc-hil.yaml"
    ).read_text()
    unit = (root / "etc/systemd/system/grc-hil.service").read_text()
    assert "ExecStart=/opt/grc-hil/bin/grc-hil run /etc/grc-hil/grc-hil.yaml" in unit
    assert (root / "opt/grc-hil/bin/grc-hil").is_file()
