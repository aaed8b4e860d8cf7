"""Real-time settings of the loop process: scheduling, CPU affinity, memory locking, GC.

`apply(RTConfig)` applies what was asked and returns a report: one line per setting saying
what was asked and what is in effect. When the process lacks the permission (EPERM from
sched_setscheduler, ENOMEM/EPERM from mlockall under a small RLIMIT_MEMLOCK, EINVAL for CPUs
that do not exist) the line says why and what to change; with `required: true` the first such
failure raises `RTError` (one line on the CLI, exit 2), otherwise it is a warning.

CPU wake-up latency (`cpu_dma_latency_us`): the file ``/dev/cpu_dma_latency`` is held open
with that value written for the daemon's lifetime (`RTReport.release` closes it). While it
is open, the kernel keeps every CPU out of the idle states whose exit latency exceeds the
value; 0 keeps them polling or in the shallowest state. A core that sleeps between cycles
then wakes in about a microsecond instead of up to a millisecond, at the price of the power
(and heat) of cores that never really idle: meant for dedicated real-time cores, not for a
laptop on battery. Unset (default): the kernel's own idle policy.

Garbage collection (`gc`):

* ``auto``   — Python's collector as usual (a collection can land inside a cycle);
* ``freeze`` — after start-up `gc.collect()` then `gc.freeze()`: everything allocated during
  set-up is moved out of the collector's sight, so collections are short;
* ``idle``   — freeze, then `gc.disable()`; the loop calls `GCControl.idle(slack)` after each
  cycle, which runs a young-generation collection only when the next deadline leaves enough
  slack, never inside a cycle. Collections that were due but had no slack are counted.
"""

from __future__ import annotations

import ctypes
import errno as _errno
import gc
import os
import resource
import struct
import sys
from dataclasses import dataclass, field
from typing import BinaryIO

from grc_hil.errors import ConfigError, InputError

MCL_CURRENT = 1  # Linux values on x86, arm, riscv
MCL_FUTURE = 2
PR_SET_TIMERSLACK = 29
PR_GET_TIMERSLACK = 30

_POLICIES = {"other": "SCHED_OTHER", "fifo": "SCHED_FIFO", "rr": "SCHED_RR"}
GC_MODES = ("auto", "freeze", "idle")
CPU_DMA_LATENCY = "/dev/cpu_dma_latency"
MAX_DMA_LATENCY_US = 2_000_000_000  # the PM QoS request is a signed 32-bit count of µs


class RTError(InputError):
    """A required real-time setting could not be applied."""


