"""Simulation: the daemon's loop against the emulator, in simulated time.

`run` drives the same `grc_hil.runtime.loop.Loop` that `grc-hil run` runs, with the same
axis ports (grc_hil.runtime.axis.axis_from_profile: state mapping, controller, reference,
limits, safe command, signal max ages), the same supervisor and the same limiter, under a
`FakeClock`. The emulator (grc_hil.emulation.emulator: plant, device-side bus, the device's
command watchdog) is the loop's `Lockstep`: it is stepped after each cycle's write, so

    cycle k:  bus.read → safety checks → StateMap → controller.update → limit → bus.write
    then:     device.read_commands → plant.step(dt) → device.write_sensors (stamped t_k+1)

The bus is the in-process seam or a real driver pair (virtual CAN, EtherCAT over UDP), so
the frames are real when the spec asks for them. A sensor fault, a stale signal or a
non-finite command faults the axis exactly as in the daemon: the loop writes the safe
command from then on, and the result says so (`final_state`, `faults`). Deterministic for
a given seed (the clock is simulated; nothing depends on wall time).

Like the daemon, the axis goes INIT → READY in its first cycle and READY → RUNNING in the
next (the safe command is written meanwhile); the result's rows start at the cycle the axis
entered RUNNING, whose control time is t = 0.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from grc_hil.control.grc import GRC
from grc_hil.control.mapping import Neutral
from grc_hil.errors import ConfigError, InputError
from grc_hil.runtime.safety import AxisState

log = logging.getLogger(__name__)


@dataclass
class SimResult:
    profile: str
    controller: str
    duration_s: float
    cycles: int
    dt: float
    t: np.ndarray  # control time of each row (0 at entry to RUNNING)
    x: np.ndarray  # (cycles, n) measured states (NaN where the state could not be built)
    ref: np.ndarray  # (cycles, 3) x_d, ẋ_d, ẍ_d (NaN where the axis was not RUNNING)
    desired: np.ndarray  # (cycles, n) desired value of each state
    u: np.ndarray  # (cycles, n_real) commands written (the safe command outside RUNNING)
    u_raw: np.ndarray  # (cycles, n_real) commands before the final limit (physical)
    chi_hat: np.ndarray  # (cycles, n) adaptive gains (GRC), zeros otherwise
    truth: dict = field(default_factory=dict)
    wall_s: float = 0.0
    bus_health: dict = field(default_factory=dict)
    error_state: int = 0
    error_unit: str = ""
    state_names: tuple = ()
    state_units: tuple = ()
    command_names: tuple = ()
    command_limits: tuple = ()
    running: np.ndarray | None = None  # (cycles,) the axis was RUNNING (None: every row)
    final_state: str = "RUNNING"  # the axis' state at the end (FAULT after a fault)
    faults: tuple = ()  # every fault the supervisor latched: {code, text, t (s of loop time)}
    loop: dict = field(default_factory=dict)  # Loop.summary() of the run

    @property
    def error(self) -> np.ndarray:
        j = self.error_state
        return self.x[:, j] - self.desired[:, j]

    def metrics(self) -> dict:
        """The figures `sim --json` and `reproduce` report, over the rows where the axis was
        RUNNING (every row of a run without a fault; NaN when there is none)."""
        e, u, u_raw = self.error, self.u, self.u_raw
        if self.running is not None and not self.running.all():
            m = self.running
            e, u, u_raw = e[m], u[m], u_raw[m]
        n = len(e)
        lo = np.array([lim[0] for lim in self.command_limits])
        hi = np.array([lim[1] for lim in self.command_limits])
        span = hi - lo
        if n == 0:
            nan = math.nan
            return {
                "rms_error": nan,
                "max_error": nan,
                "steady_state_error": nan,
                "error_unit": self.error_unit,
                "error_state": self.state_names[self.error_state],
                "saturated_fraction": nan,
                "control_effort": nan,
                "command_rate_rms": nan,
            }
        last = e[n - n // 3 :] if n >= 3 else e
        at_limit = (u_raw <= lo) | (u_raw >= hi)
        du = np.diff(u, axis=0) / self.dt if n > 1 else np.zeros((1, u.shape[1]))
        return {
            "rms_error": float(np.sqrt(np.mean(e * e))),
            "max_error": float(np.max(np.abs(e))),
            "steady_state_error": float(np.sqrt(np.mean(last * last))),
            "error_unit": self.error_unit,
            "error_state": self.state_names[self.error_state],
            "saturated_fraction": float(np.mean(np.any(at_limit, axis=1))),
            # effort as RMS command over its span; smoothness as RMS command rate per span
            "control_effort": float(np.sqrt(np.mean((u / span) ** 2))),
            "command_rate_rms": float(np.sqrt(np.mean((du / span) ** 2))),
        }

    def summary(self) -> dict:
        """`sim --json`: the metrics, the run's size and speed, and how the axis ended. JSON
        ready: a metric that does not exist (no RUNNING row) is None."""
        m = {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in self.metrics().items()
        }
        return {
            "profile": self.profile,
            "controller": self.controller,
            "duration_s": self.duration_s,
            "cycles": self.cycles,
            **m,
            "wall_s": self.wall_s,
            "realtime_factor": self.duration_s / self.wall_s if self.wall_s > 0 else math.inf,
            "final_state": self.final_state,
            "faults": [dict(f) for f in self.faults],
            "running_fraction": float(np.mean(self.running))
            if self.running is not None and len(self.running)
            else 1.0,
        }


def open_seam(profile, bus_spec: str | None):
    """Controller-side bus, device-side bus and an optional `service()` the lockstep calls
    after each side writes (for buses whose device side must be polled)."""
    from grc_hil.bus import open_lockstep_pair

    return open_lockstep_pair(profile, bus_spec or "inproc")


class _Progress:
    def __init__(self, total, enabled):
        self.total, self.enabled, self.last = total, enabled, -1

    def __call__(self, k):
        if not self.enabled:
            return
        pct = int(100 * k / self.total)
        if pct != self.last:
            self.last = pct
            bar = "#" * (pct // 4)
            sys.stderr.write(f"\r[{bar:<25}] {pct:3d}%")
            sys.stderr.flush()

    def done(self):
        if self.enabled:
            sys.stderr.write("\r" + " " * 40 + "\r")
            sys.stderr.flush()


class _Lockstep:
    """The emulator as the loop's `Lockstep`, and the recorder of each cycle's row.

    Rows start at the cycle the axis leaves INIT/READY (or after `startup` cycles, if it
    never does); after `cycles` rows the loop is asked to stop."""

    def __init__(self, emulator, service, spec, cycles, startup, observers, progress):
        self.emu, self.service = emulator, service
        self.dt = 1.0 / spec.rate_hz
        self.cycles, self.startup = cycles, startup
        self.observers = observers
        self.progress = progress
        self.neutral = tuple(spec.command_neutral)
        self.nan_x = (math.nan,) * spec.n
        self.nan_u = (math.nan,) * len(spec.commands)
        #: the controls whose Sat is a chained state's desired value (x_jd = Sat(u_d), j ≥ 3)
        self.chained = tuple(st.desired for st in spec.states[2:] if type(st.desired) is int)
        self.nan_chained = (math.nan,) * len(self.chained)
        self.zero_chi = (0.0,) * spec.n
        self.loop: Any = None  # set by attach(): the loop and its one axis
        self.axis: Any = None
        self.controller: Any = None
        self.grc: GRC | None = None
        # the rows, one flat list of floats: per row x, ref, u_raw, u, the chained desired
        # values, chi_hat (NaN where not built, χ̂ 0 where the law has none) and whether the
        # axis was RUNNING; no object per row, nothing for the GC to track
        self.width = 2 * spec.n + 3 + 2 * len(spec.commands) + len(self.chained) + 1
        self.data: list[float] = []
        self.rows = 0
        self.state = "INIT"  # the axis' state after the last cycle (before the loop's stop)
        self.faults: list[dict] = []
        self._fault = None

    def attach(self, loop) -> None:
        self.loop = loop
        self.axis = loop.axes[0]
        self.controller = ctl = self.axis.p.controller
        inner = ctl.controller if isinstance(ctl, Neutral) else ctl
        self.grc = inner if isinstance(inner, GRC) else None

    def start(self, now: float) -> None:
        self.emu.publish(now)
        if self.service:
            self.service()

    def step(self, k: int, now: float) -> None:
        a = self.axis
        service = self.service
        if service:
            service()
        self.emu.cycle(now + self.dt)  # the plant one period on; sensors stamped t_k+1
        if service:
            service()
        safety = a.safety
        state = safety.state
        running = state is RUNNING
        if not running:
            self.state = state.value
            if safety.fault is not self._fault:
                self._fault = safety.fault
                if safety.fault is not None:
                    self.faults.append(safety.fault.as_dict())
            if not self.rows and state in _STARTING and k < self.startup:
                return
        elif self.state != "RUNNING":
            self.state = "RUNNING"
        # the row: copies, as the loop refills its command lists in place
        x, r, ur = a.x, a.ref, a.u_raw
        data = self.data
        data += x if x is not None else self.nan_x
        data += r if r is not None else _NAN3
        data += ur if ur is not None else self.nan_u
        data += a.u
        diag = None
        if not running:
            us = ch = None
        elif self.grc is not None:  # GRC's own vectors, without building its diagnostics
            us, ch = self.grc.u_sat, self.grc.chi_hat
        else:
            diag = self.controller.diagnostics()
            us, ch = diag.get("u_sat"), diag.get("chi_hat")
        if us is None:
            data += self.nan_chained
        else:
            for d in self.chained:
                data.append(us[d])
        data += ch if ch is not None else self.zero_chi
        data.append(running)
        row = self.rows
        if running and self.observers:
            if diag is None:
                diag = self.controller.diagnostics()
            u = [v - n for v, n in zip(ur, self.neutral)]
            cmd = dict(zip(a.names, a.u))
            for obs in self.observers:
                obs(row, row * self.dt, x, r, u, cmd, diag)
        self.rows = row + 1
        if (row & 1023) == 0:
            self.progress(row)
        if self.rows >= self.cycles:
            self.loop.request_stop("simulation complete")


_NAN3 = (math.nan, math.nan, math.nan)
_STARTING = (AxisState.INIT, AxisState.READY)
RUNNING = AxisState.RUNNING


def run(
    profile,
    controller: str = "grc",
    duration: float | None = None,
    seed: int = 0,
    bus: str | None = None,
    plant_scale: dict | None = None,
    reference=None,
    progress: bool = False,
    sinks=(),
    tuning: dict | None = None,
    safety=None,
    trace=None,
) -> SimResult:
    """Simulate `duration` s (default: the reference's length + 1 s) of `controller` on the
    profile's plant, through the daemon's loop (see the module docstring).

    `sinks`: loop sinks (objects with `offer(record)` and `close()`, e.g.
    `grc_hil.telemetry.records.open_telemetry(..., mode="inline")`) get the loop's records, as in `grc-hil run`;
    any other callable is called after every RUNNING cycle with ``(k, t, x, r, u, cmd,
    diag)`` (row, control time, state, reference, centred controller output, commands
    written, controller diagnostics) and may raise to end the run. `safety`: the axis'
    `SafetyConfig` (default thresholds as in the daemon)."""
    from grc_hil.emulation.emulator import Emulator
    from grc_hil.emulation.plants import build_plant
    from grc_hil.runtime.axis import axis_from_profile
    from grc_hil.runtime.clock import FakeClock
    from grc_hil.runtime.loop import Loop, LoopConfig
    from grc_hil.runtime.rt import GCControl

    spec = profile.control
    dt = 1.0 / spec.rate_hz
    ref = reference or profile.reference
    if duration is None:
        duration = getattr(ref, "duration", 0.0) + 1.0
    if not duration > 0:
        raise ConfigError(profile.source, "duration", "must be > 0")
    cycles = int(round(duration * spec.rate_hz))
    if not profile.plant:
        raise ConfigError(profile.source, "plant", "the profile has no plant section to emulate")
    plant = build_plant(dict(profile.plant), profile.source, seed=seed, scale=plant_scale)
    missing = [s for s in spec.signals_used if s not in plant.outputs]
    if missing:
        raise ConfigError(
            profile.source, "signals", f"the plant model {plant.model!r} does not produce {missing}"
        )
    loop_sinks = [s for s in sinks if hasattr(s, "offer")]
    observers = [s for s in sinks if not hasattr(s, "offer")]
    cbus, dev, service = open_seam(profile, bus)
    if trace is not None and not cbus.set_trace(trace):
        cbus.close()
        dev.close()
        raise InputError(f"a CAN trace needs a CAN bus; {bus!r} carries no CAN frames (use --bus virtual)")
    prog = _Progress(cycles, progress and duration > 5.0 and sys.stderr.isatty())
    startup = max(2, int(round(spec.rate_hz)))  # at most 1 s of INIT/READY before rows start
    try:
        port = axis_from_profile(
            profile, cbus, controller=controller, tuning=tuning, reference=ref, safety=safety
        )
        emu = Emulator(plant, dev, spec.safe_command, dt, watchdog_s=max(0.05, 2.5 * dt))
        ls = _Lockstep(emu, service, spec, cycles, startup, observers, prog)
        loop = Loop(
            [port],
            LoopConfig(rate_hz=spec.rate_hz, spin_s=0.0, node="sim", status_interval_s=math.inf),
            clock=FakeClock(0.0),
            sinks=loop_sinks,
            gc=GCControl("auto"),
            lockstep=ls,
            logger=log,
        )
        ls.attach(loop)
    except BaseException:
        cbus.close()
        dev.close()
        raise
    wall0 = time.perf_counter()
    try:
        loop.run(max_cycles=startup + cycles)
    finally:
        prog.done()
        wall = time.perf_counter() - wall0
        health = cbus.health
        cbus.close()
        dev.close()
    n = ls.rows
    st = spec.states[spec.error_state]
    n_u = len(spec.commands)
    rows = np.array(ls.data, dtype=float).reshape(n, ls.width)
    col = 0

    def take(width):  # the next `width` columns of the rows, contiguous
        nonlocal col
        out = rows[:, col : col + width].copy()
        col += width
        return out

    X = take(spec.n)
    R = take(3)
    UR = take(n_u)
    U = take(n_u)
    chained = take(len(ls.chained))
    CH = take(spec.n)
    running = take(1)[:, 0] != 0.0
    D = np.empty_like(X)
    D[:, 0], D[:, 1] = R[:, 0], R[:, 1]
    c = 0
    for j in range(2, spec.n):
        d = spec.states[j].desired
        if type(d) is int:
            D[:, j] = chained[:, c]
            c += 1
        else:
            D[:, j] = d
    return SimResult(
        profile=profile.name,
        controller=controller,
        duration_s=n * dt,
        cycles=n,
        dt=dt,
        t=np.arange(n) * dt,
        x=X,
        ref=R,
        desired=D,
        u=U,
        u_raw=UR,
        chi_hat=CH,
        truth=plant.truth(),
        wall_s=wall,
        bus_health=health.as_dict() if health else {},
        error_state=spec.error_state,
        error_unit=st.unit,
        state_names=tuple(s.name for s in spec.states),
        state_units=tuple(s.unit for s in spec.states),
        command_names=spec.commands,
        command_limits=spec.command_limits,
        running=running,
        final_state=ls.state,
        faults=tuple(ls.faults),
        loop=loop.summary(),
    )


#: the bus `grc-hil sim` uses unless told otherwise (or given --can-log): the in-process
#: seam, where the figures are the same as over frames (tests/test_profiles_over_buses.py)
#: at a third of the cost
DEFAULT_BUS = "inproc"
