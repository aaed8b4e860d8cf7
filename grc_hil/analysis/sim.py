"""Lockstep simulation: the controller against the emulator in simulated time.

One explicit I/O seam per cycle, the same a real bus has:

    bus.read → StateMap → controller.update → limit_commands → bus.write
    device.read_commands → plant.step(dt) → device.write_sensors

The bus is the in-process seam or a real driver pair (virtual CAN, EtherCAT over UDP),
so the frames are real when the spec asks for them. Deterministic for a given seed.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from grc_hil.control import make_controller
from grc_hil.control.mapping import StateMap, limit_commands
from grc_hil.errors import ConfigError


@dataclass
class SimResult:
    profile: str
    controller: str
    duration_s: float
    cycles: int
    dt: float
    t: np.ndarray
    x: np.ndarray  # (cycles, n) measured states
    ref: np.ndarray  # (cycles, 3) x_d, ẋ_d, ẍ_d
    desired: np.ndarray  # (cycles, n) desired value of each state
    u: np.ndarray  # (cycles, n_real) commands written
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

    @property
    def error(self) -> np.ndarray:
        j = self.error_state
        return self.x[:, j] - self.desired[:, j]

    def metrics(self) -> dict:
        """The figures `sim --json` and `reproduce` report."""
        e = self.error
        n = len(e)
        last = e[n - n // 3 :] if n >= 3 else e
        lo = np.array([lim[0] for lim in self.command_limits])
        hi = np.array([lim[1] for lim in self.command_limits])
        at_limit = (self.u_raw <= lo) | (self.u_raw >= hi)
        du = np.diff(self.u, axis=0) / self.dt if n > 1 else np.zeros((1, self.u.shape[1]))
        span = hi - lo
        return {
            "rms_error": float(np.sqrt(np.mean(e * e))),
            "max_error": float(np.max(np.abs(e))),
            "steady_state_error": float(np.sqrt(np.mean(last * last))),
            "error_unit": self.error_unit,
            "error_state": self.state_names[self.error_state],
            "saturated_fraction": float(np.mean(np.any(at_limit, axis=1))),
            # effort as RMS command over its span; smoothness as RMS command rate per span
            "control_effort": float(np.sqrt(np.mean((self.u / span) ** 2))),
            "command_rate_rms": float(np.sqrt(np.mean((du / span) ** 2))),
        }

    def summary(self) -> dict:
        return {
            "profile": self.profile,
            "controller": self.controller,
            "duration_s": self.duration_s,
            "cycles": self.cycles,
            **self.metrics(),
            "wall_s": self.wall_s,
            "realtime_factor": self.duration_s / self.wall_s if self.wall_s > 0 else math.inf,
        }


def open_seam(profile, bus_spec: str | None):
    """Controller-side bus, device-side bus and an optional `service()` the lockstep loop
    calls after each write (for buses whose device side must be polled)."""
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
) -> SimResult:
    from grc_hil.emulation.plants import build_plant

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
    if tuning is None:
        tuning = dict(profile.tuning.get(controller, {}))
    ctrl = make_controller(controller, spec, tuning, source=profile.source)
    smap = StateMap(spec)
    cbus, dev, service = open_seam(profile, bus)
    X, R, U, UR, US, CH = [], [], [], [], [], []
    commands = spec.commands
    neutral = spec.command_neutral
    safe = spec.safe_command
    # GRC exposes its internals as attributes; other controllers through diagnostics()
    direct = hasattr(ctrl, "u_sat") and hasattr(ctrl, "chi_hat")
    prog = _Progress(cycles, progress and duration > 5.0 and sys.stderr.isatty())
    wall0 = time.perf_counter()
    try:
        dev.write_sensors(plant.measure(), 0.0)
        if service:
            service()
        latest = {}
        for k in range(cycles):
            t = k * dt
            for name, s in cbus.read(t).items():
                latest[name] = s.value
            try:
                x = smap.states(latest)
            except KeyError as exc:
                raise ConfigError(
                    profile.source, "signals", f"no value received for signal {exc.args[0]!r}"
                ) from None
            r = ref.sample(t)
            u = ctrl.update(x, r)
            cmd, _ = limit_commands(spec, u)
            cbus.write(cmd, t)
            if service:
                service()
            applied = {name: smp.value for name, smp in dev.read_commands(t).items()}
            for name, value in safe.items():
                applied.setdefault(name, value)
            plant.step(applied, dt)
            dev.write_sensors(plant.measure(), t + dt)
            if service:
                service()
            X.append(x)
            R.append(r)
            UR.append([ui + ni for ui, ni in zip(u, neutral)])  # physical, like the limits
            U.append([cmd[c] for c in commands])
            if direct:
                US.append(list(ctrl.u_sat))
                CH.append(list(ctrl.chi_hat))
                diag = None
            else:
                diag = ctrl.diagnostics()
                US.append(diag.get("u_sat"))
                CH.append(diag.get("chi_hat"))
            for sink in sinks:
                sink(k, t, x, r, u, cmd, diag if diag is not None else ctrl.diagnostics())
            if (k & 1023) == 0:
                prog(k)
    finally:
        prog.done()
        wall = time.perf_counter() - wall0
        health = getattr(cbus, "health", None)
        cbus.close()
        dev.close()
    st = spec.states[spec.error_state]
    X, R = np.array(X, dtype=float).reshape(-1, spec.n), np.array(R, dtype=float).reshape(-1, 3)
    D = np.empty_like(X)
    D[:, 0], D[:, 1] = R[:, 0], R[:, 1]
    for j in range(2, spec.n):
        d = spec.states[j].desired
        D[:, j] = [row[d] if row is not None else math.nan for row in US] if type(d) is int else d
    CH = np.array([c if c is not None else [0.0] * spec.n for c in CH], dtype=float).reshape(-1, spec.n)
    U = np.array(U, dtype=float).reshape(len(X), -1)
    UR = np.array(UR, dtype=float).reshape(len(X), -1)
    return SimResult(
        profile=profile.name,
        controller=controller,
        duration_s=cycles * dt,
        cycles=cycles,
        dt=dt,
        t=np.arange(cycles) * dt,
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
    )


#: the bus `grc-hil sim` uses unless told otherwise
DEFAULT_BUS = "virtual"
