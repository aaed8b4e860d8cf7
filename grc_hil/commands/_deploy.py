"""What `grc-hil service install` writes, and `service uninstall` removes.

Into ROOT (``/``, or a staging tree for packaging):

* VENV (default ``/opt/grc-hil``): a virtual environment with grc-hil in it (PEP 668
  distributions refuse ``pip install`` into the system Python); the shipped profiles and
  drivers are under ``VENV/share/grc-hil/``;
* ``/etc/systemd/system/grc-hil.service`` and ``grc-hil-emulator.service`` with
  ``ExecStart`` at ``VENV/bin/grc-hil``; the loop unit bound to and ordered after every
  SocketCAN interface the config uses, and in the ``input`` group when it reads a joystick
  device;
* ``/usr/lib/sysusers.d/grc-hil.conf`` (the service user);
* ``/etc/grc-hil/grc-hil.yaml`` (the example config, or ``--config FILE``; an existing one
  is kept, and the units and ``.network`` files follow it: install again after editing it);
* ``/etc/systemd/network/80-grc-hil-CHANNEL.network`` for every SocketCAN interface of the
  config: systemd-networkd brings it up with the spec's bitrate, data bitrate and FD mode;
* ``/usr/share/doc/grc-hil/README.md`` (the units' ``Documentation=``).

``VENV/share/grc-hil/installed.json`` lists every file written, with its hash, so
uninstall removes exactly those (a config edited since is kept) and then the environment.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
from collections.abc import Sequence

from grc_hil import __version__
from grc_hil.data import data_dir
from grc_hil.errors import InputError

DEFAULT_VENV = "/opt/grc-hil"
UNIT_DIR = "/etc/systemd/system"
SYSUSERS = "/usr/lib/sysusers.d/grc-hil.conf"
CONFIG = "/etc/grc-hil/grc-hil.yaml"
DOC = "/usr/share/doc/grc-hil/README.md"
NETWORK_DIR = "/etc/systemd/network"
MANIFEST = "share/grc-hil/installed.json"
UNITS = ("grc-hil.service", "grc-hil-emulator.service")
#: the path the shipped units name; install rewrites it to the environment's
SHIPPED_EXEC = "/usr/local/bin/grc-hil"


def _in_root(root: str, path: str) -> str:
    return os.path.join(root, path.lstrip("/"))


def _sha(path: str) -> str:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def source_dir() -> str | None:
    """The checkout grc-hil runs from (a folder with pyproject.toml), if any."""
    here = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    return here if os.path.isfile(os.path.join(here, "pyproject.toml")) else None


def can_links(cfg) -> dict[str, dict]:
    """{channel: bus options} of every SocketCAN interface the config uses (axes and J1939
    joystick sources); vcan/vxcan links need no bring-up and are left out."""
    from grc_hil.bus.spec import parse_spec

    specs = []
    for a in cfg.axes:
        specs.append(a.bus)
        src = getattr(a.reference, "source", None) or {}
        if src.get("kind") == "j1939":
            specs.append(src.get("bus", "socketcan:channel=can1"))
    out: dict[str, dict] = {}
    for s in specs:
        spec = parse_spec(s)
        o = spec.options
        ch = str(o.get("channel", ""))
        if spec.kind != "can" or o.get("interface") != "socketcan" or not ch:
            continue
        if ch.startswith(("vcan", "vxcan")):
            continue
        out.setdefault(ch, o)
    return out


def network_file(channel: str, opts: dict) -> str:
    """A systemd.network(5) file that brings a SocketCAN interface up at the spec's rates."""
    fd = bool(opts.get("fd", False))
    bitrate = int(opts.get("bitrate", 1_000_000))
    lines = [
        f"# {channel} for grc-hil (written by `grc-hil service install`): systemd-networkd",
        "# brings it up at these rates; the same by hand:",
        f"#   ip link set {channel} up type can bitrate {bitrate}"
        + (f" dbitrate {int(opts.get('data_bitrate', bitrate))} fd on" if fd else "")
        + " restart-ms 100",
        "[Match]",
        f"Name={channel}",
        "",
        "[CAN]",
        f"BitRate={bitrate}",
    ]
    if fd:
        lines += [f"DataBitRate={int(opts.get('data_bitrate', bitrate))}", "FDMode=yes"]
    lines += ["RestartSec=100ms", ""]
    return "\n".join(lines)


