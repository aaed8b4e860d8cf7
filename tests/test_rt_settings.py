"""Real-time settings: validation, reports, clear failures on missing permission, GC policy."""

from __future__ import annotations

import errno
import gc
import os
import struct
import subprocess
import sys
import textwrap

import pytest
from fakes import FakeController, make_axis

from grc_hil.errors import ConfigError
from grc_hil.runtime.clock import FakeClock
from grc_hil.runtime.loop import Loop, LoopConfig
from grc_hil.runtime.rt import GCControl, RTConfig, RTError, apply


def test_from_dict_validates_with_key_paths():
    cfg = RTConfig.from_dict(
        {"policy": "fifo", "priority": 80, "cpus": [1], "mlockall": True, "gc": "idle", "required": True}
    )
    assert (cfg.policy, cfg.priority, cfg.cpus, cfg.mlockall, cfg.gc, cfg.required) == (
        "fifo",
        80,
        [1],
        True,
        "idle",
        True,
    )
    assert RTConfig.from_dict({"policy": "fifo"}).priority == 50
    bad = [
        ({"policy": "deadline"}, "realtime.policy"),
        ({"policy": "fifo", "priority": 120}, "realtime.priority"),
        ({"priority": 5}, "realtime.priority"),
        ({"cpus": []}, "realtime.cpus"),
        ({"cpus": ["0"]}, "realtime.cpus"),
        ({"mlockall": "yes"}, "realtime.mlockall"),
        ({"gc": "never"}, "realtime.gc"),
        ({"switch_interval_s": 1.0}, "realtime.switch_interval_s"),
        ({"timer_slack_ns": 0}, "realtime.timer_slack_ns"),
        ({"fifo": True}, "realtime.fifo"),
    ]
    for d, key in bad:
        with pytest.raises(ConfigError) as ei:
            RTConfig.from_dict(d, "grc-hil.yaml")
        assert ei.value.path == key and ei.value.source == "grc-hil.yaml"


class DenyingOS:
    """os-like module whose privileged calls fail the way an unprivileged process sees it."""

    SCHED_FIFO = os.SCHED_FIFO
    SCHED_RR = os.SCHED_RR
    sched_param = os.sched_param

    def sched_getscheduler(self, pid):
        return os.SCHED_OTHER

    def sched_getparam(self, pid):
        return os.sched_param(0)

    def sched_setscheduler(self, pid, pol, param):
        raise PermissionError(errno.EPERM, "Operation not permitted")

    def sched_getaffinity(self, pid):
        return {0, 1}

    def sched_setaffinity(self, pid, cpus):
        raise OSError(errno.EINVAL, "Invalid argument")


class DenyingLibc:
    errno = errno.ENOMEM

    def mlockall(self, flags):
        assert flags == 3
        return -1


def test_missing_permission_is_a_warning_by_default():
    cfg = RTConfig(policy="fifo", priority=70, cpus=[5], mlockall=True)
    rep = apply(cfg, osmod=DenyingOS(), libc=DenyingLibc())
    assert not rep.ok and len(rep.failures) == 3
    text = "\n".join(rep.lines)
    assert "warning: scheduling: asked SCHED_FIFO priority 70: EPERM" in text
    assert "CAP_SYS_NICE" in text and "LimitRTPRIO" in text
    assert "warning: affinity: asked CPUs 5" in text and "may use CPUs 0,1" in text
    assert "warning: mlockall" in text and "ENOMEM" in text and "LimitMEMLOCK=infinity" in text


def test_missing_permission_is_fatal_when_required():
    cfg = RTConfig(policy="fifo", priority=70, required=True)
    with pytest.raises(
        RTError,
        match=r"^realtime: scheduling: asked SCHED_FIFO priority 70: "
        r"EPERM .*realtime.required is true",
    ):
        apply(cfg, osmod=DenyingOS())


def test_defaults_report_without_changing_anything():
    before = os.sched_getaffinity(0)
    rep = apply(RTConfig())
    assert rep.ok
    assert rep.lines[0].startswith("scheduling: asked SCHED_OTHER (default), in effect SCHED_OTHER")
    assert rep.lines[1].startswith("affinity: not set, running on CPUs ")
    assert os.sched_getaffinity(0) == before


