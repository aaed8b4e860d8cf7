"""The scaling advisor: state scales for GRC from step tests, without a plant model.

GRC uses one gain k per layer (the paper's k = 35 or 3) and drops the derivative of each
virtual control, so the *state units* set the layer bandwidths. The advisor measures what
each layer does and picks the units so the layers fit:

**Measure.** For each real input u_v, two bounded step trials around the neutral
(+A and −A, A = `step_frac` of the half span, at most `max_s`, stopped early when the
position moves more than `travel_frac` of the reference's span or the speed exceeds
`speed_frac` of its peak). Half the difference of the two trials cancels what does not
depend on the input (load, gravity, friction offset). Each layer j is fitted by least
squares in integral form,

    Δx_j(t) − Δx_j(0) = α_j ∫ Δy_j(τ − d) dτ − λ_j ∫ Δx_j dτ,

y_j the layer's driver (the next state of the chain, or the real input), α_j its
input-to-rate gain, λ_j its self-decay, d the input delay in samples (searched 0…5 for
the real-input layers). Signals are taken in their physical units (scale 1).

**Choose.** With h_j = ½k_j, layer bandwidths in the chosen units are

    g_0 = h_0 α_0 (α_0 = 1: x1 and x2 share one scale),
    g_j = h_j α_j s_j / s_{j+1} (a chained layer),  g_j = h_j α_j s_j (a real-input layer).

The innermost layer of the chain gets g·dt = (its discrete stability limit) / `inner_margin`;
the layers between are spaced geometrically from g_0 (ratio ρ ≥ `min_ratio`, which meets
the README's g2 > g0 + 1/g1 with room); a layer that only holds a state at a constant
(the PMSM's i_d) gets the stiffest scale the sampling allows, its limit / `zero_margin`.
The position scale is the 1-2-5 multiple of the profile's own just below what the spacing
asks, or just above where the margins need it; where the profile's own scale is one of the
two it is tried first (the reference, the error figures and the baselines' tunings are in
that unit). The other scales follow and are rounded to two significant digits.

**Check.** The linearised closed loop (GRC's eqs. 20–21 with χ̂ = 0, the measured α, λ and
delay, zero-order hold at the profile's rate) must be stable with every layer's α scaled
by anything in [1/`gain_margin`, `gain_margin`], one layer at a time. A rate at which the
spacing cannot reach `min_ratio` under the sampling limit is refused, with the lowest rate
at which it could.

**Write.** The virtual limits are carried into the new units. Where the profile's limit of
a virtual control u_v let it drive the next control to that one's limit (|u_v| limit ·
h_{v+1} ≥ the limit of u_{v+1}: a velocity offset that can ask for the whole pressure or
current range), the advised one is widened, never narrowed, to keep that: new scales move
the layers' gains, so a limit copied unit for unit can take that authority away (a stiffer
x3 unit makes the same pressure need a larger velocity offset). A limit that did not cover
the next one (a current limit below what the voltage layer could ask) is a physical bound
and is only converted.

**Report.** Besides the margins: the largest k0 the spacing allows (g0 = ½k0 at most
g1 / `min_ratio`; the position layer's gain is the profile's to choose, and with the
paper's k0 = 3 a load leaves a standing error ∝ 1/(h0 g1)), and a warning for every layer
whose step response a first-order fit explains poorly (R² < `FIT_R2_MIN`): its gain, and
the scale built on it, are not to be trusted; and a warning for every real-input layer
whose response left its noise later than the `MAX_DELAY` samples the margins model (a
valve's spool lag in front of the state shows as delay), with its sampling limit at the
delay seen against the advised g·dt.

Nothing here reads a plant section: the device is an `EmulatedDevice`
(grc_hil/emulation/probe.py, the emulator behind the bus seam) or a real device on a bus.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from grc_hil.control.mapping import StateMap
from grc_hil.errors import InputError

#: stated design margins (README "Scaling advisor")
STEP_FRAC = 0.05
MAX_S = 0.25
TRAVEL_FRAC = 0.10
SPEED_FRAC = 0.20
MIN_STEP_CYCLES = 10
INNER_MARGIN = 2.5
ZERO_MARGIN = 1.6
MIN_RATIO = 3.0
GAIN_MARGIN = 2.0
MAX_DELAY = 5
NOISE_FRAC = 0.05
#: below this R² a layer's first-order fit is reported as unreliable
FIT_R2_MIN = 0.8


@dataclass
class Layer:
    j: int  # state index (0-based): layer j+1 of the paper
    name: str
    driver: str  # "x{j+2}" (chained), "u{v}" (real input) or "by construction"
    alpha: float  # input-to-rate gain in physical units (signal/s per driver unit)
    lam: float  # self-decay 1/s
    delay: int  # samples
    unit: str  # physical unit of the state
    driver_unit: str
    fit_r2: float = math.nan
    #: RMS of the state at rest (physical units): the residual of a quadratic fit to the
    #: pre-step cycles. The open-loop choice's noise check (`NOISE_FRAC`) was set with this
    #: figure, which reads low (0.55-0.86 of the emulated sensors' noise, see `rest_noise`)
    noise: float = 0.0
    #: the white measurement noise in it (physical units): `rest_noise`, for the noise probe
    white_noise: float = 0.0
    #: samples until the response left its noise, uncapped (`delay` is capped at MAX_DELAY)
    delay_seen: int = 0


@dataclass
class Advice:
    profile: str
    rate_hz: float
    layers: list[Layer]
    scales: dict[str, float]
    units: dict[str, str]
    bandwidths: list[float]
    margins: dict
    rate_ok: bool
    reason: str = ""
    lowest_rate_hz: float | None = None
    position_factor: float = 1.0  # new x1 scale / the profile's
    old_scales: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    #: the closed-loop verification and refinement (grc_hil.analysis.refine), when it ran
    refinement: dict = field(default_factory=dict)

    def as_json(self) -> dict:
        return {
            "profile": self.profile,
            "rate_hz": self.rate_hz,
            "scales": self.scales,
            "units": self.units,
            "layer_gains": [
                {
                    "layer": f"x{ly.j + 1}",
                    "name": ly.name,
                    "driver": ly.driver,
                    "alpha": ly.alpha,
                    "unit": f"{ly.unit}/s per {ly.driver_unit}",
                    "decay_per_s": ly.lam,
                    "delay_samples": ly.delay,
                    "fit_r2": ly.fit_r2,
                    "delay_seen_samples": ly.delay_seen,
                }
                for ly in self.layers
            ],
            "bandwidths": self.bandwidths,
            "margins": self.margins,
            "rate_ok": self.rate_ok,
            "reason": self.reason,
            "lowest_rate_hz": self.lowest_rate_hz,
            "warnings": self.warnings,
            "refinement": self.refinement,
        }


# --- the layer structure of a kind (Table 1) ---------------------------------------------


def drivers(spec) -> list:
    """Per state index j: ("state", j+1), ("input", v) or ("self", None) for x1 (ẋ1 = x2)."""
    out: list = []
    for j in range(spec.n):
        if j == 0:
            out.append(("state", 1))
        elif j in spec.real_inputs:
            out.append(("input", j))
        else:
            out.append(("state", j + 1))
    return out


def chain(spec) -> list[int]:
    """State indices of the main chain x1 → x2 → … → the first real-input layer."""
    out = [0]
    j = 0
    dr = drivers(spec)
    while dr[j][0] == "state":
        j = dr[j][1]
        out.append(j)
    return out


def physical_spec(spec):
    """The same spec with every scale 1 and offset 0: states in signal units."""
    states = tuple(dataclasses.replace(s, scale=1.0, offset=0.0) for s in spec.states)
    return dataclasses.replace(spec, states=states)


# --- discrete linear model (margins) ------------------------------------------------------


def _expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with a Taylor series (small matrices)."""
    norm = float(np.max(np.sum(np.abs(a), axis=1))) if a.size else 0.0
    s = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    b = a / (2.0**s)
    out = np.eye(len(a))
    term = np.eye(len(a))
    for i in range(1, 20):
        term = term @ b / i
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