@dataclass
class RTConfig:
    policy: str = "other"  # other | fifo | rr
    priority: int = 0  # 1..99 for fifo/rr
    cpus: list[int] | None = None  # CPU affinity; None leaves it alone
    mlockall: bool = False
    gc: str = "auto"  # auto | freeze | idle
    gc_min_slack_s: float | None = None  # idle GC only when this much time is left (default ½ period)
    switch_interval_s: float | None = None  # sys.setswitchinterval: how long another thread
    # (a sink) may keep the GIL from the woken loop
    timer_slack_ns: int | None = None  # prctl(PR_SET_TIMERSLACK): sleep overshoot the kernel
    # may add to coalesce wake-ups (SCHED_OTHER default 50 µs)
    cpu_dma_latency_us: int | None = None  # held in /dev/cpu_dma_latency while running
    required: bool = False  # a setting that cannot be applied is fatal

    @classmethod
    def from_dict(cls, d: dict | None, source: str = "config", keypath: str = "realtime"):
        """Validate a config section (e.g. the `realtime:` mapping of the daemon config)."""
        d = {} if d is None else d
        if not isinstance(d, dict):
            raise ConfigError(source, keypath, f"must be a mapping, got {type(d).__name__}")
        known = {
            "policy",
            "priority",
            "cpus",
            "mlockall",
            "gc",
            "gc_min_slack_s",
            "switch_interval_s",
            "timer_slack_ns",
            "cpu_dma_latency_us",
            "required",
        }
        for k in d:
            if k not in known:
                raise ConfigError(
                    source, f"{keypath}.{k}", f"unknown key (known: {', '.join(sorted(known))})"
                )
        cfg = cls()
        pol = d.get("policy", "other")
        if pol not in _POLICIES:
            raise ConfigError(source, f"{keypath}.policy", f"{pol!r} is not one of {', '.join(_POLICIES)}")
        cfg.policy = pol
        prio = d.get("priority", 50 if pol in ("fifo", "rr") else 0)
        if not isinstance(prio, int) or isinstance(prio, bool):
            raise ConfigError(source, f"{keypath}.priority", f"must be an integer, got {prio!r}")
        lo, hi = (1, 99) if pol in ("fifo", "rr") else (0, 0)
        if not lo <= prio <= hi:
            raise ConfigError(
                source, f"{keypath}.priority", f"{prio} out of range {lo}..{hi} for policy {pol}"
            )
        cfg.priority = prio
        cpus = d.get("cpus")
        if cpus is not None:
            if isinstance(cpus, int) and not isinstance(cpus, bool):
                cpus = [cpus]
            if (
                not isinstance(cpus, list)
                or not cpus
                or not all(isinstance(c, int) and not isinstance(c, bool) and c >= 0 for c in cpus)
            ):
                raise ConfigError(
                    source, f"{keypath}.cpus", f"must be a non-empty list of CPU numbers, got {cpus!r}"
                )
        cfg.cpus = cpus
        for key in ("mlockall", "required"):
            v = d.get(key, getattr(cfg, key))
            if not isinstance(v, bool):
                raise ConfigError(source, f"{keypath}.{key}", f"must be true or false, got {v!r}")
            setattr(cfg, key, v)
        g = d.get("gc", "auto")
        if g not in GC_MODES:
            raise ConfigError(source, f"{keypath}.gc", f"{g!r} is not one of {', '.join(GC_MODES)}")
        cfg.gc = g
        s = d.get("gc_min_slack_s")
        if s is not None and (not isinstance(s, (int, float)) or isinstance(s, bool) or s < 0):
            raise ConfigError(source, f"{keypath}.gc_min_slack_s", f"must be a number >= 0, got {s!r}")
        cfg.gc_min_slack_s = s
        si = d.get("switch_interval_s")
        if si is not None and (
            not isinstance(si, (int, float)) or isinstance(si, bool) or not 1e-6 <= si <= 0.1
        ):
            raise ConfigError(
                source,
                f"{keypath}.switch_interval_s",
                f"must be a number of seconds in 1e-6..0.1, got {si!r}",
            )
        cfg.switch_interval_s = si
        ts = d.get("timer_slack_ns")
        if ts is not None and (not isinstance(ts, int) or isinstance(ts, bool) or ts < 1):
            raise ConfigError(source, f"{keypath}.timer_slack_ns", f"must be an integer >= 1, got {ts!r}")
        cfg.timer_slack_ns = ts
        dl = d.get("cpu_dma_latency_us")
        if dl is not None and (
            not isinstance(dl, int) or isinstance(dl, bool) or not 0 <= dl <= MAX_DMA_LATENCY_US
        ):
            raise ConfigError(
                source,
                f"{keypath}.cpu_dma_latency_us",
                f"must be an integer number of µs >= 0 (0 for dedicated cores), got {dl!r}",
            )
        cfg.cpu_dma_latency_us = dl
        return cfg


@dataclass
class RTReport:
    lines: list[str] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    applied: dict = field(default_factory=dict)
    #: files that hold a setting while open (/dev/cpu_dma_latency); keep the report alive
    #: for the daemon's lifetime and `release()` it at the end
    held: list[BinaryIO] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failures

    def release(self) -> None:
        """Close what holds a setting (the CPU latency request ends with it)."""
        while self.held:
            self.held.pop().close()


def _limit(res) -> str:
    soft, _hard = resource.getrlimit(res)
    return "infinity" if soft == resource.RLIM_INFINITY else str(soft)


def _libc():
    return ctypes.CDLL(None, use_errno=True)


