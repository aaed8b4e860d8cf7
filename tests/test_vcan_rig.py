"""The vcan test rig (tools/vcan-rig) and the guest it provides.

Tests marked ``vcan`` need a real SocketCAN ``vcan0`` and run through the rig:

    tools/vcan-rig -- python -m pytest -m vcan tests/test_vcan_rig.py -q

The unmarked tests check the rig's host-side logic without booting anything.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import json
import os
import queue
import re
import shlex
import shutil
import socket
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
RIG = REPO / "tools" / "vcan-rig"
CHANNEL = "vcan0"


def load_rig():
    loader = importlib.machinery.SourceFileLoader("vcan_rig_script", str(RIG))
    spec = importlib.util.spec_from_loader(loader.name, loader)
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    return mod


rig = load_rig()


# --------------------------------------------------------------------------
# candump log lines: "(1712345678.123456) vcan0 123#DEADBEEF", FD "123##5...",
# remote "123#R"

_CANDUMP = re.compile(
    r"^\((?P<ts>\d+\.\d+)\) (?P<ch>\S+) (?P<id>[0-9A-F]{3}|[0-9A-F]{8})"
    r"#(?:(?P<rtr>R)(?P<rlen>[0-9])?|#(?P<flags>[0-9A-F])(?P<fd>(?:[0-9A-F]{2})*)|"
    r"(?P<data>(?:[0-9A-F]{2})*))$"
)


def parse_candump_line(line: str) -> dict:
    """One line of ``candump -L`` output as a dict (ValueError if malformed)."""
    m = _CANDUMP.match(line.strip())
    if m is None:
        raise ValueError(f"not a candump log line: {line!r}")
    is_fd = m["flags"] is not None
    hexdata = m["fd"] if is_fd else (m["data"] or "")
    return {
        "timestamp": float(m["ts"]),
        "channel": m["ch"],
        "arbitration_id": int(m["id"], 16),
        "is_extended_id": len(m["id"]) == 8,
        "is_remote_frame": m["rtr"] is not None,
        "is_fd": is_fd,
        "bitrate_switch": is_fd and bool(int(m["flags"], 16) & 0x1),
        "data": bytes.fromhex(hexdata),
    }


def test_parse_candump_line_classic_fd_remote():
    a = parse_candump_line("(1712345678.123456) vcan0 123#DEADBEEF\n")
    assert (a["arbitration_id"], a["is_extended_id"], a["data"]) == (0x123, False, b"\xde\xad\xbe\xef")
    b = parse_candump_line("(1.000001) vcan0 1ABCDEF0#")
    assert b["is_extended_id"] and b["arbitration_id"] == 0x1ABCDEF0 and b["data"] == b""
    c = parse_candump_line("(2.5) vcan0 321##5" + "AA" * 12)
    assert c["is_fd"] and c["bitrate_switch"] and c["data"] == b"\xaa" * 12
    d = parse_candump_line("(3.0) vcan0 7FF#R")
    assert d["is_remote_frame"] and d["data"] == b""
    with pytest.raises(ValueError):
        parse_candump_line("vcan0 123 [4] DE AD BE EF")


# --------------------------------------------------------------------------
# host-side logic of the rig (no boot)


def test_split_argv_stops_at_double_dash_or_first_word():
    assert rig.split_argv(["--", "python", "-m", "pytest"]) == ([], ["python", "-m", "pytest"])
    assert rig.split_argv(["--timeout", "5", "false"]) == (["--timeout", "5"], ["false"])
    assert rig.split_argv(["-v", "--timeout", "5", "--", "ls", "--", "-l"]) == (
        ["-v", "--timeout", "5"],
        ["ls", "--", "-l"],
    )
    # the command's own options are not the rig's
    assert rig.split_argv(["python", "-v"]) == ([], ["python", "-v"])


def test_parse_args_defaults_and_errors(capsys):
    args, cmd = rig.parse_args(["--", "true"])
    assert cmd == ["true"] and args.timeout == rig.DEFAULT_TIMEOUT and args.mem == "1G"
    args, cmd = rig.parse_args(["--prepare"])
    assert args.prepare and cmd == []
    for bad in ([], ["--timeout", "0", "true"], ["--mem", "lots", "true"], ["--mode", "qemu", "true"]):
        with pytest.raises(SystemExit) as e:
            rig.parse_args(bad)
        assert e.value.code == 2
    with pytest.raises(SystemExit):
        rig.parse_args(["--timeout", "5"])
    assert "no COMMAND given" in capsys.readouterr().err


class FakeIp:
    """Stands in for subprocess.run on ip/modprobe; records the calls."""

    def __init__(self, show_ok: bool, add_ok: bool):
        self.show_ok, self.add_ok, self.calls = show_ok, add_ok, []

    def __call__(self, argv, **kw):
        self.calls.append(argv[1:])
        ok = True
        if argv[1:3] == ["link", "show"]:
            ok = self.show_ok
        elif argv[1:3] == ["link", "add"]:
            ok = self.add_ok
        return subprocess.CompletedProcess(argv, 0 if ok else 2)


def test_native_vcan_detection():
    existing = FakeIp(show_ok=True, add_ok=False)
    assert rig.native_vcan(run=existing, ip="/sbin/ip")
    assert ["link", "set", "dev", "vcan0", "mtu", "72"] in existing.calls
    assert not any(c[:2] == ["link", "add"] for c in existing.calls)

    creatable = FakeIp(show_ok=False, add_ok=True)
    assert rig.native_vcan(run=creatable, ip="/sbin/ip")
    assert ["link", "add", "dev", "vcan0", "type", "vcan"] in creatable.calls
    assert ["link", "set", "dev", "vcan0", "up"] in creatable.calls

    absent = FakeIp(show_ok=False, add_ok=False)
    assert not rig.native_vcan(run=absent, ip="/sbin/ip")
    assert not any(c[:2] == ["link", "set"] for c in absent.calls)


def test_missing_packages_maps_tools_to_debian_packages():
    have = {"ip", "dpkg"}
    found = lambda tool: f"/usr/bin/{tool}" if tool in have else None
    assert rig.missing_packages(
        {"ip": "iproute2", "insmod": "kmod", "patchelf": "patchelf", "dpkg": "dpkg", "modprobe": "kmod"},
        finder=found,
    ) == ["kmod", "patchelf"]


def test_apt_is_confined_to_the_cache(tmp_path):
    opts = rig.apt_options(str(tmp_path))
    joined = " ".join(opts)
    assert f"Dir::Etc::SourceList={tmp_path}/apt/sources.list" in joined
    assert "Dir::Etc::SourceParts=/dev/null" in joined
    assert f"Dir::State::Lists={tmp_path}/apt/lists" in joined
    assert f"Dir::Cache={tmp_path}/apt/cache" in joined
    line = rig.sources_line("http://mirror.example/debian")
    assert line.startswith("deb [signed-by=/usr/share/keyrings/debian-archive-keyring.gpg] ")
    assert line.split()[-3:] == ["http://mirror.example/debian", "sid", "main"]


def test_the_rig_names_no_mirror_host():
    text = RIG.read_text()
    assert not re.search(r"https?://[a-z0-9.-]+\.(org|com|net)", text), "a hard-coded mirror"


def test_mirror_from_deb822_sources(tmp_path):
    d = tmp_path / "sources.list.d"
    d.mkdir()
    (d / "debian.sources").write_text(
        "Types: deb\nURIs: http://apt-cache.local:3142/debian\nSuites: bookworm bookworm-updates\n"
        "Components: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n\n"
        "Types: deb\nURIs: http://apt-cache.local:3142/debian-security\nSuites: bookworm-security\n"
        "Components: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n"
    )
    (d / "vendor.list.disabled").write_text("deb http://vendor.local/apt stable main\n")
    (d / "nodesource.sources").write_text(
        "Types: deb\nURIs: https://node.local/node_20.x\nSuites: nodistro\nComponents: main\n"
        "Signed-By: /usr/share/keyrings/nodesource.gpg\n"
    )
    paths = (str(tmp_path / "sources.list"), str(d))
    assert rig.apt_mirror(paths) == "http://apt-cache.local:3142/debian"
    assert rig.choose_mirror(None, paths) == "http://apt-cache.local:3142/debian"
    assert rig.choose_mirror("http://other.local/debian/", paths) == "http://other.local/debian"


def test_mirror_from_one_line_sources_skips_security_and_other_archives(tmp_path):
    (tmp_path / "sources.list").write_text(
        "# deb http://commented.local/debian bookworm main\n"
        "deb http://security.local/debian-security bookworm-security main\n"
        "deb [arch=amd64] http://vendor.local/apt cloud-sdk main\n"
        "deb-src http://src.local/debian bookworm main\n"
        "deb [signed-by=/usr/share/keyrings/debian-archive-keyring.gpg] http://mirror.local/debian bookworm main contrib\n"
    )
    assert rig.apt_mirror((str(tmp_path / "sources.list"),)) == "http://mirror.local/debian"


def test_no_debian_source_asks_for_mirror(tmp_path):
    with pytest.raises(rig.RigError, match="--mirror"):
        rig.choose_mirror(None, (str(tmp_path / "none.list"),))
    args, _ = rig.parse_args(["--mirror", "http://m.local/debian", "--", "true"])
    assert args.mirror == "http://m.local/debian"


def test_cache_dir_override(monkeypatch, tmp_path):
    assert rig.default_cache_dir({"GRC_HIL_RIG_CACHE": str(tmp_path / "c")}) == str(tmp_path / "c")
    home = rig.default_cache_dir({"XDG_CACHE_HOME": str(tmp_path)})
    assert home == str(tmp_path / "grc-hil" / "vcan-rig")


def test_an_unprepared_cache_has_no_stamp(tmp_path):
    assert rig.Kernel(str(tmp_path)).stamp() is None


def test_guest_environment_keeps_the_callers_python_and_quotes_safely(tmp_path):
    environ = {
        "PATH": "/usr/bin:/bin",
        "HOME": "/root",
        "PYTHONPATH": "/src/a:/src/b",
        "TRICKY": 'it\'s "quoted" $HOME `x` \n two lines',
        "BASH_FUNC_f%%": "() { :; }",
        "TMPDIR": "/somewhere",
        "SHLVL": "3",
    }
    env = rig.guest_environ(environ, "/opt/venv/bin")
    assert env["PATH"].split(":")[0] == "/opt/venv/bin"
    assert "/usr/sbin" in env["PATH"].split(":")
    assert env["TMPDIR"] == "/run/tmp" and env["GRC_HIL_VCAN_RIG"] == "uml"
    assert "BASH_FUNC_f%%" not in env and "SHLVL" not in env
    script = tmp_path / "env.sh"
    script.write_text(rig.env_script(env))
    out = subprocess.run(
        ["sh", "-c", '. "$0"; printf %s "$TRICKY"; printf "|%s" "$PYTHONPATH"', str(script)],
        capture_output=True,
        text=True,
        env={},
        check=True,
    )
    assert out.stdout == environ["TRICKY"] + "|" + environ["PYTHONPATH"]


def test_guest_python_prefers_explicit_then_virtualenv(tmp_path):
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    (venv / "bin" / "python").write_text("")
    running = "/opt/py/bin/python3"
    assert rig.guest_python_bin(None, {}, running) == "/opt/py/bin"
    assert rig.guest_python_bin(None, {"VIRTUAL_ENV": str(venv)}, running) == str(venv / "bin")
    assert rig.guest_python_bin(None, {"VIRTUAL_ENV": str(tmp_path / "gone")}, running) == "/opt/py/bin"
    assert rig.guest_python_bin(sys.executable, {"VIRTUAL_ENV": str(venv)}, running) == os.path.dirname(
        os.path.abspath(sys.executable)
    )
    with pytest.raises(rig.RigError):
        rig.guest_python_bin(str(tmp_path / "nope"), {}, running)


def test_guest_init_loads_modules_in_order_and_records_exit_code(tmp_path):
    tree = tmp_path / "modules" / "7.2.7"
    for rel in rig.REQUIRED_MODULES + rig.OPTIONAL_MODULES[:1]:
        p = tree / "kernel" / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"")
    script = rig.guest_init_script(
        run_dir="/cache/runs/run-x",
        cwd="/work/my repo",
        command=["python", "-c", "print('a b')"],
        modules=str(tree),
        hostname="host",
        stdout_tty=False,
        stderr_tty=True,
    )
    assert script.startswith("#!/bin/sh\n")
    order = [script.index(os.path.basename(m)) for m in rig.REQUIRED_MODULES]
    assert order == sorted(order)
    names = [os.path.basename(m) for m in rig.REQUIRED_MODULES]
    assert names[:2] == ["can.ko", "can-raw.ko"] and names[-2:] == ["can-dev.ko", "vcan.ko"]
    for needle in (
        "mount -t proc proc /proc",
        "mount -t sysfs sysfs /sys",
        "ip link set lo up",
        "ip link add dev vcan0 type vcan",
        "mtu 72",
        "ip link set dev vcan0 up",
        "cd '/work/my repo'",
        "poweroff -f",
        '> "$RUN/rc.tmp"',
        "sync",
    ):
        assert needle in script, needle
    assert shlex.join(["python", "-c", "print('a b')"]) in script
    # stdout is no terminal -> a fifo; stderr is a terminal -> ttyS1 directly
    assert "mkfifo /run/rig/out" in script and "mkfifo /run/rig/err" not in script
    assert "> /run/rig/out 2> /dev/ttyS1" in script
    subprocess.run(["sh", "-n", "-c", script], check=True)


def test_uml_command_line_boots_hostfs_root():
    argv = rig.uml_command_line("/c/linux", "/c/runs/r/init", "/c/runs/r", "1G", 5, 6)
    for token in (
        "root=/dev/root",
        "rootfstype=hostfs",
        "rootflags=/",
        "rw",
        "init=/c/runs/r/init",
        "seccomp=on",
        "mem=1G",
        "ssl0=null,fd:5",
        "ssl1=null,fd:6",
        "con0=null,fd:1",
    ):
        assert token in argv
    assert argv[0] == "/c/linux"


def test_native_mode_never_passes_without_vcan(tmp_path):
    """--mode native on a kernel without vcan fails with 97, not the command's 0."""
    r = subprocess.run(
        [
            sys.executable,
            str(RIG),
            "--mode",
            "native",
            "--no-install",
            "--",
            sys.executable,
            "-c",
            "raise SystemExit(5)",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ, GRC_HIL_RIG_CACHE=str(tmp_path)),
    )
    if r.returncode == 5:
        assert (Path("/sys/class/net") / CHANNEL).exists()
    else:
        assert r.returncode == rig.EXIT_RIG_FAILURE, r.stderr
        assert "vcan-rig: error:" in r.stderr