def closed_loop_radius(spec, alphas, lams, delay: int, scales, mult=None) -> float:
    """Spectral radius of GRC's linearised sampled loop (χ̂ = 0, no saturation) in the
    given scales; `mult` scales each layer's α (for the gain margins)."""
    n = spec.n
    dr = drivers(spec)
    dt = 1.0 / spec.rate_hz
    real = list(spec.real_inputs)
    m = mult or [1.0] * n
    a = np.zeros((n, n))
    b = np.zeros((n, len(real)))
    for j in range(n):
        a[j, j] = -lams[j]
        kind, src = dr[j]
        aj = alphas[j] * m[j]
        if kind == "state":
            a[j, src] += aj * scales[j] / scales[src]
        elif kind == "input":
            b[j, real.index(src)] = aj * scales[j]
    k = _linear_law(spec)[real]
    # ZOH discretisation of [A B; 0 0]
    nn = n + len(real)
    big = np.zeros((nn, nn))
    big[:n, :n] = a * dt
    big[:n, n:] = b * dt
    e = _expm(big)
    phi, gam = e[:n, :n], e[:n, n:]
    r = len(real)
    size = n + delay * r
    mtx = np.zeros((size, size))
    if delay == 0:
        mtx[:n, :n] = phi + gam @ k
    else:
        mtx[:n, :n] = phi
        mtx[:n, n + (delay - 1) * r : n + delay * r] = gam  # oldest command applied now
        mtx[n : n + r, :n] = k  # newest
        for i in range(1, delay):
            mtx[n + i * r : n + (i + 1) * r, n + (i - 1) * r : n + i * r] = np.eye(r)
    return float(np.max(np.abs(np.linalg.eigvals(mtx))))


def first_order_limit(lam: float, delay: int, dt: float) -> float:
    """Largest g·dt at which x' = −λx + g(r − x) stays stable sampled with ZOH and
    `delay` samples of input delay (bisection on the companion matrix)."""

    def radius(gdt: float) -> float:
        g = gdt / dt
        if lam > 0:
            phi = math.exp(-lam * dt)
            gam = (1.0 - phi) * g / lam
        else:
            phi, gam = 1.0, gdt
        size = 1 + delay
        m = np.zeros((size, size))
        if delay == 0:
            m[0, 0] = phi - gam
        else:
            m[0, 0] = phi
            m[0, size - 1] = gam
            m[1, 0] = -1.0
            for i in range(2, size):
                m[i, i - 1] = 1.0
        return float(np.max(np.abs(np.linalg.eigvals(m))))

    lo, hi = 0.0, 50.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if radius(mid) < 1.0:
            lo = mid
        else:
            hi = mid
    return lo


# --- measurement ---------------------------------------------------------------------------


class BusDevice:
    """A real device through its driver (`--bus`): trials paced in real time, each followed
    by `rest_s` at the safe command (a real device cannot be reset between trials)."""

    realtime = True

    def __init__(self, profile, bus_spec: str, rest_s: float = 1.0):
        from grc_hil.bus import open_bus

        self.profile = profile
        self.dt = 1.0 / profile.control.rate_hz
        self.rest_s = rest_s
        self.bus = open_bus(bus_spec, profile.control.kind, "controller", source="--bus")
        try:
            self.bus.start()
        except BaseException:
            self.bus.close()
            raise

    def set_rate(self, rate_hz: float) -> None:
        """Pace the trials at this loop rate (`--rate`)."""
        self.dt = 1.0 / rate_hz

    def _cycle(self, t0, k, cmd, latest):
        deadline = t0 + k * self.dt
        while True:
            now = time.monotonic()
            if now >= deadline:
                break
            time.sleep(min(deadline - now, 0.0005))
        for name, s in self.bus.read(now - t0).items():
            latest[name] = s.value
        if cmd is not None:
            self.bus.write(cmd, now - t0)

    def trial(self, command_of_cycle, cycles, stop=None):
        safe = self.profile.control.safe_command
        latest: dict = {}
        out = []
        t0 = time.monotonic()
        k = 0
        try:
            for k in range(cycles):
                self._cycle(t0, k, None, latest)
                out.append(dict(latest))
                if stop is not None and latest and stop(latest):
                    break
                self.bus.write(command_of_cycle(k), time.monotonic() - t0)
        finally:
            rest = int(self.rest_s / self.dt)
            for i in range(rest):
                self._cycle(t0, k + 1 + i, safe, latest)
        return out

    def close(self):
        self.bus.close()


