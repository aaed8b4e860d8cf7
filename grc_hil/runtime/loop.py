"""The cyclic executive: read → update → write → publish for every axis, once per period.

Deadlines are absolute on the monotonic clock: cycle k is due at ``start + k·period``
(never ``now + period``), so wake-up jitter never accumulates into drift, however long the
loop runs. The loop sleeps until `spin_s` before the deadline and busy-waits the rest.

One cycle, for all axes in one pass:

* **read** — `Bus.read(now)` of every axis;
* **update** — health checks and state transitions (grc_hil/safety.py), then for RUNNING axes
  the state vector x from the samples, the reference (x_d, ẋ_d, ẍ_d) at the axis' control time,
  and `Controller.update(x, ref)`;
* **write** — every command confined to the profile's [u_min, u_max] (independent of the
  controller's own saturation), a non-finite value replaced by the safe command, and the safe
  command whenever the axis is not RUNNING; then `Bus.write`;
* **publish** — one flat tuple per axis offered to every `Sink`
  (grc_hil.runtime.records; never blocks, builds no dict and no JSON; refused records are
  counted as drops). After the cycle, outside its timed stages, one `LOOP` record with the
  cycle's timing and the overrun/missed/late counters; then each sink gets the rest of the
  idle window (`Sink.idle`) to turn records into messages.

Overrun: a cycle that ends after the next deadline. Policy ``skip`` moves on to the first
deadline still in the future and counts the skipped ones as missed; ``catch_up`` runs the
late cycles at once, up to `catch_up_max` behind, then skips the rest.

The clock is injectable (`MonotonicClock` for service, `FakeClock` for tests and
simulations). A simulation also passes a `Lockstep`: the far side of the bus (emulator and
plant), which the loop steps in its own thread after each cycle's write, so the next read
sees exactly one period of plant motion. `grc-hil sim`, `reproduce`, `tune` and `bench` run
this same loop that way; nothing else differs from `grc-hil run`. Timing statistics: grc_hil/timing.py. Safety: grc_hil/safety.py.
Real-time settings: grc_hil/rt.py. Service manager: grc_hil/sdnotify.py.
"""

from __future__ import annotations

import logging
import math
import signal
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

from grc_hil.config.profile import MAX_RATE_HZ  # the same bound as a profile's rate_hz
from grc_hil.errors import ConfigError
from grc_hil.files import bounded_number
from grc_hil.runtime.axis import AxisPorts, AxisRuntime, limit_into
from grc_hil.runtime.clock import Clock, MonotonicClock
from grc_hil.runtime.handoff import Sink
from grc_hil.runtime.records import AXIS, EVENT, LOOP, START, TIMING, AxisInfo
from grc_hil.runtime.rt import GCControl
from grc_hil.runtime.safety import AxisState, Fault, Supervisor
from grc_hil.runtime.sdnotify import Notifier
from grc_hil.runtime.timing import STAGES, LoopTiming

log = logging.getLogger(__name__)

RUNNING = AxisState.RUNNING
#: sinks stop this long before the loop's next wake-up (Sink.idle)
SINK_MARGIN_S = 100e-6


# ---------------------------------------------------------------------------------------
# configuration
OVERRUN_POLICIES = ("skip", "catch_up")
MAX_STATS_WINDOW = 1_000_000  # cycles kept for the timing percentiles (16 min at 1 kHz)