def apply(
    cfg: RTConfig, *, osmod=os, libc=None, pid: int = 0, dma_latency_path: str = CPU_DMA_LATENCY
) -> RTReport:
    """Apply the settings to this process; return what was asked and what took effect.
    `osmod`/`libc`/`dma_latency_path` are injectable for tests."""
    rep = RTReport()

    def fail(what: str) -> None:
        if cfg.required:
            raise RTError(f"realtime: {what} (realtime.required is true)")
        rep.failures.append(what)
        rep.lines.append(f"warning: {what}")

    # scheduling
    if cfg.policy == "other":
        cur = osmod.sched_getscheduler(pid)
        rep.lines.append(f"scheduling: asked SCHED_OTHER (default), in effect {_policy_name(cur)}")
        rep.applied["policy"] = _policy_name(cur)
    else:
        pol = osmod.SCHED_FIFO if cfg.policy == "fifo" else osmod.SCHED_RR
        try:
            osmod.sched_setscheduler(pid, pol, osmod.sched_param(cfg.priority))
        except OSError as exc:
            hint = (
                "needs CAP_SYS_NICE or RLIMIT_RTPRIO >= priority (LimitRTPRIO= in the unit; "
                f"now {_limit(resource.RLIMIT_RTPRIO)})"
                if exc.errno == _errno.EPERM
                else _errno.errorcode.get(exc.errno or 0, str(exc.errno))
            )
            fail(
                f"scheduling: asked {_POLICIES[cfg.policy]} priority {cfg.priority}: "
                f"{_errno.errorcode.get(exc.errno or 0, '')} {exc.strerror}; {hint}"
            )
        else:
            got = osmod.sched_getscheduler(pid)
            prio = osmod.sched_getparam(pid).sched_priority
            rep.lines.append(
                f"scheduling: asked {_POLICIES[cfg.policy]} priority {cfg.priority},"
                f" in effect {_policy_name(got)} priority {prio}"
            )
            rep.applied["policy"] = _policy_name(got)
            rep.applied["priority"] = prio

    # CPU affinity
    if cfg.cpus is None:
        cur = sorted(osmod.sched_getaffinity(pid))
        rep.lines.append(f"affinity: not set, running on CPUs {_cpus(cur)}")
    else:
        try:
            osmod.sched_setaffinity(pid, set(cfg.cpus))
        except OSError as exc:
            avail = sorted(osmod.sched_getaffinity(pid))
            fail(
                f"affinity: asked CPUs {_cpus(cfg.cpus)}: {exc.strerror} "
                f"(this process may use CPUs {_cpus(avail)})"
            )
        else:
            cur = sorted(osmod.sched_getaffinity(pid))
            rep.lines.append(f"affinity: asked CPUs {_cpus(cfg.cpus)}, in effect {_cpus(cur)}")
            rep.applied["cpus"] = cur

    # memory locking
    if cfg.mlockall:
        lib = libc if libc is not None else _libc()
        rc = lib.mlockall(MCL_CURRENT | MCL_FUTURE)
        if rc != 0:
            e = ctypes.get_errno() if libc is None else getattr(lib, "errno", 0)
            fail(
                f"mlockall: asked MCL_CURRENT|MCL_FUTURE: {_errno.errorcode.get(e, e)} "
                f"{os.strerror(e) if e else ''}; needs CAP_IPC_LOCK or RLIMIT_MEMLOCK large "
                f"enough (LimitMEMLOCK=infinity in the unit; now {_limit(resource.RLIMIT_MEMLOCK)})"
            )
        else:
            rep.lines.append("mlockall: asked MCL_CURRENT|MCL_FUTURE, in effect (memory locked)")
            rep.applied["mlockall"] = True
    else:
        rep.lines.append("mlockall: not asked (pages may be swapped or faulted in during a cycle)")

    # GIL hand-over to the loop thread after its sleep
    if cfg.switch_interval_s is not None:
        sys.setswitchinterval(cfg.switch_interval_s)
        rep.applied["switch_interval_s"] = sys.getswitchinterval()
        rep.lines.append(
            f"gil: asked switch interval {cfg.switch_interval_s * 1e6:.0f} µs, in "
            f"effect {sys.getswitchinterval() * 1e6:.0f} µs"
        )
    else:
        rep.lines.append(f"gil: switch interval {sys.getswitchinterval() * 1e6:.0f} µs (default)")

    # timer slack
    if cfg.timer_slack_ns is not None:
        lib = libc if libc is not None else _libc()
        rc = lib.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(cfg.timer_slack_ns), 0, 0, 0)
        if rc != 0:
            e = ctypes.get_errno() if libc is None else getattr(lib, "errno", 0)
            fail(f"timer slack: asked {cfg.timer_slack_ns} ns: {_errno.errorcode.get(e, e)}")
        else:
            got = lib.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)
            rep.applied["timer_slack_ns"] = got
            rep.lines.append(f"timer slack: asked {cfg.timer_slack_ns} ns, in effect {got} ns")

    # idle-state exit latency of every CPU, for as long as the file stays open
    if cfg.cpu_dma_latency_us is not None:
        _hold_dma_latency(cfg.cpu_dma_latency_us, dma_latency_path, rep, fail)
    else:
        rep.lines.append(
            "cpu_dma_latency: not asked (idle CPUs may enter deep C-states; waking from one "
            "can take hundreds of µs)"
        )

    rep.lines.append(
        {
            "auto": "gc: auto (collections may run inside a cycle)",
            "freeze": "gc: freeze after start-up",
            "idle": "gc: frozen after start-up, disabled, young generation collected "
            "only in idle time after a cycle",
        }[cfg.gc]
    )
    return rep