def _reference_bounds(profile) -> tuple[float, float]:
    """(position span, peak speed) of the reference in physical units."""
    ref = profile.reference
    spec = profile.control
    dur = float(getattr(ref, "duration", 0.0) or 10.0)
    ts = np.linspace(0.0, dur + 1.0, 400)
    r = np.array([ref.sample(float(t)) for t in ts])
    s0 = spec.states[0].scale
    pos = r[:, 0] / s0
    vel = r[:, 1] / s0
    span = float(np.max(pos) - np.min(pos))
    return span, float(np.max(np.abs(vel)))


def measure(
    profile, device, step_frac=STEP_FRAC, max_s=MAX_S, travel_frac=TRAVEL_FRAC, speed_frac=SPEED_FRAC
):
    """Step trials per real input; returns {v: (plus, minus, amplitude, k_step)} with the
    physical state traces (cycles, n) of each trial."""
    spec = profile.control
    smap = StateMap(physical_spec(spec))
    span, vpeak = _reference_bounds(profile)
    travel = travel_frac * span if span > 0 else math.inf
    speed = speed_frac * vpeak if vpeak > 0 else math.inf
    dt = 1.0 / spec.rate_hz
    cycles = max(20, int(round(max_s / dt)))
    k_step = 10
    neutral = {spec.controls[v].command: spec.controls[v].neutral for v in spec.real_inputs}
    out = {}
    for v in spec.real_inputs:
        c = spec.controls[v]
        amp = step_frac * 0.5 * (c.u_max - c.u_min)
        traces = []
        for sign in (1.0, -1.0):
            x0: list = []

            def stop(latest, x0=x0):
                if len(x0) > 1 and x0[1] < k_step + MIN_STEP_CYCLES:
                    x0[1] += 1
                    return False
                try:
                    x = smap.states(latest)
                except KeyError:
                    return False
                if not x0:
                    x0.extend([x[0], 1])
                    return False
                return abs(x[0] - x0[0]) > travel or abs(x[1]) > speed

            def cmd(k, sign=sign, c=c, amp=amp):
                d = dict(neutral)
                if k >= k_step:
                    d[c.command] = c.neutral + sign * amp
                return d

            raw = device.trial(cmd, cycles, stop)
            rows = []
            for sig in raw:
                try:
                    rows.append(smap.states(sig))
                except KeyError:
                    rows.append([math.nan] * spec.n)
            traces.append(np.array(rows, dtype=float))
        m = min(len(traces[0]), len(traces[1]))
        out[v] = (traces[0][:m], traces[1][:m], amp, k_step)
    return out


def _fit(x, y, dt, k_from, delay):
    """LS fit of x(k) − x(k_from) = α dt Σ y(i − delay) − λ dt Σ x(i) over i in [k_from, k)."""
    n = len(x)
    if n - k_from < 4:
        return math.nan, math.nan, math.inf, 0.0
    ys = np.concatenate([np.zeros(delay), y])[:n] if delay else y
    iy = np.concatenate([[0.0], np.cumsum(ys[k_from : n - 1]) * dt])
    xm = 0.5 * (x[k_from : n - 1] + x[k_from + 1 : n])
    ix = np.concatenate([[0.0], np.cumsum(xm) * dt])
    lhs = x[k_from:] - x[k_from]
    mat = np.column_stack([iy, -ix])
    ok = np.isfinite(lhs) & np.isfinite(iy) & np.isfinite(ix)
    if ok.sum() < 4:
        return math.nan, math.nan, math.inf, 0.0
    sol, *_ = np.linalg.lstsq(mat[ok], lhs[ok], rcond=None)
    res = lhs[ok] - mat[ok] @ sol
    ss = float(np.sum((lhs[ok] - lhs[ok].mean()) ** 2))
    r2 = 1.0 - float(np.sum(res**2)) / ss if ss > 0 else 0.0
    alpha, lam = float(sol[0]), float(sol[1])
    if lam < 0:  # an integrator (or an unstable fit): take the pure integrator
        sol1, *_ = np.linalg.lstsq(iy[ok, None], lhs[ok], rcond=None)
        alpha, lam = float(sol1[0]), 0.0
        res = lhs[ok] - iy[ok] * alpha
        r2 = 1.0 - float(np.sum(res**2)) / ss if ss > 0 else 0.0
    return alpha, lam, float(np.sum(res**2)), r2


def rest_noise(segments) -> float:
    """The RMS of a state's white measurement noise from its rest segments: second
    differences, each segment's mean removed (a drift quadratic over the segment, a load
    pulling the axis, leaves a constant there), √(mean(Δ²x²)/6) (Δ² of white noise has
    variance 6σ²). `Layer.noise`, the residual of a quadratic fit to the ten rest samples,
    keeps n − 3 of n degrees of freedom and part of the noise goes into the fit: on the
    shipped emulated sensors it reads 0.55–0.86 of their noise, this 0.76–1.22."""
    d2 = []
    for part in segments:
        part = part[np.isfinite(part)]
        if len(part) > 3:
            d = np.diff(part, 2)
            d2.append(d - d.mean())
    return float(np.sqrt(np.mean(np.concatenate(d2) ** 2) / 6.0)) if d2 else 0.0


