"""sd_notify protocol against real AF_UNIX datagram sockets (path and abstract namespace):
READY once after the first healthy cycle, WATCHDOG at half the watchdog interval and only
from a loop that makes progress, STATUS lines, STOPPING."""

from __future__ import annotations

import os
import socket
import threading
import time
import uuid

import pytest
from fakes import FakeBus, FakeController, make_axis

from grc_hil.runtime.clock import FakeClock, MonotonicClock
from grc_hil.runtime.loop import Loop, LoopConfig
from grc_hil.runtime.sdnotify import Notifier


@pytest.fixture(params=["path", "abstract"])
def notify_socket(request, tmp_path):
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    if request.param == "path":
        path = str(tmp_path / "notify")
        s.bind(path)
        env = path
    else:
        name = f"grc-hil-test-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        s.bind("\0" + name)
        env = "@" + name
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    yield s, env
    s.close()


def drain(s: socket.socket) -> list[str]:
    out = []
    s.setblocking(False)
    try:
        while True:
            out.append(s.recv(65536).decode())
    except BlockingIOError:
        pass
    finally:
        s.setblocking(True)
    return out


def test_notifier_noop_without_socket():
    n = Notifier({})
    assert not n.enabled
    assert n.ready() is False and n.watchdog() is False and n.watchdog_interval() is None


def test_notifier_messages(notify_socket):
    s, env = notify_socket
    n = Notifier({"NOTIFY_SOCKET": env, "WATCHDOG_USEC": "250000"})
    assert n.enabled and n.watchdog_interval() == 0.25
    assert n.ready("all\nfine")
    assert n.status("running 2 axes")
    assert n.watchdog()
    assert n.stopping()
    got = drain(s)
    assert got[0].split("\n")[0] == "READY=1"
    assert f"MAINPID={os.getpid()}" in got[0].split("\n")
    assert "STATUS=all fine" in got[0].split("\n")  # one line, newline folded
    assert got[1:] == ["STATUS=running 2 axes", "WATCHDOG=1", "STOPPING=1"]


def test_watchdog_pid_of_another_process_disables_pings(notify_socket):
    _, env = notify_socket
    n = Notifier({"NOTIFY_SOCKET": env, "WATCHDOG_USEC": "1000", "WATCHDOG_PID": "1"})
    assert n.watchdog_interval() is None


def test_loop_ready_once_watchdog_cadence_status_stopping(notify_socket):
    s, env = notify_socket
    bus = FakeBus()
    bus.missing = {"position"}
    count = [0]

    msgs = []

    def hook(_):
        # drain after every cycle: a unix datagram queue holds only a few messages
        msgs.extend(drain(s))
        count[0] += 1
        if count[0] == 20:
            bus.missing.clear()

    n = Notifier({"NOTIFY_SOCKET": env, "WATCHDOG_USEC": "100000"})  # ping every 50 ms
    loop = Loop(
        [make_axis(bus=bus)],
        LoopConfig(rate_hz=1000, spin_s=0.0),
        clock=FakeClock(0.0),
        notifier=n,
        idle_hooks=[hook],
    )
    loop.run(duration_s=2.0)
    msgs.extend(drain(s))
    assert n.errors == 0
    ready = [i for i, m in enumerate(msgs) if m.startswith("READY=1")]
    assert len(ready) == 1
    assert loop.ready_at_cycle == 21  # after cycle 20, the first healthy one
    pings = [i for i, m in enumerate(msgs) if m == "WATCHDOG=1"]
    assert 39 <= len(pings) <= 41 and len(pings) == loop.watchdog_pings  # 2 s / 50 ms
    assert pings[0] < ready[0]  # the loop was alive while waiting for sensors
    status = [m for m in msgs if m.startswith("STATUS=")]
    assert status[0].startswith("STATUS=waiting for sensors (a: position never received)")
    assert any(
        m.startswith("STATUS=running 1 axis at 1000 Hz, p99 wake ") and "0 faults" in m for m in status
    )
    assert msgs[-1].startswith("STOPPING=1")
    assert "STATUS=stopping: loop finished" in msgs[-1].split("\n")


class BlockingController(FakeController):
    def __init__(self):
        super().__init__()
        self.stall = threading.Event()
        self.entered = threading.Event()
        self.release = threading.Event()

    def update(self, x, ref):
        if self.stall.is_set():
            self.entered.set()
            self.release.wait()
            self.stall.clear()
        return super().update(x, ref)


def _wait_for(s, pred, timeout=10.0):
    s.settimeout(timeout)
    deadline = time.monotonic() + timeout
    seen = []
    while time.monotonic() < deadline:
        try:
            m = s.recv(65536).decode()
        except TimeoutError:
            break
        seen.append(m)
        if pred(seen):
            return seen
    raise AssertionError(f"condition not met; received {seen[-5:]}")


def test_no_watchdog_while_loop_stalled(notify_socket):
    s, env = notify_socket
    ctl = BlockingController()
    n = Notifier({"NOTIFY_SOCKET": env, "WATCHDOG_USEC": "20000"})  # ping every 10 ms
    loop = Loop(
        [make_axis(controller=ctl, max_age=10.0)],
        LoopConfig(rate_hz=200, spin_s=0.0),
        clock=MonotonicClock(),
        notifier=n,
    )
    th = threading.Thread(target=loop.run, daemon=True)
    th.start()
    try:
        _wait_for(s, lambda seen: sum(m == "WATCHDOG=1" for m in seen) >= 3)
        ctl.stall.set()
        assert ctl.entered.wait(10.0)
        pings_before = loop.watchdog_pings
        drain(s)  # everything sent before the stall began
        time.sleep(0.3)  # 30 watchdog intervals' worth
        during = drain(s)
        assert during == [], during
        assert loop.watchdog_pings == pings_before
        ctl.release.set()
        _wait_for(s, lambda seen: "WATCHDOG=1" in seen)
    finally:
        ctl.release.set()
        loop.request_stop("test done")
        th.join(10.0)
    assert not th.is_alive()
    assert loop.timing.overruns >= 1  # the stall was seen as an overrun