def unit_text(name: str, exe: str, links: list[str], groups: list[str], peers: Sequence[str] = ()) -> str:
    """A shipped unit with ExecStart at `exe`; the loop unit also bound to and ordered
    after the CAN devices, with supplementary groups for input devices."""
    with open(os.path.join(data_dir("systemd"), name), encoding="utf-8") as f:
        text = f.read()
    if SHIPPED_EXEC not in text:
        raise InputError(f"{name}: no ExecStart={SHIPPED_EXEC} to point at the environment")
    text = text.replace(SHIPPED_EXEC, exe)
    if name == "grc-hil.service":
        if links:
            devs = " ".join(f"sys-subsystem-net-devices-{ch}.device" for ch in links)
            text = text.replace(
                "After=network-online.target\n",
                "After=network-online.target\n"
                "# the CAN interfaces of the config, brought up by systemd-networkd\n"
                f"BindsTo={devs}\nAfter={devs} systemd-networkd.service\n",
                1,
            )
        if peers:
            text = text.replace(
                "IPAddressAllow=localhost\n",
                f"IPAddressAllow=localhost {' '.join(peers)}\n",
                1,
            )
        if groups:
            text = text.replace(
                "#SupplementaryGroups=dialout\n",
                f"#SupplementaryGroups=dialout\nSupplementaryGroups={' '.join(groups)}\n",
                1,
            )
    return text


def ip_peers(cfg) -> list[str]:
    """The IP addresses the daemon talks to, for the unit's IPAddressAllow=: every ecat-udp
    slave's host and every Zenoh endpoint of an inline `telemetry.zenoh` (loopback is always
    allowed). Host names are left out: the allow-list takes addresses only."""
    import ipaddress

    from grc_hil.bus.spec import parse_spec

    hosts = []
    for a in cfg.axes:
        spec = parse_spec(a.bus)
        if spec.kind == "ecat-udp":
            hosts.append(str(spec.options.get("host", "")))
    zen = (cfg.telemetry or {}).get("zenoh") or {}
    if isinstance(zen, dict):
        for key in ("connect", "listen"):
            eps = zen.get(key) or []
            for ep in [eps] if isinstance(eps, str) else eps:
                # tcp/192.168.10.5:7447, tls/[fd00::1]:7447
                addr = str(ep).split("/", 1)[-1].rsplit(":", 1)[0].strip("[]")
                hosts.append(addr)
    out = []
    for h in hosts:
        try:
            ip = ipaddress.ip_address(h)
        except ValueError:
            continue
        if not ip.is_loopback and not ip.is_unspecified and str(ip) not in out:
            out.append(str(ip))
    return out


def _groups(cfg) -> list[str]:
    for a in cfg.axes:
        src = getattr(a.reference, "source", None) or {}
        if src.get("kind") in ("js", "evdev"):
            return ["input"]  # /dev/input/js*, event*: group input on Debian and Ubuntu
    return []


def _venv_python(venv: str) -> str:
    return os.path.join(venv, "bin", "python")


def make_venv(venv_dir: str, *, system_site_packages: bool, log) -> None:
    if os.path.exists(_venv_python(venv_dir)):
        log(f"using the environment {venv_dir}")
        return
    import venv

    log(f"creating the environment {venv_dir}")
    venv.EnvBuilder(with_pip=True, system_site_packages=system_site_packages, symlinks=True).create(venv_dir)