# --------------------------------------------------------------------------
# inside the rig: a real vcan0


@pytest.fixture
def vcan0():
    if not (Path("/sys/class/net") / CHANNEL).exists():
        pytest.fail(f"{CHANNEL} does not exist: run through tools/vcan-rig")
    return CHANNEL


def fd_capable(channel: str) -> bool:
    return (Path("/sys/class/net") / channel / "mtu").read_text().strip() == "72"


@pytest.fixture
def bus_pair(vcan0):
    can = pytest.importorskip("can")
    fd = fd_capable(vcan0)
    tx = can.Bus(interface="socketcan", channel=vcan0, fd=fd)
    rx = can.Bus(interface="socketcan", channel=vcan0, fd=fd)
    try:
        yield tx, rx
    finally:
        tx.shutdown()
        rx.shutdown()


def recv_all(bus, n: int, timeout: float = 5.0) -> list:
    got = []
    while len(got) < n:
        m = bus.recv(timeout=timeout)
        if m is None:
            break
        got.append(m)
    return got


@pytest.mark.vcan
def test_socketcan_classic_frames_between_two_buses(bus_pair):
    import can

    tx, rx = bus_pair
    sent = [
        can.Message(arbitration_id=0x123, data=b"\x01\x02\x03", is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDEF0, data=bytes(range(8)), is_extended_id=True),
        can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False),
        can.Message(arbitration_id=0x10, is_remote_frame=True, dlc=4, is_extended_id=False),
    ]
    for m in sent:
        tx.send(m)
    got = recv_all(rx, len(sent))
    assert len(got) == len(sent)
    for s, g in zip(sent, got):
        assert (g.arbitration_id, g.is_extended_id, g.is_remote_frame) == (
            s.arbitration_id,
            s.is_extended_id,
            s.is_remote_frame,
        )
        assert g.dlc == s.dlc and bytes(g.data) == bytes(s.data)
        assert not g.is_fd and g.channel == CHANNEL
    # the sender does not hear itself unless asked to
    assert tx.recv(timeout=0.05) is None