def identify(profile, trials) -> list[Layer]:
    spec = profile.control
    dt = 1.0 / spec.rate_hz
    dr = drivers(spec)
    units = _physical_units(profile)
    # the real input upstream of each state
    upstream = {}
    for j in range(spec.n):
        i = j
        while dr[i][0] == "state":
            i = dr[i][1]
        upstream[j] = dr[i][1]
    layers = []
    for j in range(spec.n):
        s = spec.states[j]
        kind, src = dr[j]
        if j == 0:
            layers.append(Layer(0, s.name, "x2 (by construction)", 1.0, 0.0, 0, units[0], units[1], 1.0))
            continue
        plus, minus, amp, k_step = trials[upstream[j]]
        dx = 0.5 * (plus[:, j] - minus[:, j])
        if kind == "input":
            y = np.zeros(len(dx))
            y[k_step:] = amp
            # delay: samples after the first one that could respond until Δx leaves its noise
            pre = dx[:k_step]
            sd = float(np.std(pre[np.isfinite(pre)])) if k_step > 2 else 0.0
            span = abs(dx[-1] - dx[k_step]) if np.isfinite(dx[-1]) else 0.0
            thresh = max(5.0 * sd, 0.02 * span)
            moved = [i for i in range(k_step + 1, len(dx)) if abs(dx[i] - dx[k_step]) > thresh]
            seen = moved[0] - (k_step + 1) if moved else 0
            d = min(MAX_DELAY, seen)
            fit = _fit(dx, y, dt, k_step, d)
            best = (d, fit) if math.isfinite(fit[2]) else None
            if best is None:
                raise InputError(f"advise: no usable step response of x{j + 1} ({s.name}) to u{src}")
            d, (alpha, lam, _, r2) = best
            layers.append(
                Layer(
                    j,
                    s.name,
                    f"u{src}",
                    alpha,
                    lam,
                    d,
                    units[j],
                    spec.controls[src].unit,
                    r2,
                    delay_seen=seen,
                )
            )
        else:
            y = 0.5 * (plus[:, src] - minus[:, src])
            alpha, lam, _, r2 = _fit(dx, y, dt, k_step, 0)
            layers.append(Layer(j, s.name, f"x{src + 1}", alpha, lam, 0, units[j], units[src], r2))
    for ly in layers:
        plus, minus, amp, k_step = trials[upstream[ly.j]]
        rest = [plus[:k_step, ly.j], minus[:k_step, ly.j]]
        res = []  # each trial's rest segment, detrended (a load may drift the state)
        for part in rest:
            part = part[np.isfinite(part)]
            if len(part) > 3:
                t = np.arange(len(part))
                res.append(part - np.polyval(np.polyfit(t, part, 2), t))
        ly.noise = float(np.sqrt(np.mean(np.concatenate(res) ** 2))) if res else 0.0
        ly.white_noise = rest_noise(rest)
    for ly in layers:
        if not (math.isfinite(ly.alpha) and ly.alpha > 0):
            raise InputError(
                f"advise: the step test gave no positive gain for x{ly.j + 1} ({ly.name}) "
                f"from {ly.driver} (got {ly.alpha:.3g}); check the signal signs and the step size"
            )
    return layers


def _physical_units(profile) -> list[str]:
    out = []
    for s in profile.control.states:
        sig = profile.signals.get(s.signal.sources[0])
        out.append(sig.unit if sig is not None else "?")
    return out


# --- choice ---------------------------------------------------------------------------------


def _round_sig(x: float, digits: int = 2, down: bool = False) -> float:
    """x to `digits` significant digits (down: toward zero, so a limit is never crossed)."""
    if x == 0 or not math.isfinite(x):
        return x
    if not down:
        return float(f"{x:.{digits - 1}e}")
    e = math.floor(math.log10(abs(x))) - digits + 1
    return math.floor(x / 10.0**e) * 10.0**e


_LADDER = sorted({m * 10.0**e for e in range(-4, 5) for m in (1.0, 2.0, 5.0)})
#: the 1-2-5 multiples the position scale moves along (× the profile's own)
LADDER_125 = tuple(_LADDER)


def _unit_name(scale: float, unit: str) -> str:
    named = {("m", 100.0): "cm", ("m", 1000.0): "mm", ("m/s", 100.0): "cm/s", ("m/s", 1000.0): "mm/s"}
    for (u, s), name in named.items():
        if unit == u and math.isclose(scale, s, rel_tol=1e-9):
            return name
    if math.isclose(scale, 1.0):
        return unit
    return f"{1.0 / scale:.3g} {unit}"


def choose(
    profile,
    layers: list[Layer],
    inner_margin=INNER_MARGIN,
    zero_margin=ZERO_MARGIN,
    min_ratio=MIN_RATIO,
    gain_margin=GAIN_MARGIN,
    rate_hz: float | None = None,
    noise_frac=NOISE_FRAC,
) -> Advice:
    spec = profile.control
    if rate_hz is not None:
        spec = dataclasses.replace(spec, rate_hz=float(rate_hz))
    dt = 1.0 / spec.rate_hz
    n = spec.n
    h = [0.5 * c.k for c in spec.controls]
    alphas = [ly.alpha for ly in layers]
    lams = [ly.lam for ly in layers]
    delay = max(ly.delay for ly in layers)
    ch = chain(spec)
    inner = ch[-1]
    g0 = h[0] * alphas[0]
    lim_inner = first_order_limit(lams[inner], delay, dt) / dt
    g_inner = lim_inner / inner_margin
    n_layers = len(ch)
    rho = (g_inner / g0) ** (1.0 / (n_layers - 1))
    old = {f"x{j + 1}": s.scale for j, s in enumerate(spec.states)}
    reason = ""
    lowest = None
    rate_ok = True
    if rho < min_ratio:
        need = g0 * min_ratio ** (n_layers - 1) * inner_margin
        lowest = spec.rate_hz * need / lim_inner
        rate_ok = False
        reason = (
            f"at {spec.rate_hz:g} Hz the layers do not fit: the innermost layer "
            f"(x{inner + 1}) may reach {g_inner:.3g} 1/s (its sampling limit {lim_inner:.3g} 1/s / "
            f"{inner_margin:g}), the outer layer runs at g0 = {g0:.3g} 1/s, so {n_layers} layers "
            f"spaced by ≥ {min_ratio:g} need {g0 * min_ratio ** (n_layers - 1):.3g} 1/s; "
            f"lowest rate ≈ {lowest:.0f} Hz (or a smaller k0)"
        )
    zero = {}
    for j in range(n):
        if j not in ch:
            lim = first_order_limit(lams[j], delay, dt) / dt
            zero[j] = _round_sig(lim / zero_margin / (h[j] * alphas[j]), down=True)
    noise = _noise(trials_noise(layers))
    best = None
    rho_top = max(rho, min_ratio)
    rho_try = min_ratio
    while rho_try <= rho_top * 1.0001 or best is None:
        scales = {**_chain_scales(spec, h, alphas, ch, g0, g_inner, rho_try), **zero}
        best = (rho_try, scales)
        if _noise_ok(spec, scales, noise, noise_frac) and _robust_ok(
            spec, alphas, lams, delay, scales, ch, gain_margin
        ):
            break
        if rho_try >= rho_top:
            break
        rho_try = min(rho_try * 1.1, rho_top)
    _rho_used, scales = best
    s_pos_ideal = scales[0]
    s_prof = spec.states[0].scale
    if getattr(spec.states[0], "auto", False) or getattr(spec.states[1], "auto", False):
        s_prof = 1.0
    ladder = [s_prof * m for m in _LADDER]
    below = [s for s in ladder if s <= s_pos_ideal * (1 + 1e-9)]
    above = [s for s in ladder if s > s_pos_ideal * (1 + 1e-9)]
    # the 1-2-5 value just below the ideal (less noise, the innermost stays put), else just above
    candidates = ([max(below)] if below else []) + ([min(above)] if above else [])
    # the profile's own unit first where it is one of the two: the reference, the error
    # figures and the baselines' tunings are in it
    candidates.sort(key=lambda c: not math.isclose(c, s_prof, rel_tol=1e-9))
    if profile.reference_section.get("kind") == "file":
        candidates = [s_prof]  # a shared trajectory file stays in its units
    for s_pos in candidates:
        s_pos = _round_sig(s_pos, 6)
        scales = {**_rescale_position(spec, h, alphas, ch, g_inner, s_pos), **zero}
        scales = {j: (v if j in (0, 1) else _round_sig(v, down=j == ch[-1])) for j, v in scales.items()}
        sc = [scales[j] for j in range(n)]
        bw = _bandwidths(spec, layers, sc)  # in the chosen units
        margins = _margins(spec, alphas, lams, delay, sc, bw, ch, gain_margin, min_ratio, zero_margin)
        if margins["ok"] and _noise_ok(spec, scales, noise, noise_frac):
            break
    if rate_ok and not margins["ok"]:
        rate_ok = False
        reason = f"at {spec.rate_hz:g} Hz the margins do not hold: " + "; ".join(margins["failed"])
    names = _unit_names(profile, sc)
    return Advice(
        profile=profile.name,
        rate_hz=spec.rate_hz,
        layers=layers,
        scales={f"x{j + 1}": sc[j] for j in range(n)},
        units=names,
        bandwidths=bw,
        margins=margins,
        rate_ok=rate_ok,
        reason=reason,
        lowest_rate_hz=lowest,
        position_factor=s_pos / spec.states[0].scale,
        old_scales=old,
        warnings=[
            f"x{ly.j + 1} ({ly.name}): the first-order fit explains its step response poorly "
            f"(R² {ly.fit_r2:.2f} < {FIT_R2_MIN:g}); its gain and the scale built on it are unreliable"
            for ly in layers
            if ly.j > 0 and not ly.fit_r2 >= FIT_R2_MIN
        ]
        + _delay_warnings(layers, bw, dt)
        + widening_warnings(profile, {f"x{j + 1}": sc[j] for j in range(n)}),
    )


