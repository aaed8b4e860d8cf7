"""Zenoh access control: a real router process with tools/zenoh/secure/router.json5 (mutual
TLS, user/password, ACL), the daemon's own telemetry code on the daemon's credentials.

A peer without credentials (plain TCP, TLS without a client certificate, a wrong password)
gets no session, so no sample, no status and no way to move an axis; a dashboard sees
samples and status but its reference and reset go nowhere; the operator moves the axis and
resets it. The status a dashboard gets can be limited to what it needs.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

zenoh = pytest.importorskip("zenoh")

from rig import free_port  # noqa: E402

from grc_hil.inputs.remote import RemoteReference, RemoteReferenceConfig  # noqa: E402
from grc_hil.telemetry.records import Message  # noqa: E402
from grc_hil.telemetry.zenoh import ZenohTelemetry  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def secure(tmp_path_factory):
    pki = tmp_path_factory.mktemp("pki")
    port = free_port()
    subprocess.run(
        [
            sys.executable,
            str(ROOT / "tools/zenoh/make_test_pki.py"),
            str(pki),
            "--port",
            str(port),
            "--node",
            "rig1",
        ],
        check=True,
        capture_output=True,
        timeout=60,
    )
    router = subprocess.Popen(
        [sys.executable, str(ROOT / "tools/zenoh/router.py"), str(pki / "router.json5")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert router.stdout.readline().strip() == "ready", router.stderr.read()
        yield pki, port
    finally:
        router.terminate()
        router.wait(timeout=10)


def _config(pki: Path, role: str, edit=None):
    text = (pki / f"{role}.json5").read_text()
    if edit:
        text = edit(text)
    return zenoh.Config.from_json5(text)


class Daemon:
    """The daemon's side: ZenohTelemetry (status, reset, a remote reference on axis x) on the
    daemon's certificate and password, and a publisher of state records."""

    def __init__(self, pki: Path, status_view="full"):
        self.ref = RemoteReference(RemoteReferenceConfig(enabled=True, min=-1.0, max=1.0, deadman_ms=60_000))
        self.resets: list = []
        self.tel = ZenohTelemetry(
            "rig1",
            _config(pki, "daemon"),
            status=lambda: {
                "state": "RUNNING",
                "faults": [],
                "profile": {"x": "hda_wheel_motor"},
                "counters": {"sink_drops": 0},
                "axes": {"x": {"profile": "hda_wheel_motor", "state": "RUNNING", "fault": None}},
            },
            references={"x": self.ref},
            reset=lambda axis: (self.resets.append(axis) or True, "reset"),
            status_view=status_view,
        ).start(thread=False)

    def publish(self, n=20):
        for i in range(n):
            self.tel.write([Message("state", "x", time.time(), {"cycle": i})])
            time.sleep(0.01)

    def close(self):
        self.tel.close()


def _watch(session, daemon: Daemon) -> dict:
    """What `session` sees and changes: samples, a status reply, whether its reference and
    its reset reached the daemon."""
    got = []
    sub = session.declare_subscriber("grc/**", lambda s: got.append(str(s.key_expr)))
    time.sleep(0.5)
    daemon.publish()
    time.sleep(0.3)
    samples = len(got)  # before its own put, which its own subscriber receives locally
    status = [
        json.loads(r.ok.payload.to_bytes()) for r in session.get("grc/rig1/status", timeout=3.0) if r.ok
    ]
    accepted0, resets0 = daemon.ref.accepted, len(daemon.resets)
    session.put("grc/rig1/x/reference", b"0.5")
    time.sleep(0.5)
    reset = [json.loads(r.ok.payload.to_bytes()) for r in session.get("grc/rig1/reset", timeout=3.0) if r.ok]
    sub.undeclare()
    return {
        "samples": samples,
        "status": status,
        "moved": daemon.ref.accepted > accepted0,
        "reset_reached": len(daemon.resets) > resets0,
        "reset_replies": reset,
    }


@pytest.fixture
def daemon(secure):
    d = Daemon(secure[0])
    yield d
    d.close()


def test_operator_sees_moves_and_resets(secure, daemon):
    with zenoh.open(_config(secure[0], "operator")) as s:
        w = _watch(s, daemon)
    assert w["samples"] >= 20 and w["status"] and w["status"][0]["state"] == "RUNNING"
    assert w["moved"] and daemon.ref.latest()[0] == 0.5
    assert w["reset_reached"] and w["reset_replies"][0]["accepted"] is True


def test_dashboard_sees_but_changes_nothing(secure, daemon):
    with zenoh.open(_config(secure[0], "dashboard")) as s:
        w = _watch(s, daemon)
    assert w["samples"] >= 20 and w["status"] and w["status"][0]["state"] == "RUNNING"
    assert not w["moved"] and daemon.ref.received == 0
    assert not w["reset_reached"] and w["reset_replies"] == []


def _no_password(text: str) -> str:
    start = text.index("auth:")
    return text[:start] + text[text.index("}", text.index("}", start) + 1) + 1 :].lstrip(",")


@pytest.mark.parametrize(
    "name,edit",
    [
        ("plain tcp", lambda t: t.replace("tls/localhost", "tcp/localhost")),
        (
            "no client certificate",
            lambda t: t.replace("connect_certificate", "//").replace("connect_private_key", "//"),
        ),
        ("wrong password", lambda t: t.replace('password: "', 'password: "x')),
        ("no password", _no_password),
        ("operator's password, dashboard's certificate", None),
    ],
)
def test_peer_without_credentials_gets_nothing(secure, daemon, name, edit):
    pki, _ = secure
    if edit is None:  # a stolen password is not enough: the certificate's CN must match too
        op_pw = (pki / "operator.json5").read_text().split('password: "')[1].split('"')[0]
        text = (pki / "dashboard.json5").read_text()
        text = text.replace('user: "dashboard"', 'user: "operator"')
        text = (
            text.split('password: "')[0]
            + f'password: "{op_pw}"'
            + text.split('password: "')[1].split('"', 1)[1]
        )
        cfg = zenoh.Config.from_json5(text)
    else:
        cfg = _config(pki, "dashboard", edit)
    try:
        s = zenoh.open(cfg)
    except zenoh.ZError:
        return  # refused at the door: nothing seen, nothing changed
    try:
        w = _watch(s, daemon)
    finally:
        s.close()
    assert w["samples"] == 0 and w["status"] == [], (name, w)
    assert not w["moved"] and not w["reset_reached"], (name, w)
    assert daemon.ref.received == 0 and daemon.resets == []


def test_status_limited_to_what_a_dashboard_needs(secure):
    d = Daemon(secure[0], status_view="dashboard")
    try:
        with zenoh.open(_config(secure[0], "dashboard")) as s:
            time.sleep(0.3)
            body = next(
                json.loads(r.ok.payload.to_bytes()) for r in s.get("grc/rig1/status", timeout=3.0) if r.ok
            )
    finally:
        d.close()
    assert set(body) == {"schema", "node", "state", "faults", "axes"}
    assert body["axes"] == {"x": {"state": "RUNNING", "fault": None}}