@pytest.mark.vcan
def test_socketcan_fd_frames(bus_pair):
    import can

    if not fd_capable(CHANNEL):
        pytest.skip("vcan0 MTU is not 72: no CAN FD")
    tx, rx = bus_pair
    payload = bytes(range(64))
    tx.send(
        can.Message(arbitration_id=0x321, data=payload, is_fd=True, bitrate_switch=True, is_extended_id=False)
    )
    tx.send(can.Message(arbitration_id=0x18FF0001, data=payload[:12], is_fd=True, is_extended_id=True))
    a, b = recv_all(rx, 2)
    assert a.is_fd and a.bitrate_switch and a.arbitration_id == 0x321 and bytes(a.data) == payload
    assert b.is_fd and not b.bitrate_switch and b.is_extended_id and bytes(b.data) == payload[:12]


@pytest.mark.vcan
def test_socketcan_kernel_filters(vcan0):
    import can

    with (
        can.Bus(interface="socketcan", channel=vcan0) as tx,
        can.Bus(
            interface="socketcan",
            channel=vcan0,
            can_filters=[{"can_id": 0x200, "can_mask": 0x7F0, "extended": False}],
        ) as rx,
    ):
        for i in range(0x1F8, 0x218):
            tx.send(can.Message(arbitration_id=i, data=[i & 0xFF], is_extended_id=False))
        tx.send(can.Message(arbitration_id=0x7FF, data=b"end", is_extended_id=False))
        got = recv_all(rx, 16, timeout=1.0)
    assert [m.arbitration_id for m in got] == list(range(0x200, 0x210))


