"""Per-axis safety state machine and the supervisor that owns all axes of one loop.

States::

    INIT ──(all sensors fresh, finite)──▶ READY ──(autostart or start request)──▶ RUNNING
      │                                     │                                        │
      └──────────────(any trigger)──────────┴───────────────(any trigger)────────────┘
                                            ▼
                                          FAULT (latched; the safe command every cycle)
                                            │ reset request, accepted only when healthy; a
                                            │ bus that can reset its device (CiA 402) is
                                            │ asked to, and the request waits up to
                                            │ reset_wait_s for the drive to come back
                                            ▼
                                          READY
    any state ──(SIGTERM/SIGINT, stop)──▶ STOPPING (terminal; the safe command)

Triggers, each checked every cycle so a fault is entered in the cycle that sees it:

* ``no_data`` / ``stale`` — a signal never received, or older than its max age (in INIT this
  only means "still waiting"; in READY/RUNNING it is a fault);
* ``nonfinite_sensor`` / ``nonfinite_state`` / ``state_error`` — the samples or the state
  vector built from them are not finite, or the mapping failed;
* ``bus_errors`` — more than N new errors (``Health.errors`` deltas) within the last M cycles;
* ``lost_cycles`` — ``Health.lost_cycles`` grew in K consecutive cycles (both quote the bus'
  ``Health.extra['diagnosis']``, when it has one);
* ``device_fault`` — the bus reports a device fault (``Health.extra['drive_fault']`` or any
  key in ``SafetyConfig.fault_keys``, truthy);
* ``drive_disabled`` — the bus reports a drive that is not in Operation enabled
  (``Health.extra['enabled']`` present and false: CiA 402 masters). In INIT this means "the
  drive is still being enabled"; in READY/RUNNING it is a fault, because the drive then
  ignores the commands (quick stop, switched off, or a fault the drive cleared itself);
* ``bus_read`` / ``bus_write`` — the driver raised;
* ``controller_error`` / ``nonfinite_command`` — raised by the loop from the update stage;
* ``group`` — another axis of the same group faulted;
* ``implausible`` — `reject_streak` samples in a row of one signal outside its profile
  bounds [min, max] or changing faster than its `max_rate` (each such sample is discarded:
  the slot goes back to the last plausible sample, whose age keeps growing; counted in
  `implausible`), or a position that disagrees with its integrated velocity beyond the
  profile's tolerance over its window. The text names the signal and the value.

Only the loop thread changes states. Other threads (telemetry, signal handlers) queue requests
with `Supervisor.request_reset` / `request_start`; they are applied at the start of the next
cycle and answered through a `concurrent.futures.Future`.

On entry to RUNNING the loop resets the controller (integrators, adaptive gains χ̂, filters)
and restarts the reference time at 0, so a restarted axis never continues from stale internal
state or from the middle of a trajectory.
"""

from __future__ import annotations

import enum
import math
import threading
from collections.abc import Mapping
from concurrent.futures import Future
from dataclasses import dataclass, field


class AxisState(str, enum.Enum):
    INIT = "INIT"
    READY = "READY"
    RUNNING = "RUNNING"
    FAULT = "FAULT"
    STOPPING = "STOPPING"

    def __str__(self) -> str:
        return self.value


_RUNNING = AxisState.RUNNING


@dataclass(frozen=True)
class Fault:
    """Why an axis is not healthy: a short code for machines and a text for people."""

    code: str
    text: str
    t: float = math.nan  # monotonic time it was seen

    def as_dict(self) -> dict:
        return {"code": self.code, "text": self.text, "t": self.t}


@dataclass(slots=True)
class SafetyConfig:
    """Thresholds of the bus-health triggers."""

    error_burst: int = 10  # fault when more than this many errors ...
    error_window: int = 100  # ... arrive within this many cycles
    lost_streak: int = 3  # fault when lost_cycles grew in this many consecutive cycles
    fault_keys: tuple[str, ...] = ("drive_fault", "device_fault")

    def __post_init__(self):
        if self.error_burst < 0:
            raise ValueError("error_burst must be >= 0")
        if self.error_window < 1:
            raise ValueError("error_window must be >= 1")
        if self.lost_streak < 1:
            raise ValueError("lost_streak must be >= 1")
        if max(self.error_burst, self.error_window, self.lost_streak) > 1_000_000:
            raise ValueError("error_burst, error_window and lost_streak must be <= 1000000")


WAITING_CODES = frozenset({"no_data", "stale", "drive_disabled"})
#: faults a device reset can clear: a reset request waits for these to go away
DEVICE_CODES = frozenset({"device_fault", "drive_disabled"})