def _unit_names(profile, sc) -> dict[str, str]:
    units = _physical_units(profile)
    names = {}
    for j, st in enumerate(profile.control.states):
        f = sc[j] / st.scale
        if not st.auto and math.isclose(f, 1.0, rel_tol=1e-9):
            names[f"x{j + 1}"] = st.unit
        else:
            names[f"x{j + 1}"] = _unit_name(sc[j], units[j])
    return names


def _bandwidths(spec, layers, sc) -> list[float]:
    """½k·α of each layer in the scales sc (module docstring, "Choose")."""
    dr = drivers(spec)
    bw = []
    for j in range(spec.n):
        kind, src = dr[j]
        g = 0.5 * spec.controls[j].k * layers[j].alpha * sc[j]
        bw.append(g / sc[src] if kind == "state" else g)
    return bw


def with_scales(profile, advice: Advice, layers: list[Layer], scales: dict[str, float]) -> Advice:
    """The advice with other scales (the closed-loop refinement's): bandwidths, linearised
    margins and delay warnings recomputed for them from the same measured layers; rate_ok and
    the reason as the advice has them (the closed-loop runs, not the linear margins, judge
    a refined candidate)."""
    spec = dataclasses.replace(profile.control, rate_hz=advice.rate_hz)
    n = spec.n
    sc = [float(scales[f"x{j + 1}"]) for j in range(n)]
    bw = _bandwidths(spec, layers, sc)
    margins = _margins(
        spec,
        [ly.alpha for ly in layers],
        [ly.lam for ly in layers],
        max(ly.delay for ly in layers),
        sc,
        bw,
        chain(spec),
        GAIN_MARGIN,
        MIN_RATIO,
        ZERO_MARGIN,
    )
    dt = 1.0 / spec.rate_hz
    fit_warnings = [w for w in advice.warnings if "first-order fit" in w]
    return dataclasses.replace(
        advice,
        scales={f"x{j + 1}": sc[j] for j in range(n)},
        units=_unit_names(profile, sc),
        bandwidths=bw,
        margins=margins,
        position_factor=sc[0] / profile.control.states[0].scale,
        warnings=fit_warnings + _delay_warnings(layers, bw, dt) + widening_warnings(profile, scales),
    )


def _delay_warnings(layers, bw, dt) -> list[str]:
    """A real-input layer whose response left its noise later than the MAX_DELAY samples the
    margins model (a lag in front of the state, such as a valve's spool, shows as delay): the
    sampling limit at the delay seen, against the layer's g·dt in the chosen units."""
    out = []
    for ly in layers:
        if ly.delay_seen > ly.delay:
            lim = first_order_limit(ly.lam, ly.delay_seen, dt)
            gdt = bw[ly.j] * dt
            out.append(
                f"x{ly.j + 1} ({ly.name}): its step response leaves its noise {ly.delay_seen} samples "
                f"after the step, beyond the {ly.delay} samples of delay the margins model; at "
                f"{ly.delay_seen} samples its sampling limit is g·dt {lim:.3g}, the advised g·dt is "
                f"{gdt:.3g}" + (" (over it: expect a limit-cycle)" if gdt >= lim else "")
            )
    return out


def trials_noise(layers):
    return [ly.noise for ly in layers]


def _noise(sig):
    return [0.0 if not math.isfinite(v) else v for v in sig]