@pytest.mark.slow
def test_affinity_applied_for_real():
    cpus = sorted(os.sched_getaffinity(0))
    code = textwrap.dedent(f"""
        from grc_hil.runtime.rt import RTConfig, apply
        rep = apply(RTConfig(cpus=[{cpus[0]}]))
        print(rep.lines[1])
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == f"affinity: asked CPUs {cpus[0]}, in effect {cpus[0]}"


@pytest.mark.slow
def test_switch_interval_and_timer_slack_applied_for_real():
    code = textwrap.dedent("""
        from grc_hil.runtime.rt import RTConfig, apply
        rep = apply(RTConfig.from_dict({"switch_interval_s": 0.0002, "timer_slack_ns": 1000}))
        print("\\n".join(rep.lines))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "gil: asked switch interval 200 µs, in effect 200 µs" in out.stdout
    assert "timer slack: asked 1000 ns, in effect 1000 ns" in out.stdout


@pytest.mark.slow
@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to drop to an unprivileged user")
def test_unprivileged_process_gets_a_clear_message():
    """A real EPERM: the child drops to nobody, then asks for SCHED_FIFO and mlockall."""
    code = textwrap.dedent("""
        import os, resource, sys
        from grc_hil.runtime.rt import RTConfig, RTError, apply
        resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
        resource.setrlimit(resource.RLIMIT_MEMLOCK, (65536, 65536))
        os.setgroups([]); os.setgid(65534); os.setuid(65534)
        rep = apply(RTConfig(policy="fifo", priority=60, mlockall=True))
        print("\\n".join(rep.lines))
        try:
            apply(RTConfig(policy="fifo", priority=60, required=True))
        except RTError as exc:
            print("fatal:", exc)
            sys.exit(2)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd="/")
    assert out.returncode == 2, out.stderr
    assert "Traceback" not in out.stderr
    lines = out.stdout.splitlines()
    assert any(l.startswith("warning: scheduling: asked SCHED_FIFO priority 60: EPERM") for l in lines)
    assert any(l.startswith("warning: mlockall:") and "LimitMEMLOCK" in l for l in lines)
    assert lines[-1].startswith("fatal: realtime: scheduling: asked SCHED_FIFO priority 60: EPERM")


def test_gc_idle_collects_only_with_slack():
    g = GCControl("idle", min_slack_s=1e-3)
    try:
        g.start()
        assert not gc.isenabled()
        for _ in range(3 * gc.get_threshold()[0]):  # cyclic garbage only a collection frees
            a = []
            a.append(a)
        del a
        assert g.idle(slack_s=1e-4) is False and g.deferred == 1
        assert g.idle(slack_s=5e-3) is True and g.collections == 1
        assert gc.get_count()[0] < gc.get_threshold()[0]
    finally:
        g.stop()
    assert gc.isenabled()


def test_loop_runs_gc_in_idle_time_not_when_late():
    clock = FakeClock(0.0)
    ctl = FakeController(clock=clock, cost=0.0)
    loop = Loop(
        [make_axis(controller=ctl)], LoopConfig(rate_hz=1000, spin_s=0.0), clock=clock, gc=GCControl("idle")
    )
    keep = []

    def allocate(_):
        keep.append([[] for _ in range(50)])  # garbage-collector-tracked objects

    loop.idle_hooks.append(allocate)
    loop.run(max_cycles=200)
    assert loop.timing.gc_collections > 0 and loop.timing.gc_deferred == 0
    assert gc.isenabled()
    # now every cycle leaves less than half a period: collections deferred, never run
    clock2 = FakeClock(0.0)
    ctl2 = FakeController(clock=clock2, cost=0.8e-3)
    loop2 = Loop(
        [make_axis(controller=ctl2)],
        LoopConfig(rate_hz=1000, spin_s=0.0),
        clock=clock2,
        gc=GCControl("idle"),
        idle_hooks=[allocate],
    )
    loop2.run(max_cycles=200)
    assert loop2.timing.gc_collections == 0 and loop2.timing.gc_deferred > 0
    assert loop2.summary()["gc"]["max_pending"] > gc.get_threshold()[0]
    assert gc.isenabled()


# -- cpu_dma_latency -------------------------------------------------------------------

DMA = "/dev/cpu_dma_latency"


def _dma_now() -> int:
    with open(DMA, "rb") as f:
        return struct.unpack("=i", f.read(4))[0]


def _dma_writable() -> bool:
    return os.path.exists(DMA) and os.access(DMA, os.R_OK | os.W_OK)


def test_cpu_dma_latency_validated():
    assert RTConfig.from_dict({}).cpu_dma_latency_us is None
    assert RTConfig.from_dict({"cpu_dma_latency_us": 0}).cpu_dma_latency_us == 0
    for bad in (-1, "0", True, 1.5, 2**31):
        with pytest.raises(ConfigError) as ei:
            RTConfig.from_dict({"cpu_dma_latency_us": bad}, "grc-hil.yaml")
        assert ei.value.path == "realtime.cpu_dma_latency_us" and "dedicated cores" in str(ei.value)


def test_cpu_dma_latency_is_written_and_held_until_release(tmp_path):
    dev = tmp_path / "cpu_dma_latency"
    dev.write_bytes(struct.pack("=i", 2_000_000_000))
    rep = apply(RTConfig(cpu_dma_latency_us=20), dma_latency_path=str(dev))
    assert rep.ok and rep.applied["cpu_dma_latency_us"] == 20
    assert dev.read_bytes() == struct.pack("=i", 20)  # the binary s32 the kernel takes
    line = next(l for l in rep.lines if l.startswith("cpu_dma_latency:"))
    assert "asked 20 µs, in effect 20 µs" in line and "held open" in line and "power" in line
    (f,) = rep.held
    assert not f.closed  # the request lasts as long as the file is open
    rep.release()
    assert f.closed and rep.held == []
    # not asked: nothing opened, and the report says what that means
    rep = apply(RTConfig(), dma_latency_path=str(dev))
    assert rep.held == [] and any(l.startswith("cpu_dma_latency: not asked") for l in rep.lines)


def test_cpu_dma_latency_unavailable_is_reported_not_a_crash(tmp_path):
    missing = str(tmp_path / "no" / "cpu_dma_latency")
    rep = apply(RTConfig(cpu_dma_latency_us=0), dma_latency_path=missing)
    assert not rep.ok and rep.held == []
    assert any(
        l.startswith("warning: cpu_dma_latency: asked 0 µs: cannot open") and "No such file" in l
        for l in rep.lines
    )
    with pytest.raises(RTError, match=r"^realtime: cpu_dma_latency: asked 0 µs: cannot open"):
        apply(RTConfig(cpu_dma_latency_us=0, required=True), dma_latency_path=missing)


@pytest.mark.slow
@pytest.mark.skipif(not _dma_writable(), reason="needs read-write access to /dev/cpu_dma_latency (root)")
def test_cpu_dma_latency_denied_to_an_unprivileged_process_names_the_fix():
    code = textwrap.dedent("""
        import os
        from grc_hil.runtime.rt import RTConfig, apply
        os.setgroups([]); os.setgid(65534); os.setuid(65534)
        print("\\n".join(apply(RTConfig(cpu_dma_latency_us=0)).lines))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd="/")
    assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr
    line = next(l for l in out.stdout.splitlines() if "cpu_dma_latency" in l)
    assert line.startswith("warning: cpu_dma_latency: asked 0 µs: cannot open /dev/cpu_dma_latency")
    assert "udev rule" in line


@pytest.mark.slow
@pytest.mark.skipif(not _dma_writable(), reason="needs read-write access to /dev/cpu_dma_latency (root)")
def test_daemon_holds_cpu_dma_latency_while_it_runs(tmp_path):
    before = _dma_now()
    if before <= 5:
        pytest.skip(f"another process already holds /dev/cpu_dma_latency at {before} µs")
    cfg = tmp_path / "run.yaml"
    cfg.write_text(
        textwrap.dedent(f"""
            node: t
            loop: {{rate_hz: 100}}
            realtime: {{cpu_dma_latency_us: 5}}
            axes:
              - {{name: m, profile: universal_motor_eda, bus: "inproc:name=dma-{os.getpid()}"}}
        """)
    )
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    p = subprocess.Popen(
        [sys.executable, "-m", "grc_hil.cli", "run", str(cfg), "--duration", "1.5"],
        cwd=root,
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
    )
    try:
        line = ""
        for line in p.stderr:  # reported at start with the other realtime settings
            if "cpu_dma_latency" in line:
                break
        assert line.startswith("grc-hil run: realtime: cpu_dma_latency: asked 5 µs, in effect")
        during = _dma_now()
        rest = p.stderr.read()
        assert p.wait(timeout=30) == 0, rest
    finally:
        p.kill()
    assert during <= 5  # the system-wide request is the smallest one held
    assert _dma_now() == before  # released when the daemon ends