@dataclass
class LoopConfig:
    rate_hz: float = 1000.0
    spin_s: float = 200e-6  # busy-wait this long before each deadline
    overrun: str = "skip"  # skip | catch_up
    catch_up_max: int = 10  # catch_up: beyond this many late cycles, skip the rest
    stats_window: int = 10000  # cycles in the sliding statistics window
    status_interval_s: float = 1.0  # STATUS= and timing records this often
    overrun_log_interval_s: float = 1.0  # at most one overrun log line per interval
    start_delay_s: float = 0.0  # first deadline this long after run() starts
    reset_wait_s: float = 1.0  # a reset waits this long for a faulted drive to recover
    node: str = "grc"

    def __post_init__(self):
        def num(key, lo, hi, integer=False, lo_open=False):
            v = bounded_number(getattr(self, key), "loop", key, lo, hi, integer=integer, lo_open=lo_open)
            setattr(self, key, v)

        num("rate_hz", 0.0, MAX_RATE_HZ, lo_open=True)
        if self.overrun not in OVERRUN_POLICIES:
            raise ConfigError(
                "loop", "overrun", f"{self.overrun!r} is not one of {', '.join(OVERRUN_POLICIES)}"
            )
        num("spin_s", 0.0, 1.0)
        if self.spin_s > 1.0 / self.rate_hz:
            raise ConfigError(
                "loop",
                "spin_s",
                f"must be within 0..period ({1e6 / self.rate_hz:.0f} µs), got {self.spin_s!r}",
            )
        num("catch_up_max", 0, 10_000, integer=True)
        num("stats_window", 1, MAX_STATS_WINDOW, integer=True)
        if self.status_interval_s != math.inf:  # inf: never (lockstep simulation)
            num("status_interval_s", 0.0, 3600.0, lo_open=True)
        num("overrun_log_interval_s", 0.0, 3600.0)
        num("start_delay_s", 0.0, 3600.0)
        if not (
            isinstance(self.reset_wait_s, (int, float))
            and not isinstance(self.reset_wait_s, bool)
            and 0 <= self.reset_wait_s <= 60
        ):
            raise ConfigError("loop", "reset_wait_s", f"must be within 0..60 s, got {self.reset_wait_s!r}")

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz


class Lockstep(Protocol):
    """The far side of the bus, stepped by the loop in simulated time (grc_hil.analysis.sim).

    `start(now)` runs once before the first cycle (the device publishes its initial sensor
    values); `step(k, now)` runs after cycle k's write and before cycle k+1's read, with
    `now` the cycle's wake time. The loop does not catch what they raise: an exception ends
    the run (after the safe command is written and the sinks are closed)."""

    def start(self, now: float) -> None: ...
    def step(self, k: int, now: float) -> None: ...


class _RateLimitedLog:
    """At most one message per interval; the next one says how many were suppressed."""

    def __init__(self, logger: logging.Logger, interval_s: float):
        self.logger = logger
        self.interval = interval_s
        self.last = -math.inf
        self.suppressed = 0

    def __call__(self, now: float, level: int, msg: str) -> bool:
        if now - self.last < self.interval:
            self.suppressed += 1
            return False
        if self.suppressed:
            msg = f"{msg} ({self.suppressed} similar messages suppressed)"
            self.suppressed = 0
        self.last = now
        self.logger.log(level, msg)
        return True