def _linear_law(spec) -> np.ndarray:
    """V of u = V x, every control v = 0..n−1 against the states in their own units: GRC's
    linear part (eqs. 20–21, χ̂ = 0, no saturation): u0 = −h0 x1, u1 = −h1(x2 − u0) − x1,
    chained u_v = −h_v(x_{v+1} − u_{v−1}), a constant-holding layer u_v = −h_v x_{v+1},
    with h_v = k_v/2."""
    n = spec.n
    h = [0.5 * c.k for c in spec.controls]
    kv = np.zeros((n, n))
    kv[0, 0] = -h[0]
    kv[1] = -h[1] * (np.eye(n)[1] - kv[0])
    kv[1, 0] -= 1.0
    for v in range(2, n):
        d = spec.states[v].desired
        row = np.eye(n)[v].copy()
        if type(d) is int:
            row = row - kv[d]
        kv[v] = -h[v] * row
    return kv


def _gain_matrix(spec, scales):
    """K of u_real = K x_phys (GRC's linear part, χ̂ = 0) for the given scales."""
    sc = np.array([scales[j] for j in range(spec.n)])
    return _linear_law(spec)[list(spec.real_inputs)] * sc[None, :]


def carried_noise(spec, scales, noise) -> list[float]:
    """Per real input: the RMS of the sensor noise (per state, physical units) that GRC's
    linear part carries to the command with these scales ({j: scale}), over the command's
    half span."""
    k = _gain_matrix(spec, scales)
    sig = np.sqrt((k**2) @ (np.array(noise) ** 2))
    return [
        float(sv) / (0.5 * (spec.controls[v].u_max - spec.controls[v].u_min))
        for v, sv in zip(spec.real_inputs, sig)
    ]


def _noise_ok(spec, scales, noise, frac):
    if not all(j in scales for j in range(spec.n)):
        return True
    return all(f <= frac for f in carried_noise(spec, scales, noise))


def _robust_ok(spec, alphas, lams, delay, scales, ch, gain_margin):
    sc = [scales.get(j, 1.0) for j in range(spec.n)]
    for j in ch[1:]:
        for m in (1.0 / gain_margin, gain_margin):
            mult = [1.0] * spec.n
            mult[j] = m
            if closed_loop_radius(spec, alphas, lams, delay, sc, mult) >= 1.0:
                return False
    return closed_loop_radius(spec, alphas, lams, delay, sc) < 1.0


def _chain_scales(spec, h, alphas, ch, g0, g_inner, rho):
    """Scales along the chain with the innermost layer at g_inner and the layers outward
    spaced by rho (g_j = g_inner / rho^(L−1−i)); x1 shares x2's scale."""
    L = len(ch)
    g = {ch[i]: g_inner / rho ** (L - 1 - i) for i in range(1, L)}
    inner = ch[-1]
    sc = {inner: g[inner] / (h[inner] * alphas[inner])}
    for i in range(L - 2, 0, -1):
        j, nxt = ch[i], ch[i + 1]
        sc[j] = g[j] * sc[nxt] / (h[j] * alphas[j])
    sc[0] = sc[ch[1]]
    return sc


def _rescale_position(spec, h, alphas, ch, g_inner, s_pos):
    """Scales with the innermost at g_inner and the position scale s_pos: the middle
    layers share the product Π g = Π(h α)·s_pos geometrically."""
    L = len(ch)
    inner = ch[-1]
    sc = {inner: g_inner / (h[inner] * alphas[inner]), 0: s_pos, ch[1]: s_pos}
    mids = ch[1:-1]
    if len(mids) > 1:
        hprod = math.prod(h[j] * alphas[j] for j in ch[1:])
        prod_mid = hprod * s_pos / g_inner
        # geometric: g_mid_i = g_inner / r^(L−1−i) with Π over mids = prod_mid
        expo = sum(L - 1 - i for i in range(1, L - 1))
        r = (g_inner ** len(mids) / prod_mid) ** (1.0 / expo) if prod_mid > 0 else 1.0
        g = {ch[i]: g_inner / r ** (L - 1 - i) for i in range(1, L - 1)}
        for i in range(L - 2, 1, -1):
            j, nxt = ch[i], ch[i + 1]
            sc[j] = g[j] * sc[nxt] / (h[j] * alphas[j])
    return sc


def _margins(spec, alphas, lams, delay, sc, bw, ch, gain_margin, min_ratio, zero_margin) -> dict:
    dt = 1.0 / spec.rate_hz
    n = spec.n
    radius = closed_loop_radius(spec, alphas, lams, delay, sc)
    per_layer = {}
    failed = []
    for j in range(1, n):
        # a constant-holding layer is set at the sampling limit / zero_margin by design
        gm = zero_margin if j not in ch else gain_margin

        def stable(m, j=j):
            mult = [1.0] * n
            mult[j] = m
            return closed_loop_radius(spec, alphas, lams, delay, sc, mult) < 1.0

        lo_ok, hi_ok = stable(1.0 / gm), stable(gm)
        # the range actually tolerated (bisection on a log scale, up to ×10)
        rng = []
        for direction in (-1.0, 1.0):
            a, b = 0.0, math.log(10.0)
            if stable(math.exp(direction * b)):
                rng.append(math.exp(direction * b))
                continue
            for _ in range(25):
                mid = 0.5 * (a + b)
                if stable(math.exp(direction * mid)):
                    a = mid
                else:
                    b = mid
            rng.append(math.exp(direction * a))
        per_layer[f"x{j + 1}"] = {"alpha_factor_range": rng, "asked": gm, "holds": bool(lo_ok and hi_ok)}
        if not (lo_ok and hi_ok):
            failed.append(f"x{j + 1} tolerates α × [{rng[0]:.2g}, {rng[1]:.2g}], not [1/{gm:g}, {gm:g}]")
    ratios = [bw[ch[i + 1]] / bw[ch[i]] for i in range(len(ch) - 1)]
    for i, r in enumerate(ratios):
        if r < min_ratio:
            failed.append(f"bandwidth ratio x{ch[i + 2 - 1] + 1}/x{ch[i] + 1} = {r:.2g} < {min_ratio:g}")
    # the README's three-layer condition g2 > g0 + α0α1/g1 (in the chosen units)
    # the position layer's gain is the profile's; the spacing bounds it: ½k0·α0 ≤ g1 / min_ratio
    k0_max = 2.0 * bw[ch[1]] / (min_ratio * alphas[0]) if len(ch) >= 2 else math.inf
    routh = None
    if len(ch) >= 3:
        a1 = alphas[ch[1]] * sc[ch[1]] / sc[ch[2]]
        routh = bw[ch[2]] / (bw[ch[0]] + alphas[0] * a1 / bw[ch[1]])
    return {
        "closed_loop_radius": radius,
        "inner_g_dt": bw[ch[-1]] * dt,
        "inner_limit_g_dt": first_order_limit(lams[ch[-1]], delay, dt),
        "spacing_ratios": ratios,
        "min_ratio": min_ratio,
        "k0_max": k0_max,
        "routh_g2_over_g0_plus_inv_g1": routh,
        "gain_margin_asked": gain_margin,
        "layers": per_layer,
        "zero_holding_g_dt": {f"x{j + 1}": bw[j] * dt for j in range(n) if j not in ch},
        "delay_samples": delay,
        "ok": not failed and radius < 1.0,
        "failed": failed + ([] if radius < 1.0 else [f"closed-loop radius {radius:.3f} ≥ 1"]),
    }