def _diagnosis(extra) -> str:
    """What the bus found out about its errors (``Health.extra['diagnosis']``, e.g. an
    EtherCAT slave that does not answer), for the fault text."""
    d = extra.get("diagnosis") if extra else None
    return f": {d}" if d else ""


class AxisSafety:
    """The health checks of one axis. `check_bus` runs every cycle in every state, so the
    error window and the lost-cycle streak always reflect the recent past."""

    def __init__(
        self,
        name: str,
        max_age: Mapping[str, float],
        config: SafetyConfig | None = None,
        group: str | None = None,
        autostart: bool = True,
        bounds: list[Bounds] | None = None,
        agreements: list[Agreement] | None = None,
        reject_streak: int = 3,
    ):
        self.name = name
        self.bounds = tuple(bounds or ())
        self.agreements = tuple(agreements or ())
        self.reject_streak = int(reject_streak)
        self.implausible = 0  # samples discarded as implausible since start
        self.max_age = dict(max_age)
        self.config = config or SafetyConfig()
        self.group = group
        self.autostart = autostart
        self.state = AxisState.INIT
        self.fault: Fault | None = None  # latched reason while in FAULT
        self.waiting: Fault | None = None  # why INIT has not become READY yet
        self.faults = 0  # FAULT entries since start
        self.entered_running = 0  # RUNNING entries since start
        self._win = [0] * self.config.error_window
        self._win_i = 0
        self._win_sum = 0
        self._last_errors: int | None = None
        self._last_lost: int | None = None
        self._lost_run = 0
        self._signals = tuple(self.max_age.items())
        self._fault_keys = tuple(self.config.fault_keys)

    # -- checks -------------------------------------------------------------------------
    def check_bus(self, health, now: float) -> Fault | None:
        """Error burst, lost-cycle streak and device fault from the driver's Health."""
        err = health.errors
        lost = health.lost_cycles
        extra = health.extra
        if (
            not extra
            and err == self._last_errors
            and lost == self._last_lost
            and not self._win_sum
            and not self._lost_run
        ):
            # the no-fault fast path: nothing changed and the error window holds only zeros
            # (an all-zero ring reads the same from any index, so it is not advanced); no
            # device keys, no lost streak, no burst: the checks below return None
            return None
        cfg = self.config
        d = 0 if self._last_errors is None else max(0, err - self._last_errors)
        self._last_errors = err
        i = self._win_i
        self._win_sum += d - self._win[i]
        self._win[i] = d
        self._win_i = i + 1 if i + 1 < cfg.error_window else 0
        if self._last_lost is not None and lost > self._last_lost:
            self._lost_run += 1
        else:
            self._lost_run = 0
        self._last_lost = lost
        if extra:
            for key in self._fault_keys:
                v = extra.get(key)
                if v:
                    return Fault("device_fault", f"device reports {key}={v!r}", now)
            if extra.get("enabled") is False:
                return Fault(
                    "drive_disabled",
                    f"drive is {extra.get('drive_state', 'unknown')}, not Operation enabled",
                    now,
                )
        if self._lost_run >= cfg.lost_streak:
            return Fault(
                "lost_cycles",
                f"lost cycles reported in {self._lost_run} consecutive cycles (limit {cfg.lost_streak})"
                + _diagnosis(extra),
                now,
            )
        if self._win_sum > cfg.error_burst:
            return Fault(
                "bus_errors",
                f"{self._win_sum} bus errors within the last "
                f"{cfg.error_window} cycles (limit {cfg.error_burst})" + _diagnosis(extra),
                now,
            )
        return None

    def check_samples(self, samples, now: float) -> Fault | None:
        """Implausible samples discarded (and a streak of them, or a position that disagrees
        with its velocity, a fault); then every signal present, younger than its max age,
        finite."""
        if self.bounds:
            f = self._check_bounds(samples, now)
            if f is not None:
                return f
        if self.agreements:
            f = self._check_agreement(samples, now)
            if f is not None:
                return f
        for sig, max_age in self._signals:
            try:
                s = samples[sig]
            except KeyError:
                return Fault("no_data", f"{sig} never received", now)
            if s is None:
                return Fault("no_data", f"{sig} never received", now)
            if now - s.stamp > max_age:
                age = now - s.stamp
                return Fault("stale", f"{sig} is {age * 1e3:.1f} ms old (max {max_age * 1e3:.1f} ms)", now)
            v = s.value
            if v.__class__ is float and v - v == 0.0:  # the common case: a finite float
                continue
            if v.__class__ is not float and isinstance(v, (int, float)) and math.isfinite(v):
                continue
            return Fault("nonfinite_sensor", f"{sig} = {v!r}", now)
        return None

    def _check_bounds(self, samples, now: float) -> Fault | None:
        fault = None
        for b in self.bounds:
            s = samples.get(b.signal)
            if s is None or s.stamp == b.seen:
                continue
            v = s.value
            why = None
            if not b.lo <= v <= b.hi:  # also NaN
                why = f"{b.signal} = {v!r} outside [{b.lo:g}, {b.hi:g}]"
            elif b.max_rate is not None and b.good_t is not None and s.stamp > b.good_t:
                rate = abs(v - b.good_v) / (s.stamp - b.good_t)
                if rate > b.max_rate:
                    why = f"{b.signal} = {v!r} changes at {rate:.4g}/s (max {b.max_rate:g}/s)"
            if why is None:
                b.seen = s.stamp
                b.good_v, b.good_t, b.streak = v, s.stamp, 0
                continue
            b.streak += 1
            b.rejected += 1
            self.implausible += 1
            # discarded: the slot goes back to the last plausible sample (its age keeps
            # growing, so the max-age check still sees a signal that stays implausible)
            if b.good_t is not None:
                s.value, s.stamp = b.good_v, b.good_t
            else:  # nothing plausible yet: infinitely old, so the axis waits (stale)
                s.value, s.stamp = math.nan, -math.inf
            b.seen = s.stamp
            if b.streak >= self.reject_streak and fault is None:
                fault = Fault("implausible", f"{why}; {b.streak} such samples in a row", now)
        return fault

    def _check_agreement(self, samples, now: float) -> Fault | None:
        for g in self.agreements:
            sp, sv = samples.get(g.position), samples.get(g.velocity)
            if sp is None or sv is None or sp.stamp == g.seen:
                continue
            g.seen = t = sp.stamp
            p, v = sp.value, sv.value
            if g.t0 is None or not (math.isfinite(p) and math.isfinite(v)):
                g.t0, g.p0, g.integral, g.t_prev, g.v_prev = t, p, 0.0, t, v
                continue
            g.integral += 0.5 * (g.v_prev + v) * (t - g.t_prev)
            g.t_prev, g.v_prev = t, v
            if t - g.t0 >= g.window_s:
                moved, integ = p - g.p0, g.integral
                g.t0, g.p0, g.integral = t, p, 0.0
                if abs(moved - integ) > g.tolerance:
                    return Fault(
                        "implausible",
                        f"{g.position} = {p!r} moved {moved:.6g} in {g.window_s:g} s but {g.velocity} "
                        f"integrates to {integ:.6g} (tolerance {g.tolerance:g})",
                        now,
                    )
        return None

    def check_state(self, x, now: float) -> Fault | None:  # a method: its call specializes
        try:
            total = sum(x)
        except TypeError:
            total = math.nan
        if total - total == 0.0:  # finite only when every x_j is (an overflow: the full check)
            return None
        isfinite = math.isfinite
        for j, v in enumerate(x):
            if not isfinite(v):
                return Fault("nonfinite_state", f"x{j + 1} = {v!r}", now)
        return None

    def reset_window(self) -> None:
        self._win = [0] * self.config.error_window
        self._win_sum = 0
        self._lost_run = 0
        for b in self.bounds:
            b.streak = 0
            b.good_t = None
        for g in self.agreements:
            g.t0 = None