def pip_install(venv_dir: str, package: str, *, no_deps: bool, log) -> None:
    cmd = [_venv_python(venv_dir), "-m", "pip", "install", "--quiet", "--disable-pip-version-check"]
    if no_deps:
        cmd.append("--no-deps")
    log(f"installing {package} into {venv_dir}")
    out = subprocess.run([*cmd, package], capture_output=True, text=True)
    if out.returncode != 0:
        tail = (out.stderr or out.stdout).strip().splitlines()[-1:] or ["(no output)"]
        raise InputError(
            f"pip install {package} into {venv_dir} failed: {tail[0]} "
            "(--package WHEEL or DIR names what to install)"
        )


def relocate_scripts(staged_venv: str, final_venv: str) -> None:
    """Scripts pip wrote in a staged environment start with #!ROOT/VENV/bin/python; at run
    time the environment is at VENV."""
    bindir = os.path.join(staged_venv, "bin")
    old = f"#!{os.path.join(staged_venv, 'bin')}".encode()
    new = f"#!{os.path.join(final_venv, 'bin')}".encode()
    for name in os.listdir(bindir):
        p = os.path.join(bindir, name)
        if os.path.islink(p) or not os.path.isfile(p):
            continue
        with open(p, "rb") as f:
            data = f.read()
        if data.startswith(old):
            with open(p, "wb") as f:
                f.write(new + data[len(old) :])
    cfg = os.path.join(staged_venv, "pyvenv.cfg")
    if os.path.isfile(cfg):
        with open(cfg, encoding="utf-8") as f:
            text = f.read()
        with open(cfg, "w", encoding="utf-8") as f:
            f.write(text.replace(staged_venv, final_venv))


def install(
    root: str = "/",
    venv: str = DEFAULT_VENV,
    config: str | None = None,
    *,
    package: str | None = None,
    system_site_packages: bool = False,
    no_deps: bool = False,
    activate: bool = True,
    log=print,
) -> dict:
    """Install (see the module docstring); returns the manifest."""
    from grc_hil.config.daemon import load_config

    if not os.path.isabs(venv):
        raise InputError(f"--venv {venv}: give an absolute path (where it lives at run time)")
    root = os.path.abspath(root)
    staged = root != "/"
    # the config the units and .network files follow: --config, else the one installed
    # already (install again after editing it), else the example
    installed = _in_root(root, CONFIG)
    example = config or (installed if os.path.isfile(installed) else None)
    example = example or os.path.join(data_dir("systemd"), "grc-hil.yaml")
    cfg = load_config(example)  # a bad config is one line before anything is written
    from grc_hil.bus.spec import parse_spec

    for i, a in enumerate(cfg.axes):
        parse_spec(a.bus, f"{cfg.source}: axes[{i}].bus")
    links = can_links(cfg)
    venv_in_root = _in_root(root, venv)
    # `VENV/bin/grc-hil service install`: grc-hil is already in the environment it runs from
    here = os.path.realpath(sys.prefix) == os.path.realpath(venv_in_root) and source_dir() is None
    package = package or source_dir() or (None if here else f"grc-hil=={__version__}")
    make_venv(venv_in_root, system_site_packages=system_site_packages, log=log)
    if package is None:
        log(f"grc-hil {__version__} is already in {venv}")
    else:
        pip_install(venv_in_root, package, no_deps=no_deps, log=log)
    if staged:
        relocate_scripts(venv_in_root, venv)
    exe = os.path.join(venv, "bin", "grc-hil")
    if not os.path.isfile(_in_root(root, exe)):
        raise InputError(f"{_in_root(root, exe)} is missing after pip install {package}")

    files: dict[str, str] = {}
    for name in UNITS:
        files[os.path.join(UNIT_DIR, name)] = unit_text(name, exe, list(links), _groups(cfg), ip_peers(cfg))
    with open(os.path.join(data_dir("systemd"), "grc-hil.sysusers.conf"), encoding="utf-8") as f:
        files[SYSUSERS] = f.read()
    checkout = source_dir()
    # the checkout's README, else the copy the wheel installs under share/grc-hil/doc
    readme = os.path.join(checkout or data_dir("doc"), "README.md")
    if not os.path.isfile(readme):
        raise InputError(f"{readme} is missing: the units' Documentation= would name nothing")
    with open(readme, encoding="utf-8") as f:
        files[DOC] = f.read()
    for ch, opts in links.items():
        files[os.path.join(NETWORK_DIR, f"80-grc-hil-{ch}.network")] = network_file(ch, opts)
    with open(example, encoding="utf-8") as f:
        config_text = f.read()

    mpath = os.path.join(venv_in_root, MANIFEST)
    try:  # an earlier install into this environment
        with open(mpath, encoding="utf-8") as f:
            before: dict[str, str] = json.load(f).get("files", {})
    except (OSError, ValueError):
        before = {}
    written: dict[str, str] = {}
    for path, text in files.items():
        dst = _in_root(root, path)
        os.makedirs(os.path.dirname(dst), exist_ok=True)
        with open(dst, "w", encoding="utf-8") as f:
            f.write(text)
        written[path] = _sha(dst)
    cdst = _in_root(root, CONFIG)
    if os.path.exists(cdst):
        log(f"keeping the existing {CONFIG}")
        if CONFIG in before:
            written[CONFIG] = before[CONFIG]  # still ours to remove while unedited
    else:
        os.makedirs(os.path.dirname(cdst), exist_ok=True)
        with open(cdst, "w", encoding="utf-8") as f:
            f.write(config_text)
        os.chmod(cdst, 0o640)
        written[CONFIG] = _sha(cdst)
    for path, digest in before.items():  # what the last install wrote and this one does not
        dst = _in_root(root, path)
        if path not in written and os.path.isfile(dst) and _sha(dst) == digest:
            os.remove(dst)
            log(f"  removed {path} (no longer in the config)")
    manifest = {"version": __version__, "venv": venv, "files": written}
    os.makedirs(os.path.dirname(mpath), exist_ok=True)
    with open(mpath, "w", encoding="utf-8") as f:
        json.dump(manifest, f, indent=1)
    for path in written:
        log(f"  {path}")
    log(f"  {venv}/ (grc-hil {__version__}; profiles and drivers in {venv}/share/grc-hil/)")
    if not staged and activate:
        _activate(log)
    return manifest