def advise(
    profile, device=None, rate_hz=None, refine: bool = False, refine_runs: int | None = None, **kw
) -> Advice:
    """Measure and choose. `device`: an EmulatedDevice (default) or a BusDevice. `refine`:
    then verify and refine the choice in closed loop on the same device
    (grc_hil.analysis.refine; `grc-hil advise` does unless told `--no-refine`), in at most
    `refine_runs` closed-loop runs (default refine.MAX_RUNS)."""
    if device is None:
        from grc_hil.emulation.probe import EmulatedDevice

        device = EmulatedDevice(profile)
    m_kw = {k: kw.pop(k) for k in ("step_frac", "max_s", "travel_frac", "speed_frac") if k in kw}
    trials = measure(profile, device, **m_kw)
    layers = identify(profile, trials)
    out = choose(profile, layers, rate_hz=rate_hz, **kw)
    if refine:
        from grc_hil.analysis import refine as rf

        out = rf.refine(profile, device, out, layers, max_runs=refine_runs or rf.MAX_RUNS)
    return out


# --- writing --------------------------------------------------------------------------------

_REF_POSITION_KEYS = ("q0", "q1", "v0", "v1", "a0", "a1", "v_max", "a_max")


def _virtual_limits(spec, new: list[float], old: list[float]) -> dict[int, tuple[float, float]]:
    """Each virtual control's limits in the new units (u_v is in the unit of x_{v+1}):
    converted, then, inner to outer, widened where the profile's limit let u_v drive the
    next control to its limit (module docstring, "Write")."""
    lims = {v: (c.u_min, c.u_max) for v, c in enumerate(spec.controls)}  # centred on a neutral
    for v in range(spec.n):
        if v in spec.real_inputs:
            continue
        f = new[v + 1] / old[v + 1]
        c = spec.controls[v]
        lims[v] = (_round_sig(float(c.u_min) * f, 4), _round_sig(float(c.u_max) * f, 4))
    for v in sorted((v for v in range(spec.n - 1) if v not in spec.real_inputs), reverse=True):
        if not _chained(spec, v):
            continue
        h = 0.5 * spec.controls[v + 1].k
        c_old, c_next = spec.controls[v], spec.controls[v + 1]
        lo, hi = lims[v]
        nlo, nhi = lims[v + 1]
        if c_old.u_max * h >= c_next.u_max and hi * h < nhi:
            hi = _round_up(nhi / h)
        if c_old.u_min * h <= c_next.u_min and lo * h > nlo:
            lo = -_round_up(-nlo / h)
        lims[v] = (lo, hi)
    return {v: lims[v] for v in range(spec.n) if v not in spec.real_inputs}


def widening_warnings(profile, scales: dict[str, float]) -> list[str]:
    """A virtual limit the new units widen beyond the profile's, in the signal's own unit
    (to keep it able to drive the next control to its limit): a physical bound there (a
    current, a pressure) is the profile's to keep."""
    spec = profile.control
    new = [scales[f"x{j + 1}"] for j in range(spec.n)]
    old = [st.scale for st in spec.states]
    units = _physical_units(profile)
    out = []
    for v, (lo, hi) in _virtual_limits(spec, new, old).items():
        c = spec.controls[v]
        was = (c.u_min / old[v + 1], c.u_max / old[v + 1])
        now = (lo / new[v + 1], hi / new[v + 1])
        if now[1] > was[1] * 1.01 or now[0] < was[0] * 1.01:
            out.append(
                f"u{v}: its limits widen to [{now[0]:.3g}, {now[1]:.3g}] {units[v + 1]} from the "
                f"profile's [{was[0]:.3g}, {was[1]:.3g}] (to keep u{v} able to drive u{v + 1} to its "
                "limit); keep the profile's where that is a physical bound"
            )
    return out


def advised_profile(profile, adv: Advice) -> dict:
    """The profile's YAML mapping with the chosen scales, limits and reference in those units,
    at the rate they were chosen for (`--rate`)."""
    from grc_hil.config.profile import load_yaml

    raw = load_yaml(profile.text)
    spec = profile.control
    if adv.rate_hz != spec.rate_hz:
        raw["rate_hz"] = adv.rate_hz
    new = [adv.scales[f"x{j + 1}"] for j in range(spec.n)]
    old = [s.scale for s in spec.states]
    for j in range(spec.n):
        st = raw["states"][f"x{j + 1}"]
        st["scale"] = new[j]
        st["unit"] = adv.units[f"x{j + 1}"]
    for v, (lo, hi) in _virtual_limits(spec, new, old).items():
        c = raw["controls"][f"u{v}"]
        c["u_min"], c["u_max"] = lo, hi
        c["unit"] = adv.units[f"x{v + 2}"]
    f = new[0] / old[0]
    ref = raw["reference"]
    if f != 1.0 and ref.get("kind") != "file":
        for key in _REF_POSITION_KEYS:
            if key in ref:
                ref[key] = _round_sig(float(ref[key]) * f, 6)
        if ref.get("kind") == "via_points":
            for p in ref["points"]:
                for key in ("q", "v", "a"):
                    if key in p:
                        p[key] = _round_sig(float(p[key]) * f, 6)
        if ref.get("kind") == "velocity":
            ref["points"] = [[t, _round_sig(float(vv) * f, 6)] for t, vv in ref["points"]]
        lim = ref.get("limits")
        if isinstance(lim, dict):
            for key in ("v_max", "a_max"):
                if key in lim:
                    lim[key] = _round_sig(float(lim[key]) * f, 6)
        for sect in ("remote",):
            r = ref.get(sect)
            if isinstance(r, dict):
                for key in ("min", "max", "max_rate", "safe"):
                    if key in r:
                        r[key] = _round_sig(float(r[key]) * f, 6)
    return raw