@dataclass(slots=True)
class Bounds:
    """A signal's plausibility: physical bounds and the largest rate of change (unit/s)."""

    signal: str
    lo: float = -math.inf
    hi: float = math.inf
    max_rate: float | None = None
    # state: the stamp last looked at, the last plausible sample, the streak of rejects
    seen: float = math.nan
    good_v: float = math.nan
    good_t: float | None = None
    streak: int = 0
    rejected: int = 0


@dataclass(slots=True)
class Agreement:
    """Position vs integrated velocity (trapezoid rule on the sample stamps)."""

    position: str
    velocity: str
    tolerance: float
    window_s: float
    t0: float | None = None
    p0: float = 0.0
    integral: float = 0.0
    t_prev: float = 0.0
    v_prev: float = 0.0
    seen: float = math.nan


@dataclass
class _Request:
    kind: str  # "reset" | "start"
    axis: str | None  # None: every axis it applies to
    future: Future = field(default_factory=Future)


class Supervisor:
    """All axes of one loop: transitions, groups, and the thread-safe request queue.

    `on_event(level, axis, code, text)` is called from the loop thread for every transition
    and every answered request (the loop turns these into log lines and event records).
    `on_running(index)` is called on every entry to RUNNING (the loop resets the controller).
    """

    def __init__(
        self, axes: list[AxisSafety], on_event=None, on_running=None, on_reset=None, reset_wait_s: float = 1.0
    ):
        self.axes = axes
        self.index = {a.name: i for i, a in enumerate(axes)}
        if len(self.index) != len(axes):
            raise ValueError("axis names must be unique")
        self.groups: dict[str, list[int]] = {}
        for i, a in enumerate(axes):
            if a.group:
                self.groups.setdefault(a.group, []).append(i)
        self.on_event = on_event or (lambda *a: None)
        self.on_running = on_running or (lambda i: None)
        #: on_reset(index) -> bool: ask axis i's device to reset its own fault; True when it
        #: can (the reset request then waits up to reset_wait_s for the device to recover)
        self.on_reset = on_reset or (lambda i: False)
        self.reset_wait_s = float(reset_wait_s)
        self._reset_until: dict[int, float] = {}
        self._lock = threading.Lock()
        self._requests: list[_Request] = []
        self._pending = False  # cheap check in the loop without taking the lock
        self._reset_wanted: dict[int, list[_Request]] = {}
        self._start_wanted: dict[int, list[_Request]] = {}

    # -- requests (any thread) -------------------------------------------------------------
    def _queue(self, kind: str, axis: str | None) -> Future:
        if axis is not None and axis not in self.index:
            raise KeyError(f"unknown axis {axis!r} (axes: {', '.join(self.index)})")
        r = _Request(kind, axis)
        with self._lock:
            self._requests.append(r)
            self._pending = True
        return r.future

    def request_reset(self, axis: str | None = None) -> Future:
        """Ask to clear a latched FAULT (axis=None: every faulted axis). Thread-safe. The
        future resolves to (accepted: bool, text: str) within the next cycle."""
        return self._queue("reset", axis)

    def request_start(self, axis: str | None = None) -> Future:
        """Ask a READY axis (autostart off) to enter RUNNING. Thread-safe."""
        return self._queue("start", axis)

    # -- loop thread -------------------------------------------------------------------------
    def take_requests(self) -> None:
        """Move queued requests to per-axis wishes; called once per cycle before transitions."""
        if not self._pending:
            return
        with self._lock:
            reqs, self._requests = self._requests, []
            self._pending = False
        for r in reqs:
            if r.axis is None:
                targets = [
                    i
                    for i, a in enumerate(self.axes)
                    if a.state == (AxisState.FAULT if r.kind == "reset" else AxisState.READY)
                ]
                if not targets:
                    r.future.set_result((False, f"no axis in {'FAULT' if r.kind == 'reset' else 'READY'}"))
                    continue
            else:
                targets = [self.index[r.axis]]
            wanted = self._reset_wanted if r.kind == "reset" else self._start_wanted
            results: list = []
            n_targets = len(targets)

            def _collect(f, r=r, results=results, n=n_targets):
                results.append(f.result())
                if len(results) == n:
                    ok = all(a for a, _ in results)
                    r.future.set_result((ok, "; ".join(t for _, t in results)))

            for i in targets:
                s = _Request(r.kind, None)
                s.future.add_done_callback(_collect)
                wanted.setdefault(i, []).append(s)

    def _members(self, i: int) -> list[int]:
        g = self.axes[i].group
        return self.groups[g] if g else [i]

    def fault(self, i: int, fault: Fault) -> None:
        """Latch FAULT on axis i (and on the rest of its group)."""
        a = self.axes[i]
        if a.state in (AxisState.FAULT, AxisState.STOPPING):
            return
        self._enter_fault(i, fault)
        if a.group:
            for j in self.groups[a.group]:
                b = self.axes[j]
                if j != i and b.state not in (AxisState.FAULT, AxisState.STOPPING):
                    self._enter_fault(
                        j,
                        Fault(
                            "group",
                            f"group {a.group}: axis {a.name} faulted ({fault.code}: {fault.text})",
                            fault.t,
                        ),
                    )

    def _enter_fault(self, i: int, fault: Fault) -> None:
        a = self.axes[i]
        prev = a.state
        a.state = AxisState.FAULT
        a.fault = fault
        a.faults += 1
        self.on_event("error", a.name, fault.code, f"{prev} -> FAULT: {fault.code}: {fault.text}")

    def _resolve(self, wanted: dict, i: int, ok: bool, text: str) -> None:
        for r in wanted.pop(i, ()):
            r.future.set_result((ok, text))

    def transition(self, verdicts: list[Fault | None], now: float) -> None:
        """Apply one cycle's health verdicts (None = healthy) and pending requests."""
        axes = self.axes
        for i, v in enumerate(verdicts):
            a = axes[i]
            st = a.state
            if st is _RUNNING and v is None:  # the no-fault path: nothing to change
                continue
            if st is AxisState.STOPPING:
                continue
            if v is not None and st is AxisState.INIT and v.code in WAITING_CODES:
                a.waiting = v
                continue
            if v is not None and st is not AxisState.FAULT:
                self.fault(i, v)
                continue
            if st is AxisState.INIT:
                a.state = AxisState.READY
                a.waiting = None
                self.on_event("info", a.name, "ready", "INIT -> READY: all sensors fresh")
            elif st is AxisState.READY:
                if a.autostart or i in self._start_wanted:
                    self._enter_running(i, "autostart" if a.autostart else "start request")
                    self._resolve(self._start_wanted, i, True, f"{a.name}: started")
        if not (self._reset_wanted or self._start_wanted):
            return
        # resets: a group resets only as a whole, and only when every member is healthy
        for i in list(self._reset_wanted):
            a = axes[i]
            if a.state is not AxisState.FAULT:
                self._reset_until.pop(i, None)
                self._resolve(self._reset_wanted, i, False, f"{a.name}: not in FAULT ({a.state})")
                continue
            members = self._members(i)
            bad = [(axes[j].name, f) for j in members if (f := verdicts[j]) is not None]
            if bad and all(f.code in DEVICE_CODES for _, f in bad):
                until = self._reset_until.get(i)
                if until is None:
                    asked = [self.on_reset(j) for j in members if verdicts[j] is not None]
                    if all(asked):
                        self._reset_until[i] = now + self.reset_wait_s
                        why = "; ".join(f"{n}: {f.code}: {f.text}" for n, f in bad)
                        self.on_event(
                            "info",
                            a.name,
                            "device_reset",
                            f"reset: {why}; asking the device to clear its fault "
                            f"(waiting up to {self.reset_wait_s:g} s)",
                        )
                        continue
                elif now < until:
                    continue
            self._reset_until.pop(i, None)
            if bad:
                why = "; ".join(f"{n}: {f.code}: {f.text}" for n, f in bad)
                self.on_event("warning", a.name, "reset_refused", f"reset refused: {why}")
                self._resolve(self._reset_wanted, i, False, f"{a.name}: reset refused: {why}")
                continue
            for j in members:
                b = axes[j]
                if b.state is AxisState.FAULT:
                    was = f"{b.fault.code}: {b.fault.text}" if b.fault is not None else "no fault recorded"
                    self.on_event("info", b.name, "reset", f"FAULT -> READY: reset (was {was})")
                    b.state = AxisState.READY
                    b.fault = None
                    b.reset_window()
            self._resolve(self._reset_wanted, i, True, f"{a.name}: reset")
        for i in list(self._start_wanted):
            a = axes[i]
            if a.state is not AxisState.READY:
                self._resolve(self._start_wanted, i, False, f"{a.name}: start refused in {a.state}")

    def _enter_running(self, i: int, why: str) -> None:
        a = self.axes[i]
        a.state = AxisState.RUNNING
        a.entered_running += 1
        self.on_event("info", a.name, "running", f"READY -> RUNNING ({why})")
        self.on_running(i)  # after the event: what it reports (an approach) follows it

    def stop_all(self, why: str = "stop") -> None:
        for a in self.axes:
            if a.state is not AxisState.STOPPING:
                self.on_event("info", a.name, "stopping", f"{a.state} -> STOPPING ({why})")
                a.state = AxisState.STOPPING
        self._reset_until.clear()
        for wanted in (self._reset_wanted, self._start_wanted):
            for i in list(wanted):
                self._resolve(wanted, i, False, "stopping")
        with self._lock:
            reqs, self._requests = self._requests, []
        for r in reqs:
            r.future.set_result((False, "stopping"))

    # -- reporting ---------------------------------------------------------------------------
    def counts(self) -> dict[str, int]:
        out = {s.value: 0 for s in AxisState}
        for a in self.axes:
            out[a.state.value] += 1
        return out

    def all_healthy(self) -> bool:
        return all(a.state in (AxisState.READY, AxisState.RUNNING) for a in self.axes)