@pytest.mark.vcan
def test_socketcan_periodic_send_through_bcm(vcan0):
    import can

    with (
        can.Bus(interface="socketcan", channel=vcan0) as tx,
        can.Bus(interface="socketcan", channel=vcan0) as rx,
    ):
        task = tx.send_periodic(
            can.Message(arbitration_id=0x0C0, data=b"\xaa\x55", is_extended_id=False), period=0.01
        )
        try:
            got = recv_all(rx, 10)
        finally:
            task.stop()
    assert len(got) == 10
    assert all(m.arbitration_id == 0x0C0 and bytes(m.data) == b"\xaa\x55" for m in got)


class LineReader:
    """Lines of a subprocess's stdout, read on a thread (no blocking reads)."""

    def __init__(self, stream):
        self.q: queue.Queue = queue.Queue()
        threading.Thread(target=self._run, args=(stream,), daemon=True).start()

    def _run(self, stream):
        for line in stream:
            self.q.put(line)
        self.q.put(None)

    def get(self, timeout: float = 10.0) -> str | None:
        try:
            return self.q.get(timeout=timeout)
        except queue.Empty:
            return None


@pytest.mark.vcan
def test_candump_records_python_can_traffic(vcan0):
    import can

    if shutil.which("candump") is None:
        pytest.fail("candump (Debian package can-utils) is not installed")
    PROBE, END = 0x7F0, 0x7F1
    dump = subprocess.Popen(["candump", "-L", vcan0], stdout=subprocess.PIPE, text=True)
    lines = LineReader(dump.stdout)
    try:
        with can.Bus(interface="socketcan", channel=vcan0, fd=fd_capable(vcan0)) as tx:
            # candump gives no ready signal: probe until it shows it is listening
            for _ in range(200):
                tx.send(can.Message(arbitration_id=PROBE, is_extended_id=False))
                line = lines.get(timeout=0.1)
                if line is not None and parse_candump_line(line)["arbitration_id"] == PROBE:
                    break
            else:
                pytest.fail("candump printed nothing for the probe frames")
            sent = [
                can.Message(arbitration_id=0x100 + i, data=bytes([i] * (i % 9)), is_extended_id=False)
                for i in range(20)
            ]
            sent.append(can.Message(arbitration_id=0x0CFE6CEE, data=b"\x11\x22", is_extended_id=True))
            if fd_capable(vcan0):
                sent.append(
                    can.Message(
                        arbitration_id=0x400,
                        data=bytes(range(48)),
                        is_fd=True,
                        bitrate_switch=True,
                        is_extended_id=False,
                    )
                )
            for m in sent:
                tx.send(m)
            tx.send(can.Message(arbitration_id=END, is_extended_id=False))
            logged = []
            while True:
                line = lines.get()
                assert line is not None, "candump stopped before the end marker"
                rec = parse_candump_line(line)
                if rec["arbitration_id"] == END:
                    break
                if rec["arbitration_id"] != PROBE:
                    logged.append(rec)
    finally:
        dump.terminate()
        dump.wait(timeout=10)
    assert len(logged) == len(sent)
    for s, r in zip(sent, logged):
        assert r["channel"] == vcan0
        assert (r["arbitration_id"], r["is_extended_id"], r["is_fd"]) == (
            s.arbitration_id,
            s.is_extended_id,
            s.is_fd,
        )
        assert r["data"] == bytes(s.data)
    assert logged[-1]["bitrate_switch"] == fd_capable(vcan0)
    stamps = [r["timestamp"] for r in logged]
    assert stamps == sorted(stamps)