def _run_quiet(cmd: list[str], log) -> None:
    if shutil.which(cmd[0]) is None:
        log(f"  ({cmd[0]} not found: run `{' '.join(cmd)}` where systemd runs)")
        return
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        log(f"  `{' '.join(cmd)}` failed: {(out.stderr or out.stdout).strip()}")


def _activate(log) -> None:
    _run_quiet(["systemd-sysusers", SYSUSERS], log)
    _run_quiet(["systemctl", "daemon-reload"], log)
    log("next: edit /etc/grc-hil/grc-hil.yaml, then `systemctl enable --now grc-hil`")


def uninstall(root: str = "/", venv: str = DEFAULT_VENV, *, log=print) -> list[str]:
    """Remove what `install` wrote (an edited config stays), then the environment."""
    root = os.path.abspath(root)
    venv_in_root = _in_root(root, venv)
    mpath = os.path.join(venv_in_root, MANIFEST)
    try:
        with open(mpath, encoding="utf-8") as f:
            manifest = json.load(f)
    except FileNotFoundError:
        raise InputError(f"{mpath}: no grc-hil installation there (wrong --venv or --root?)") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"{mpath}: unreadable manifest: {exc}") from None
    removed = []
    for path, digest in manifest.get("files", {}).items():
        dst = _in_root(root, path)
        if not os.path.exists(dst):
            continue
        if path == CONFIG and _sha(dst) != digest:
            log(f"keeping {path}: edited since install")
            continue
        os.remove(dst)
        removed.append(path)
        d = os.path.dirname(dst)
        while d.startswith(root) and d != root and re.search(r"grc-hil", d) and not os.listdir(d):
            os.rmdir(d)
            d = os.path.dirname(d)
    shutil.rmtree(venv_in_root)
    removed.append(venv + "/")
    for path in removed:
        log(f"  removed {path}")
    if root == "/":
        _run_quiet(["systemctl", "daemon-reload"], log)
    return removed