def _hold_dma_latency(us: int, path: str, rep: RTReport, fail) -> None:
    try:
        f = open(path, "r+b", buffering=0)  # held open: the request lasts while it is
    except OSError as exc:
        hint = (
            "needs write access to it (root, or a udev rule giving the daemon's group "
            "rw: systemd/60-grc-hil-cpu-dma-latency.rules)"
            if exc.errno in (_errno.EACCES, _errno.EPERM)
            else "this kernel has no PM QoS device"
            if exc.errno == _errno.ENOENT
            else ""
        )
        fail(
            f"cpu_dma_latency: asked {us} µs: cannot open {path}: {exc.strerror}"
            + (f"; {hint}" if hint else "")
        )
        return
    try:
        f.write(struct.pack("=i", us))
        f.seek(0)
        raw = f.read(4)
    except OSError as exc:
        f.close()
        fail(f"cpu_dma_latency: asked {us} µs: writing {path} failed: {exc.strerror}")
        return
    rep.held.append(f)
    got = struct.unpack("=i", raw)[0] if len(raw) == 4 else None
    rep.applied["cpu_dma_latency_us"] = got
    rep.lines.append(
        f"cpu_dma_latency: asked {us} µs, in effect "
        + (f"{got} µs" if got is not None else "unknown")
        + f" ({path} held open while the daemon runs; idle CPUs stay out of deeper C-states, "
        "which costs power and heat)"
    )


def _policy_name(p: int) -> str:
    for name in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR", "SCHED_BATCH", "SCHED_IDLE"):
        if getattr(os, name, None) == p:
            return name
    return str(p)


def _cpus(cpus) -> str:
    return ",".join(str(c) for c in cpus)


class GCControl:
    """Garbage-collector policy of the loop (see the module docstring)."""

    def __init__(self, mode: str = "auto", min_slack_s: float | None = None):
        """`min_slack_s`: idle mode collects only with at least this much time left before
        the next deadline (None: the loop that owns it sets half its period)."""
        if mode not in GC_MODES:
            raise ValueError(f"gc mode {mode!r} is not one of {GC_MODES}")
        self.mode = mode
        self.min_slack_s = min_slack_s
        self.collections = 0
        self.deferred = 0
        self.max_pending = 0
        self._was_enabled = gc.isenabled()
        self._threshold0 = max(1, gc.get_threshold()[0])
        self._started = False

    def start(self) -> None:
        """Call once after set-up, before the first cycle."""
        if self.mode == "auto" or self._started:
            return
        self._started = True
        gc.collect()
        gc.freeze()
        if self.mode == "idle":
            gc.disable()

    def idle(self, slack_s: float) -> bool:
        """After a cycle, with `slack_s` seconds to the next deadline: collect when due and
        there is room. Returns True when a collection ran."""
        if self.mode != "idle":
            return False
        pending = gc.get_count()[0]
        if pending < self._threshold0:
            return False
        if pending > self.max_pending:
            self.max_pending = pending
        if slack_s < (self.min_slack_s or 0.0):
            self.deferred += 1
            return False
        c = gc.get_count()
        # older generations only when their own thresholds say so, like the automatic collector
        t = gc.get_threshold()
        gen = 2 if c[2] >= t[2] else 1 if c[1] >= t[1] else 0
        gc.collect(gen)
        self.collections += 1
        return True

    def stop(self) -> None:
        if self.mode == "idle" and self._was_enabled:
            gc.enable()
        if self._started:
            gc.unfreeze()
        self._started = False