def _chained(spec, v: int) -> bool:
    """Whether u_{v+1} is driven through Sat(u_v): u1 through z2 = x2 − ẋ_d − Sat(u0), a
    chained layer through z_{v+2} = x_{v+2} − Sat(u_v) (not the PMSM's i_d layer)."""
    if v + 1 >= spec.n:
        return False
    return v == 0 or spec.states[v + 1].desired == v


def _round_up(x: float, digits: int = 2) -> float:
    """x > 0 to `digits` significant digits, away from zero (a widened limit stays wide enough)."""
    e = math.floor(math.log10(x)) - digits + 1
    return math.ceil(x / 10.0**e - 1e-9) * 10.0**e


def comment_block(adv: Advice, command: str) -> str:
    L = [
        f"# Scales chosen by `{command}` from step tests"
        + (" and closed-loop trials" if adv.refinement.get("chosen") else "")
        + " (no plant model):",
        "# measured layer gains (physical units, ± step trials around the neutral):",
    ]
    for ly in adv.layers:
        L.append(
            f"#   x{ly.j + 1} {ly.name}: α = {ly.alpha:.4g} {ly.unit}/s per {ly.driver_unit} "
            f"from {ly.driver}, decay {ly.lam:.3g} 1/s, delay {ly.delay} samples, fit R² {ly.fit_r2:.3f}"
        )
    m = adv.margins
    L.append(
        "# bandwidths ½k·α in the chosen units [1/s]: "
        + ", ".join(f"x{j + 1} {g:.3g}" for j, g in enumerate(adv.bandwidths))
    )
    L.append(
        f"# margins: spacing ratios {', '.join(f'{r:.2g}' for r in m['spacing_ratios'])} "
        f"(≥ {m['min_ratio']:g}); innermost g·dt {m['inner_g_dt']:.3g} of its limit "
        f"{m['inner_limit_g_dt']:.3g}; closed-loop radius {m['closed_loop_radius']:.4f}"
    )
    for name, g in m["zero_holding_g_dt"].items():
        L.append(
            f"#   {name} holds a constant: g·dt {g:.3g} (the stiffest the sampling allows / {ZERO_MARGIN:g})"
        )
    for name, d in m["layers"].items():
        lo, hi = d["alpha_factor_range"]
        L.append(f"#   {name} stays stable with its α × [{lo:.2g}, {hi:.2g}]")
    if math.isfinite(m.get("k0_max", math.inf)):
        L.append(
            f"#   the spacing allows the position layer's k0 up to {m['k0_max']:.3g} "
            f"(½k0 ≤ x2's bandwidth / {m['min_ratio']:g})"
        )
    if m.get("routh_g2_over_g0_plus_inv_g1") is not None:
        L.append(f"#   g2 / (g0 + α/g1) = {m['routh_g2_over_g0_plus_inv_g1']:.3g} (> 1 needed)")
    for w in adv.warnings:
        L.append(f"# warning: {w}")
    L += _refinement_lines(adv.refinement)
    L.append(f"# rate_ok: {adv.rate_ok}" + (f" ({adv.reason})" if adv.reason else ""))
    return "\n".join(L) + "\n"


def _trial_line(t: dict) -> str:
    sc = ", ".join(f"{k} {v:.3g}" for k, v in t["scales"].items())
    if t["ok"]:
        fails = list(dict.fromkeys(r.split(":", 1)[0] for r in t.get("margin_failures", [])))
        if fails:
            return (
                f"{sc}: passes every run that decides, worst RMS {t['worst_rms']:.3g}; "
                f"does not hold the margin probe {', '.join(fails)}"
            )
        return f"{sc}: passes every run, worst RMS {t['worst_rms']:.3g}"
    more = len(t["reasons"]) - 2
    return f"{sc}: " + "; ".join(t["reasons"][:2]) + (f" (+{more} more)" if more > 0 else "")


def _refinement_lines(r: dict) -> list[str]:
    if not r:
        return []
    if "skipped" in r:
        return [f"# closed-loop check skipped: {r['skipped']}"]
    L = [
        "# closed-loop check (grc_hil/analysis/refine.py): GRC with this control section on a test",
        f"#   trajectory, {r['test_trajectory']};",
        f"#   each candidate also with {', '.join(r['probes'])};",
        *(
            [
                f"#   margin probes (reported and a tie-breaker, they do not decide): {', '.join(r['margin_probes'])}"
                f" (the step tests saw {r['latency_samples']} samples of latency, under the "
                f"{r['latency_threshold']} from which one more sample is within the harness's ±30 %);"
            ]
            if r.get("margin_probes")
            else []
        ),
        f"#   {r['criteria']}; {r['runs']} runs (at most {r['max_runs']})"
        + (
            f" and {r['reference_runs']} on the profile's own reference (its first {r['reference_s']:g} s)"
            if r.get("reference_runs")
            else ""
        ),
        f"#   open-loop advice: {_trial_line(r['open_loop'])}",
    ]
    seen = [r["open_loop"]["scales"], r["chosen"]["scales"]]
    tried = []
    for t in r["trials"]:
        if t["scales"] not in seen:
            seen.append(t["scales"])
            tried.append(t)
    for t in tried:
        L.append(f"#   tried {_trial_line(t)}")
    if r["changed"]:
        L.append(f"#   chosen: {_trial_line(r['chosen'])}")
    else:
        L.append("#   chosen: the open-loop advice")
    return L


def write_profile(profile, adv: Advice, path: str, command: str) -> None:
    import yaml

    raw = advised_profile(profile, adv)
    header = []
    for line in profile.text.splitlines():
        if line.startswith("#") and "Scales chosen by" not in line:
            header.append(line)
        else:
            break
    body = yaml.safe_dump(raw, sort_keys=False, allow_unicode=True, width=100, default_flow_style=None)
    text = ("\n".join(header) + "\n" if header else "") + comment_block(adv, command) + body
    try:
        with open(path, "w", encoding="utf-8") as f:
            f.write(text)
    except OSError as exc:
        raise InputError(f"--out {path}: cannot write: {exc.strerror}") from None