# ---------------------------------------------------------------------------------------
# the loop
class Loop:
    """The cyclic executive for one or more axes.

    Records offered to sinks: the tuples of grc_hil.runtime.records (START once, AXIS per
    axis per cycle, LOOP per cycle, EVENT, TIMING every `status_interval_s` and at stop).
    """

    def __init__(
        self,
        axes: Sequence[AxisPorts],
        config: LoopConfig | None = None,
        *,
        clock: Clock | None = None,
        sinks: Sequence[Sink] = (),
        notifier: Notifier | None = None,
        gc: GCControl | None = None,
        idle_hooks: Sequence[Callable[[float], None]] = (),
        close_buses: bool = False,
        logger: logging.Logger | None = None,
        lockstep: Lockstep | None = None,
    ):
        if not axes:
            raise ConfigError("loop", "axes", "no axes configured")
        self.config = cfg = config or LoopConfig()
        self.clock = clock or MonotonicClock()
        self.sinks = list(sinks)
        self.notifier = notifier if notifier is not None else Notifier({})
        self.gc = gc or GCControl("auto")
        if self.gc.min_slack_s is None:  # realtime.gc_min_slack_s unset: half the period
            self.gc.min_slack_s = 0.5 * cfg.period
        self.idle_hooks = list(idle_hooks)
        self.close_buses = close_buses
        self.lockstep = lockstep
        # a lockstep run's time is simulated: its stage durations are not measurements, so
        # the per-stage statistics are not kept (counters, overruns and records are)
        self._timed = lockstep is None
        self.log = logger or log
        self._axes = [AxisRuntime(p) for p in axes]
        self._period = cfg.period
        self._verdicts: list[Fault | None] = [None] * len(self._axes)
        self.supervisor = Supervisor(
            [a.safety for a in self._axes],
            on_event=self._event,
            on_running=self._on_running,
            on_reset=self._on_reset,
            reset_wait_s=cfg.reset_wait_s,
        )
        self.timing = LoopTiming(cfg.stats_window)
        self.sink_drops = 0
        # wake, wake latency and stage times of the last cycle (for its LOOP record)
        self._last = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._overrun_log = _RateLimitedLog(self.log, cfg.overrun_log_interval_s)
        self._stop = False
        self._stop_reason = ""
        self._sig_reset = False
        self._k = 0
        self._start = math.nan  # monotonic time of cycle 0's deadline, set by run()
        self._ready_sent = False
        self.ready_at_cycle: int | None = None
        self.watchdog_pings = 0
        wd = self.notifier.watchdog_interval()
        self._wd_every = None if wd is None else wd / 2.0
        self._wd_last = -math.inf
        self._status_last = -math.inf
        self._status_phase: int | None = None
        self._status_parts: dict = {}
        self._now_event = 0.0
        self.exit_code = 0

    # -- requests (thread-safe) ---------------------------------------------------------------
    def request_stop(self, reason: str = "stop requested") -> None:
        """Stop at the end of the current cycle (safe from signal handlers and other threads)."""
        self._stop_reason = self._stop_reason or reason
        self._stop = True

    def signal_reset(self) -> None:
        """Reset every faulted axis at the next cycle; safe to call from a signal handler
        (sets a flag only, takes no lock)."""
        self._sig_reset = True

    def request_reset(self, axis: str | None = None):
        """Clear a latched FAULT when healthy; returns a Future of (accepted, text)."""
        return self.supervisor.request_reset(axis)

    def request_start(self, axis: str | None = None):
        return self.supervisor.request_start(axis)

    @property
    def axes(self) -> tuple[AxisRuntime, ...]:
        """Each axis' loop-side state (samples, x, ref, u_raw, u, safety) as the last cycle
        left it. Read it between cycles (a `Lockstep`, an idle hook); never write it."""
        return tuple(self._axes)

    def axis_state(self, name: str) -> AxisState:
        return self._axes[self.supervisor.index[name]].safety.state

    def axis_fault(self, name: str) -> Fault | None:
        return self._axes[self.supervisor.index[name]].safety.fault

    def axis_reference(self, name: str) -> tuple[float, float, float] | None:
        """The reference (x_d, ẋ_d, ẍ_d) the axis' controller got in the last cycle; None
        when it did not run (not RUNNING). Safe from other threads (one tuple, replaced)."""
        ref = self._axes[self.supervisor.index[name]].ref
        return (ref[0], ref[1], ref[2]) if ref is not None else None

    # -- callbacks ------------------------------------------------------------------------------
    def _event(self, level: str, axis: str | None, code: str, text: str) -> None:
        lvl = {"info": logging.INFO, "warning": logging.WARNING, "error": logging.ERROR}[level]
        self.log.log(lvl, "%s%s", f"axis {axis}: " if axis else "", text)
        self._offer((EVENT, self._now_event, level, axis, code, text))

    def _on_running(self, i: int) -> None:
        a = self._axes[i]
        a.k_run = self._k  # reference time restarts at 0 on every entry to RUNNING
        a.p.controller.reset()  # no stale integrators / adaptive gains
        st = a.p.start
        if st is not None and a.x is not None:
            # a planned program starts from where the axis is (an approach, if needed)
            ref, T = st.enter(a.x[0], self._period)
            a.reference = ref.sample
            if T > 0:
                spec = a.p.spec
                unit = f" {spec.states[0].unit}" if spec is not None else ""
                self._event(
                    "info",
                    a.p.name,
                    "approach",
                    f"approach: x1 = {a.x[0]:.6g}{unit} to the program's start {st.x0:.6g}{unit} "
                    f"in {T:.3g} s, then the program",
                )

    def _on_reset(self, i: int) -> bool:
        """A reset request found axis i's device faulted: ask the bus to reset it (CiA 402
        fault reset), if it can."""
        return bool(self._axes[i].p.bus.fault_reset())

    def _offer(self, rec: tuple) -> None:
        for s in self.sinks:
            try:
                ok = s.offer(rec)
            except Exception:
                ok = False
            if not ok:
                self.sink_drops += 1

    # -- one cycle ------------------------------------------------------------------------------
    def _cycle(self, k: int, t_nom: float, wake: float) -> None:
        clock = self.clock
        axes = self._axes
        sup = self.supervisor
        self._now_event = wake
        if self._sig_reset:
            self._sig_reset = False
            sup.request_reset(None)
        # read
        for a in axes:
            try:
                a.samples = a.bus.read(wake)
                a.read_error = None
            except Exception as exc:
                a.samples = {}
                a.read_error = f"{type(exc).__name__}: {exc}"
        t1 = clock.now()
        # update: health verdicts, transitions, control
        verdicts = self._verdicts
        i = 0
        for a in axes:
            s = a.safety
            v = None
            if a.read_error is not None:
                v = Fault("bus_read", f"read failed: {a.read_error}", t1)
            else:
                try:
                    v = s.check_bus(a.bus.health, t1)
                except Exception as exc:
                    v = Fault("bus_read", f"health unavailable: {exc}", t1)
            if v is None:
                v = s.check_samples(a.samples, t1)
            a.x = None
            if v is None:
                try:
                    x = a.state_of(a.samples)
                    a.x = x
                    v = s.check_state(x, t1)
                except Exception as exc:
                    v = Fault("state_error", f"state mapping failed: {type(exc).__name__}: {exc}", t1)
            a.verdict = v
            verdicts[i] = v
            i += 1
        sup.take_requests()
        sup.transition(verdicts, t1)
        period = self._period
        i = 0
        for a in axes:
            a.u_raw = None
            a.ref = None
            if a.safety.state is RUNNING:
                try:
                    ref = a.reference((k - a.k_run) * period)
                    a.ref = ref
                    u = a.controller.update(a.x, ref)  # type: ignore[arg-type]  # RUNNING: x is set
                    if len(u) != a.n_commands:
                        raise ValueError(f"returned {len(u)} values for {a.n_commands} commands")
                    a.u_raw = u
                except Exception as exc:
                    sup.fault(i, Fault("controller_error", f"{type(exc).__name__}: {exc}", t1))
            i += 1
        t2 = clock.now()
        # write: limits enforced here, whatever the controller did; into the axis'
        # preallocated command list and dict
        i = 0
        for a in axes:
            u = a.u
            if a.u_raw is not None and a.safety.state is RUNNING:
                nclip, nbad = limit_into(a.u_raw, a.u_min, a.u_max, a.safe, u)
                a.clipped = nclip
                if nbad:
                    a.nonfinite += nbad
                    sup.fault(
                        i,
                        Fault(
                            "nonfinite_command",
                            f"controller returned {list(a.u_raw)!r}; safe command written",
                            t2,
                        ),
                    )
                    u[:] = a.safe
            else:
                u[:] = a.safe
                a.clipped = 0
            cmd = a.cmd
            for name, value in zip(a.names, u):
                cmd[name] = value
            try:
                a.bus.write(cmd, t2)
            except Exception as exc:
                a.write_errors += 1
                sup.fault(i, Fault("bus_write", f"write failed: {type(exc).__name__}: {exc}", t2))
            i += 1
        # publish (t3, t4: the stage times, read only where they are measurements)
        timed = self._timed
        t3 = clock.now() if timed else t2
        if self.sinks:
            self._publish(k, wake)
        tm = self.timing
        if timed:
            t4 = clock.now()
            d_read, d_update, d_write, d_pub, d_total = t1 - wake, t2 - t1, t3 - t2, t4 - t3, t4 - wake
            tm.read.add(d_read)
            tm.update.add(d_update)
            tm.write.add(d_write)
            tm.publish.add(d_pub)
            tm.total.add(d_total)
            self._last = (wake, wake - t_nom - self._start, d_read, d_update, d_write, d_pub, d_total)
        else:  # simulated time: no durations to report (see _timed)
            self._last = (wake, wake - t_nom - self._start, 0.0, 0.0, 0.0, 0.0, 0.0)
        tm.cycles += 1

    def _publish(self, k: int, wake: float) -> None:
        """The publish stage: one flat tuple per axis (records.AXIS), snapshots only."""
        offer = self._offer
        for i, a in enumerate(self._axes):
            s = a.safety
            st = s.state
            diag = ()
            if st is RUNNING and a.p.diagnostics:
                try:
                    diag = a.p.controller.snapshot()
                except Exception:
                    diag = ()
            x, ref, ur = a.x, a.ref, a.u_raw
            offer(
                (
                    AXIS,
                    k,
                    wake,
                    i,
                    a.k_run,
                    st,
                    s.fault,
                    a.clipped,
                    None if x is None else tuple(x),
                    None if ref is None else tuple(ref),
                    None if ur is None else tuple(ur),
                    tuple(a.u),
                    diag,
                )
            )

    def _publish_start(self, start: float) -> None:
        """The START record: node, rate, log-time offset and what names each axis' numbers."""
        infos = tuple(
            AxisInfo.of(a.p.name, a.p.commands, a.p.u_min, a.p.u_max, a.p.spec, a.p.integral_layers)
            for a in self._axes
        )
        self._offer((START, self.config.node, self.config.rate_hz, self.clock.wall_offset(), start, infos))

    def _publish_loop(self, k: int) -> None:
        """The LOOP record of cycle k, after the overrun check (so it counts this cycle)."""
        tm = self.timing
        stamp, wl, rd, up, wr, pb, tot = self._last
        self._offer(
            (LOOP, k, stamp, wl, rd, up, wr, pb, tot, tm.overruns, tm.missed, tm.late, self.sink_drops)
        )

    # -- reporting ------------------------------------------------------------------------------
    def status_line(self, wake_p99: float | None = None, cycle_p99: float | None = None) -> str:
        """One line for `systemctl status` (sd_notify STATUS=); p99s in s over the window
        (computed here when not given)."""
        n = len(self._axes)
        c = self.supervisor.counts()
        w_p99 = self.timing.wake.window_summary()["p99"] if wake_p99 is None else wake_p99
        c_p99 = self.timing.total.window_summary()["p99"] if cycle_p99 is None else cycle_p99
        faults = sum(a.safety.faults for a in self._axes)
        axes = "axis" if n == 1 else "axes"
        if c["STOPPING"]:
            head = f"stopping {n} {axes}"
        elif c["INIT"] == n:
            waits = [f"{a.p.name}: {a.safety.waiting.text}" for a in self._axes if a.safety.waiting]
            head = "waiting for sensors" + (f" ({'; '.join(waits)})" if waits else "")
        else:
            if c["RUNNING"] == n:
                head = f"running {n} {axes}"
            else:
                parts = [f"{v} {k.lower() if k != 'FAULT' else 'faulted'}" for k, v in c.items() if v]
                head = f"{n} {axes}: {', '.join(parts)}"
        fmt = lambda v: "-" if not math.isfinite(v) else f"{v * 1e6:.0f}"
        line = (
            f"{head} at {self.config.rate_hz:g} Hz, p99 wake {fmt(w_p99)} µs, "
            f"p99 cycle {fmt(c_p99)} µs, {self.timing.overruns} overruns, "
            f"{self.timing.missed} missed, {faults} faults"
        )
        faulted = [f"{a.p.name}: {a.safety.fault.code}" for a in self._axes if a.safety.fault]
        if faulted:
            line += f" [FAULT {', '.join(faulted)}]"
        return line

    def summary(self) -> dict:
        return {
            "node": self.config.node,
            "rate_hz": self.config.rate_hz,
            "overrun_policy": self.config.overrun,
            "timing": self.timing.summary(),
            "states": {a.p.name: a.safety.state.value for a in self._axes},
            "faults": {a.p.name: a.safety.faults for a in self._axes},
            "sink_drops": self.sink_drops,
            "watchdog_pings": self.watchdog_pings,
            "gc": {
                "mode": self.gc.mode,
                "collections": self.gc.collections,
                "deferred": self.gc.deferred,
                "max_pending": self.gc.max_pending,
            },
        }

    def _after_cycle(self, now: float, next_deadline: float) -> None:
        """Bookkeeping outside the timed cycle: loop record, service manager, status, GC,
        idle hooks, then the sinks' share of the idle window."""
        if self.sinks:
            self._publish_loop(self._k)
        if not self._ready_sent and self.supervisor.all_healthy():
            self._ready_sent = True
            self.ready_at_cycle = self.timing.cycles
            self.notifier.ready(self.status_line())
            self.log.info("ready: %s", self.status_line())
        # watchdog only from here: a loop stuck inside a cycle sends nothing
        if self._wd_every is not None and now - self._wd_last >= self._wd_every:
            self._wd_last = now
            if self.notifier.watchdog():
                self.watchdog_pings += 1
        # status and timing record: one stage's statistics per cycle (≈50 µs each), so the
        # summary never takes a whole cycle's slack at once
        if self._status_phase is None and now - self._status_last >= self.config.status_interval_s:
            self._status_last = now
            self._status_phase = 0
            self._status_parts = {"unit": "us"}
        if self._status_phase is not None:
            if self.sinks or STAGES[self._status_phase] in ("wake", "total"):
                name = STAGES[self._status_phase]
                self._status_parts[name] = self.timing.stage_summary(name)
            self._status_phase += 1
            if self._status_phase == len(STAGES):
                self._status_phase = None
                parts = self._status_parts
                line = self.status_line(
                    parts["wake"]["window"]["p99"] * 1e-6, parts["total"]["window"]["p99"] * 1e-6
                )
                self.notifier.status(line)
                if self.sinks:
                    parts.update(self.timing.counters())
                    self._offer((TIMING, now, line, parts, self._states(), self.sink_drops))
        for h in self.idle_hooks:
            h(next_deadline)
        if self.gc.mode == "idle":
            slack = next_deadline - self.clock.now()
            if self.gc.idle(slack):
                self.timing.gc_collections += 1
            self.timing.gc_deferred = self.gc.deferred
        if self.sinks:
            until = next_deadline - self.config.spin_s - SINK_MARGIN_S
            now_fn = self.clock.now
            for s in self.sinks:
                s.idle(until, now_fn)

    def _states(self) -> tuple:
        return tuple((a.p.name, a.safety.state.value) for a in self._axes)

    # -- run ----------------------------------------------------------------------------------------
    def run(self, *, max_cycles: int | None = None, duration_s: float | None = None) -> int:
        """Run until `request_stop` (or a signal, see `install_signal_handlers`), or
        `max_cycles` executed cycles, or `duration_s` of nominal time. Then every axis goes to
        STOPPING, the safe command is written, sinks are closed (flushed) and 0 is returned."""
        cfg = self.config
        clock = self.clock
        period = cfg.period
        tm = self.timing
        self.gc.start()
        start = clock.now() + cfg.start_delay_s
        self._start = start
        lockstep = self.lockstep
        timed = self._timed
        if self.sinks:
            self._publish_start(start)
        # nothing to do after a cycle once ready and the first status is out: no sinks, no
        # watchdog, no periodic status, no idle hooks, no idle-time GC (a lockstep simulation)
        quiet = (
            not self.sinks
            and self._wd_every is None
            and cfg.status_interval_s == math.inf
            and not self.idle_hooks
            and self.gc.mode != "idle"
        )
        # the per-cycle names, looked up once
        now_fn, wait_until = clock.now, clock.wait_until
        spin_s = cfg.spin_s
        self._period = period
        cycle = self._cycle
        step = lockstep.step if lockstep is not None else None
        wake_add = tm.wake.add
        settled = False  # quiet, ready and the first status out: nothing left for _after_cycle
        k = 0
        try:
            if lockstep is not None:
                lockstep.start(start)
            # `while True` and a break, not `while not self._stop`: CPython 3.11 specializes a
            # function run once only on an unconditional backward jump; a `while cond` loop
            # stays generic bytecode (1.6× the time per iteration of a small loop body)
            while True:
                if self._stop:
                    break
                if max_cycles is not None and tm.cycles >= max_cycles:
                    break
                if duration_s is not None and k * period >= duration_s:
                    break
                deadline = start + k * period
                wake = wait_until(deadline, spin_s)
                if timed:
                    wake_add(wake - deadline)
                if wake - deadline >= period:
                    tm.late += 1
                self._k = k
                cycle(k, k * period, wake)
                if step is not None:
                    step(k, wake)
                end = now_fn()
                k += 1
                nxt = start + k * period
                if end > nxt:
                    tm.overruns += 1
                    behind = int((end - nxt) // period) + 1  # deadlines already passed
                    if cfg.overrun == "skip":
                        skip = behind
                    else:
                        skip = max(0, behind - cfg.catch_up_max)
                    k += skip
                    tm.missed += skip
                    msg = (
                        f"overrun: cycle {k - skip - 1} ended "
                        f"{(end - (nxt - period)) * 1e6:.0f} µs after its deadline "
                        f"(period {period * 1e6:.0f} µs), {behind} deadline(s) passed, "
                        f"{skip} skipped ({cfg.overrun}); {tm.overruns} overruns so far"
                    )
                    if self._overrun_log(end, logging.WARNING, msg) and self.sinks:
                        self._offer((EVENT, end, "warning", None, "overrun", msg))
                    nxt = start + k * period
                if not settled:
                    # once settled, a quiet loop stays so: no status is ever due again
                    settled = (
                        quiet
                        and self._ready_sent
                        and self._status_phase is None
                        and self._status_last > -math.inf
                    )
                    if not settled:
                        self._after_cycle(end, nxt)
        finally:
            self._shutdown()
        return self.exit_code

    def _shutdown(self) -> None:
        reason = self._stop_reason or "loop finished"
        now = self.clock.now()
        self._now_event = now
        self.notifier.stopping(f"stopping: {reason}")
        self.supervisor.stop_all(reason)
        for _i, a in enumerate(self._axes):
            a.u[:] = a.safe
            try:
                a.p.bus.write(dict(a.safe_cmd), now)
            except Exception as exc:
                a.write_errors += 1
                self.log.error("axis %s: safe command not written on stop: %s", a.p.name, exc)
        self.gc.stop()
        self._offer((TIMING, now, self.status_line(), self.timing.summary(), self._states(), self.sink_drops))
        for s in self.sinks:
            try:
                s.close()
            except Exception as exc:
                self.log.error("sink %r did not close cleanly: %s", s, exc)
        if self.close_buses:
            for a in self._axes:
                try:
                    a.p.bus.close()
                except Exception as exc:
                    self.log.error("axis %s: bus close failed: %s", a.p.name, exc)
        self.log.info("stopped: %s", reason)


def install_signal_handlers(loop: Loop) -> dict:
    """SIGTERM/SIGINT → stop (safe command, flush, exit 0); SIGUSR1 → reset every faulted
    axis (accepted only where healthy). Main thread only. Returns the previous handlers."""
    prev = {}

    def _stop(signum, frame):
        loop.request_stop(f"{signal.Signals(signum).name} received")

    def _reset(signum, frame):
        # handlers run between bytecodes of the main thread, possibly inside the loop: set a
        # flag, take no lock
        loop.signal_reset()

    for sig, h in ((signal.SIGTERM, _stop), (signal.SIGINT, _stop), (signal.SIGUSR1, _reset)):
        prev[sig] = signal.signal(sig, h)
    return prev