ECHO = textwrap.dedent("""
    import sys, can
    with can.Bus(interface="socketcan", channel=sys.argv[1]) as bus:
        print("ready", flush=True)
        while True:
            m = bus.recv(timeout=30)
            if m is None or m.arbitration_id == 0x1FF:
                break
            if m.arbitration_id == 0x100:
                bus.send(can.Message(arbitration_id=0x101, data=m.data, is_extended_id=False))
""")


@pytest.mark.vcan
def test_cross_process_echo_over_vcan0(vcan0):
    """The daemon/emulator pattern: two processes talking over vcan0."""
    import can

    child = subprocess.Popen([sys.executable, "-c", ECHO, vcan0], stdout=subprocess.PIPE, text=True)
    try:
        with can.Bus(
            interface="socketcan",
            channel=vcan0,
            can_filters=[{"can_id": 0x101, "can_mask": 0x7FF, "extended": False}],
        ) as bus:
            assert child.stdout.readline().strip() == "ready"
            replies = []
            for i in range(25):
                bus.send(
                    can.Message(arbitration_id=0x100, data=i.to_bytes(2, "little"), is_extended_id=False)
                )
                r = bus.recv(timeout=10)
                assert r is not None, f"no echo for frame {i}"
                replies.append(int.from_bytes(r.data, "little"))
            bus.send(can.Message(arbitration_id=0x1FF, is_extended_id=False))
        assert child.wait(timeout=30) == 0
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert replies == list(range(25))


@pytest.mark.vcan
def test_guest_has_loopback_tcp_and_the_callers_python():
    with socket.create_server(("127.0.0.1", 0)) as srv:
        port = srv.getsockname()[1]
        with socket.create_connection(("127.0.0.1", port), timeout=10) as c:
            conn, _ = srv.accept()
            with conn:
                c.sendall(b"ping")
                assert conn.recv(4) == b"ping"
    # the repository's package imports from the same interpreter in a subprocess
    out = subprocess.run(
        [sys.executable, "-c", "import grc_hil, can, sys; print(sys.prefix)"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == sys.prefix


@pytest.mark.vcan
def test_roundtrip_benchmark_runs(vcan0):
    """tools/vcan_rig/roundtrip.py: every probe gets its echo (counts, not times)."""
    out = subprocess.run(
        [
            sys.executable,
            str(REPO / "tools" / "vcan_rig" / "roundtrip.py"),
            "--channel",
            vcan0,
            "--count",
            "40",
            "--warmup",
            "5",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res["count"] == 40 and res["lost"] == 0
    assert 0 < res["rtt_us"]["p50"] <= res["rtt_us"]["p99"] <= res["rtt_us"]["max"]
