"""Closed-loop verification and refinement of the advised scales (`grc-hil advise`).

The step tests of `grc_hil.analysis.advise` see each layer at rest, through a linear
first-order fit with at most `advise.MAX_DELAY` samples of delay. What they cannot see — a
pneumatic valve's gain growing towards a stroke end, a spool lag longer than the modelled
delay, a salient drive at speed — shows when the loop is closed. This stage closes it, on
the same device (the emulator standing in for it, or a real device with `--bus`), and
still measures only: commands in, signals out; no plant parameter.

**Test trajectory.** Not the profile's reported reference: built from that reference's
range (the positions and the peak speed it uses), in the profile's x1 units. A position
reference (error on x1) becomes three rest-to-rest quintic moves with dwells: 60 % of the
stroke at 80 % of the peak speed, the rest of the stroke to the far end at 60 %, and back
to 30 % of the stroke at the full peak speed (`position_test`). A speed reference (error
on x2) becomes a speed program: 60 % of the peak, the peak, −50 % of it, and a stop, with
ramps at the reference's peak acceleration (`speed_test`).

**Candidates.** From the open-loop advice, a coordinate search over the scale groups
(x1 and x2 always on one scale; then each other state): one step up or down a ladder
(x1/x2 along the 1-2-5 multiples of the profile's own scale; each other state along the
1-2-5 multiples of its own, at least `MIN_STEP`× away or onto the profile's own, so the
search can come back to the unit the profile's limits are in; × 2 or ÷ 2 for a state left
to `auto`), repeated in the direction that improves, at most `MAX_STEPS` steps per group
and direction, at most `MAX_PASSES` passes over the groups. Where the open-loop advice fails
its own runs, the step tests' picture of the device is refuted (their linear margins said
it holds every chained gain ×0.5…2), and the search then (a) takes the groups innermost
first, x1/x2 last: the outer layers' accuracy rests on the inner ones being stable, and a
limit-cycling command is an inner layer too stiff (a larger pneumatic cylinder: the step
tests' acceleration unit is 10–30× too stiff, and stepping the position unit first took it
10× coarser before the acceleration unit was reached); (b) while the current candidate fails,
walks a direction on through candidates that fail no closer to passing, up to `FAIL_STEPS`
of them (a failing nominal run costs one run); (c) prunes no candidate by the step tests'
gains (`_Search.out_of_order`) and (d) lets the delay probes, and every layer's gain ×2 on
the profile's own reference, decide (below).

**Runs per candidate.** GRC with the profile's own control section (built from its
ControlSpec, the candidate's scales and limits) on the test trajectory, and probes a
careful engineer runs on a rig, each a model-free counterpart of a harness variation
(`robustness`): the command's deviation from its neutral multiplied by `GAIN_PROBES` (0.5
and 2: the device's gain halved or doubled, as the harness's ±30 % parameters move it
several at a time); each chained inner state (x3, x4 where Sat(u_{j−1}) drives them) read
× `SENSOR_PROBE` (a sensor's gain off: that layer's gain × 0.5 and the gain of the layer
it serves × 2, the two moving against each other as a larger bore, displacement or a
perturbed plant moves them); the measured states with added noise so that its total is
`NOISE_PROBE`× the white noise the step tests saw at rest (`advise.rest_noise`), then each
read to `QUANT_BITS` bits over twice the largest |x_j| of the candidate's own run (the
harness's noise ×3 with 16-bit quantisation over twice each state's nominal peak); and one
more sample of delay (`DELAY_PROBE`), alone and with the halved gain. Each run is judged with the robustness harness's criteria
(`robustness.verdict`, against the candidate's own unperturbed run: finite, RMS ≤ 3× and
max ≤ 5× its own, no command or virtual control at a limit more than 25 % of cycles, no
limit-cycling).

**Which probes decide.** The harness varies no delay. Where the step tests saw a real-input
layer respond `LATENCY_SAMPLES` or more samples late (a valve's spool lag), ±30 % of that
latency, the harness's range for a lag, is a sample or more, and the two delay probes
decide like the others. Elsewhere (the electric drives: no latency of their own) they are
**margin probes**: run after the others on a candidate that passes those, reported (the
candidate's `margin_failures`, a warning on the chosen one, a line in the comment block)
and a tie-breaker, but they do not fail it: Experiment 1's current layers run at their
sampling limit, so one more sample breaks every candidate, the profile's own scales too,
which pass the whole harness. Where the open-loop advice failed its runs, the latency the
step tests saw is no more trusted than their gains, and the delay probes decide there too
(a pneumatic cylinder with 4× the valve and dead volumes responds with no latency the step
tests see, and the units that pass every other probe limit-cycle its valve on the
harness's bore ×2). A candidate passes when every run that decides does; its
score is its worst RMS error over those runs, in the error state's signal unit.

**On the profile's own reference.** Where the delay probes decide, one more probe does:
every layer's gain ×2 at once (`every_gain_doubled`: each chained inner state read × ½ of
the one it serves, the command × 2 / the factor of the state it drives), run on the
profile's own reference program (its first `robustness.DURATION_CAP` s, as the harness
runs it) and judged against the candidate's own run there, which must pass the criteria
too. A valve's gain is a product of several uncertain factors (its flow coefficient, the
oil's or air's stiffness over a chamber volume) that the harness's plants move together,
as a larger displacement doubles a motor's torque per pressure and its flow per speed at
once; the reference is the user's, not a plant parameter. The test trajectory does not
show it: on `hda_wheel_motor_spool` x1, x2 in 1.25 cm hold every gain ×2 there (1.5× their
own run) but not on the profile's program (3.4×), where the harness's 2× displacement and
adversarial plant fail them; 2.5 cm hold it (0.7×). Elsewhere it is not run: an electric
drive's current layers run near their sampling limit and the harness moves their gain by
one ±30 % parameter (`pmsm_rotary_eda`'s own scales, which pass the whole harness, limit-
cycle its velocity layer's i_q demand with every gain ×2). These runs are not counted in
`max_runs` (at most two per candidate that passes every probe on the test trajectory).

A candidate whose chained layers are out of order by the step tests' gains (an inner
layer slower than the one it serves, where both fits are reliable, and while the open-loop
advice built on them holds) is not run: GRC drops
the derivative of each virtual control, and the probes on the nominal device do not show
what a plant with other parameters then does (the harness's adversarial plants do). An
inner layer that carries an integral layer (`integral: C`) is left to the runs: its ½k·α
is not its bandwidth, and the advisor does not model the integral layers.

**Choice.** A passing candidate replaces a failing one; between passing candidates one
must score at least `IMPROVE`× lower to replace the current one (the test trajectory is not
the reference: small differences do not carry over), or score within `TIE`× of it (either
way, its worst and its own run's RMS) and then win on, in order: holding the margin probes
where the other does not; being softer, its gains carrying less of the measured sensor
noise to the commands (`advise.carried_noise`; of two gains that track alike, the lower is
the one with more room for what no probe reproduces); more of its scales being the
profile's own (its limits and tunings are in those units). Neither way does a candidate
replace one that holds **less headroom** (`HEADROOM`) within the harness's error bounds and
degrade there more than `IMPROVE`× as much: each passing candidate is also run on the
profile's own reference with every virtual control's limits × `HEADROOM` (its real commands'
limits as they are), and its degradation there is max(RMS / 3, max / 5) against its own
run on the reference (the harness's error bounds, relative). With less of its demands'
range left for the load and the device, part of the error is set by the limits, not by
the unit, and a finer unit, whose own error is smaller, is nearer the harness's relative
bound on a plant that takes that range (a heavier load, a smaller area): `hda_cylinder`
in 2.5 cm tracks 2× better than its 5 cm, and degrades 0.58 against 0.39 with the
pressure demand's limit halved; the harness's adversarial plant (the load × 1.5, the area
× 0.7) fails it (RMS 3.55× its own nominal) and passes 5 cm (2.72×). Where the current
candidate does not hold the halved limits either (the universal motor's: its load needs
more than half its limits in any unit), they rank nothing. Between failing ones, the one
that survives more runs, then the one closer to passing. A candidate whose unperturbed run
cannot beat the current one is not probed further (its score is at least that run's RMS).
**Budget:** at most `MAX_RUNS` closed-loop runs (each the trajectory's length, 5–6 s of
device time; 2–20 s of wall time for the shipped 1 kHz emulated profiles here). When no
candidate passes the probes that decide, the advice is refused with the reasons of the
best one.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np

from grc_hil.analysis import advise as adv
from grc_hil.analysis import robustness as rb
from grc_hil.inputs.trajectory import Segments, VelocityProgram, quintic_coefficients

log = logging.getLogger(__name__)

GAIN_PROBES = (0.5, 2.0)
DELAY_PROBE = 1
NOISE_PROBE = 3.0
#: the noise probe's quantisation, over twice each state's peak in the candidate's own run
QUANT_BITS = 16
#: a chained inner state's measurement read × this: its layer's gain × this, the gain of
#: the layer it serves ÷ this
SENSOR_PROBE = 0.5
#: a real-input layer whose step response left its noise this many samples late or later
#: has a latency of its own (a valve's spool lag): ±30 % of it, the range the harness gives
#: a lag parameter, is at least a sample, so there the delay probes decide
LATENCY_SAMPLES = 4
MAX_STEPS = 3
#: while the current candidate fails, how many candidates that fail too a direction walks through
FAIL_STEPS = 5
#: the smallest step of a scale other than x1/x2's along the 1-2-5 multiples of the profile's own
MIN_STEP = 1.25
MAX_PASSES = 3
MAX_RUNS = 80
IMPROVE = 1.25
#: the virtual controls' limits × this in the headroom run (`_Search.headroom`, "Choice")
HEADROOM = 0.5
TIE = 1.05
DWELL_S = 0.3


# --- the test trajectory ---------------------------------------------------------------------


def _reference_range(profile):
    """(start, lowest, highest position, peak |speed|, peak |acceleration|) of the
    reference, in the profile's x1 units."""
    ref = profile.reference
    dur = float(getattr(ref, "duration", 0.0) or 10.0)
    ts = np.linspace(0.0, dur + 1.0, 2000)
    r = np.array([ref.sample(float(t)) for t in ts])
    return (
        float(r[0, 0]),
        float(np.min(r[:, 0])),
        float(np.max(r[:, 0])),
        float(np.max(np.abs(r[:, 1]))),
        float(np.max(np.abs(r[:, 2]))),
    )


def position_test(q_start: float, q_far: float, v_peak: float) -> Segments:
    """Three rest-to-rest quintic moves with dwells, covering q_start … q_far (module
    docstring). A rest-to-rest quintic over Δq in T peaks at 1.875·Δq/T."""
    span = q_far - q_start
    moves = ((0.6, 0.8), (1.0, 0.6), (0.3, 1.0))  # (target fraction of the stroke, speed fraction)
    segs = []
    t, q = 0.0, q_start
    for frac, vf in moves:
        t += DWELL_S
        q1 = q_start + frac * span
        dur = max(1.875 * abs(q1 - q) / (vf * v_peak), 0.05)
        segs.append((t, t + dur, quintic_coefficients(0.0, dur, q, 0.0, 0.0, q1, 0.0, 0.0)))
        t, q = t + dur, q1
    # a hold to the end of the run: a constant segment
    segs.append((t, t + DWELL_S, (q, 0.0, 0.0, 0.0, 0.0, 0.0)))
    return Segments(segs)


def speed_test(v_peak: float, a_peak: float, x0: float) -> VelocityProgram:
    """A speed program through 0.6, 1, −0.5 and 0 of the peak speed, ramps at a_peak."""
    pts = [[0.0, 0.0], [DWELL_S, 0.0]]
    t, v = DWELL_S, 0.0
    for target, hold in ((0.6, 1.0), (1.0, 1.0), (-0.5, 1.0), (0.0, 0.6)):
        tv = target * v_peak
        t += max(abs(tv - v) / a_peak, 0.05)
        pts.append([t, tv])
        t += hold
        pts.append([t, tv])
        v = tv
    return VelocityProgram(pts, x0=x0)


def test_trajectory(profile):
    """(reference object in the profile's x1 units, one-line description)."""
    spec = profile.control
    q0, lo, hi, vpk, apk = _reference_range(profile)
    if spec.error_state == 1:
        if not vpk > 0:
            raise ValueError("the reference never moves: no speed range to test")
        a = apk if apk > 0 else vpk
        return speed_test(vpk, a, q0), (
            f"speed program 0 → 0.6, 1, −0.5 × the reference's peak {vpk:.4g} → 0 "
            f"(x1 units/s), ramps at {a:.4g}/s², {DWELL_S:g}–1 s holds"
        )
    far = hi if abs(hi - q0) >= abs(lo - q0) else lo
    if not (abs(far - q0) > 0 and vpk > 0):
        raise ValueError("the reference never moves: no stroke to test")
    return position_test(q0, far, vpk), (
        f"quintic moves {q0:.4g} → 60 % → {far:.4g} (the reference's far end) → 30 % of the "
        f"stroke (x1 units) at 0.8, 0.6, 1 × the reference's peak speed {vpk:.4g}, {DWELL_S:g} s dwells"
    )


class _Program:
    """The profile's own reference, cut to `duration` s."""

    def __init__(self, ref, duration: float):
        self.ref, self.duration = ref, duration

    def sample(self, t):
        return self.ref.sample(t)


class _Scaled:
    """The test trajectory in a candidate's x1 units."""

    def __init__(self, ref, factor: float):
        self.ref, self.f = ref, factor
        self.duration = ref.duration

    def sample(self, t):
        x, v, a = self.ref.sample(t)
        f = self.f
        return x * f, v * f, a * f


# --- one closed-loop run through the device ----------------------------------------------


class _Loop:
    """GRC closed through `device.trial`: the device calls `stop(latest)` with each cycle's
    measurements before it asks `command(k)` for that cycle's command (read → update →
    write; the command limited just before it is written)."""

    def __init__(
        self,
        profile,
        reference,
        gain: float = 1.0,
        extra_delay: int = 0,
        noise=None,
        seed: int = 0,
        sensor=None,
        quantum=None,
    ):
        from grc_hil.control.grc import GRC
        from grc_hil.control.mapping import StateMap

        spec = profile.control
        self.spec = spec
        self.smap = StateMap(spec)
        self.ctl = GRC(spec, dict(profile.tuning.get("grc", {})))  # from the ControlSpec only
        self.ref = reference
        self.dt = 1.0 / spec.rate_hz
        self.gain, self.delay = gain, extra_delay
        #: per state index, the factor its measurement is read with (a sensor's gain off)
        self.sensor = dict(sensor or {})
        #: per state, the std of the noise added to the measured state (its units), or None
        self.noise = list(noise) if noise is not None and any(noise) else None
        #: per state, the resolution its measurement is read with (its units; 0: exact), or None
        self.quantum = list(quantum) if quantum is not None and any(quantum) else None
        self.peak = [0.0] * spec.n  # the largest |x_j| read
        self.rng = np.random.default_rng([seed, 0x52])
        self.names = spec.commands
        self.neutral = spec.command_neutral
        self.lo = [c[0] for c in spec.command_limits]
        self.hi = [c[1] for c in spec.command_limits]
        self.safe = spec.safe_command
        #: integral layer name → ((u_min, u_max), [(u_I, Sat(u_I))] per cycle)
        self.integral: dict[str, tuple[tuple[float, float], list]] = {
            key: ((d["u_min"], d["u_max"]), [])
            for key, d in self.ctl.diagnostics().get("integral", {}).items()
        }
        self.queue: list[dict] = []
        self.k = 0
        self.rows: list[tuple] = []
        self.nonfinite = False

    def stop(self, latest) -> bool:
        spec = self.spec
        try:
            x = self.smap.states(latest)
        except KeyError:
            self.queue.append(dict(self.safe))
            return False
        if self.sensor:
            x = [xi * self.sensor.get(j, 1.0) for j, xi in enumerate(x)]
        if self.noise is not None:
            x = [xi + sd * float(self.rng.standard_normal()) for xi, sd in zip(x, self.noise)]
        if self.quantum is not None:
            x = [q * math.floor(xi / q + 0.5) if q > 0 else xi for xi, q in zip(x, self.quantum)]
        self.peak = [max(p, abs(xi)) for p, xi in zip(self.peak, x)]
        r = self.ref.sample(self.k * self.dt)
        self.k += 1
        u = [a + b for a, b in zip(self.ctl.update(x, r), self.neutral)]
        if not all(math.isfinite(v) for v in (*x, *u)):
            self.nonfinite = True
            return True
        e = spec.error_state
        self.rows.append((x[e] - r[min(e, 1)], tuple(u), tuple(self.ctl.u), tuple(self.ctl.u_sat)))
        if self.integral:  # GRC's integral layers (`ui4`): virtual controls too
            for key, d in self.ctl.diagnostics()["integral"].items():
                self.integral[key][1].append((d["u"], d["u_sat"]))
        g = self.gain
        cmd = {}
        for name, v, n, lo, hi in zip(self.names, u, self.neutral, self.lo, self.hi):
            cmd[name] = min(max(n + g * (v - n), lo), hi)
        self.queue.append(cmd)
        return False

    def command(self, k: int) -> dict:
        i = len(self.queue) - 1 - self.delay
        return self.queue[i] if i >= 0 else dict(self.safe)

    def metrics(self) -> dict:
        spec = self.spec
        if self.nonfinite or not self.rows:
            return {
                "finite": False,
                "error": "non-finite state or command" if self.nonfinite else "no samples",
            }
        e = np.array([r[0] for r in self.rows])
        u_raw = np.array([r[1] for r in self.rows])
        u = np.array([r[2] for r in self.rows])
        us = np.array([r[3] for r in self.rows])
        lo, hi = np.array(self.lo), np.array(self.hi)
        at_lo, at_hi = u_raw <= lo, u_raw >= hi
        virt_sat, virt_sw = rb.virtual_use(
            spec,
            u,
            us,
            {
                k: (lim, np.array(vals, dtype=float).reshape(-1, 2))
                for k, (lim, vals) in self.integral.items()
            },
        )
        return {
            "finite": True,
            "faults": [],
            "rms_error": float(np.sqrt(np.mean(e * e))),
            "max_error": float(np.max(np.abs(e))),
            "real_saturated": {
                n: float(np.mean(at_lo[:, i] | at_hi[:, i])) for i, n in enumerate(self.names)
            },
            "real_switches": {n: rb.switches(at_lo[:, i], at_hi[:, i]) for i, n in enumerate(self.names)},
            "virtual_saturated": virt_sat,
            "virtual_switches": virt_sw,
            "x_peak": list(self.peak),
        }


def closed_loop(
    device,
    profile,
    reference,
    gain: float = 1.0,
    extra_delay: int = 0,
    noise=None,
    sensor=None,
    quantum=None,
) -> dict:
    """One run of GRC (the profile's control section) on `device` along `reference` (in
    the profile's x1 units), the command's deviation × `gain`, `extra_delay` samples late,
    `noise` (per state, its units) added to the measured states, `sensor` (state index →
    factor) multiplying them, then each read to its `quantum` (per state, its units).
    Its metrics include `x_peak`, the largest |x_j| read."""
    loop = _Loop(profile, reference, gain, extra_delay, noise, sensor=sensor, quantum=quantum)
    cycles = int(round((reference.duration + DWELL_S) * profile.control.rate_hz))
    device.trial(loop.command, cycles, loop.stop)
    return loop.metrics()


# --- candidates -----------------------------------------------------------------------------


@dataclasses.dataclass
class Trial:
    scales: dict
    ok: bool
    score: float  # worst RMS over the runs (signal unit), inf when it failed
    nominal_rms: float
    runs: int
    survived: int  # runs passed before the first failing one
    #: the largest verdict score over its runs (robustness.verdict: > 1 fails): the failing
    #: run's when it failed
    margin: float
    reasons: list[str]
    rms: dict  # run name → RMS (signal unit)
    #: the sensor noise its gains carry to the commands (advise.carried_noise, the largest):
    #: lower is softer
    noise_gain: float = math.nan
    #: the margin probes it fails (`Probe.margin`), with the reasons: reported, not a failure
    margin_failures: list[str] = dataclasses.field(default_factory=list)
    #: whether every margin probe ran (False: the run budget ended first, or it failed
    #: a probe that decides)
    margins_run: bool = False
    #: how many of its scales are the profile's own
    own: int = 0
    #: its verdict score with every virtual limit × HEADROOM on the reference (`_Search.headroom`)
    headroom: float = math.nan

    def as_json(self) -> dict:
        return {
            "scales": self.scales,
            "ok": self.ok,
            "worst_rms": self.score,
            "nominal_rms": self.nominal_rms,
            "runs": self.runs,
            "verdict_score": self.margin,
            "carried_noise": self.noise_gain,
            "reasons": self.reasons,
            "rms": self.rms,
            "margin_failures": self.margin_failures,
            "margins_run": self.margins_run,
            "headroom": self.headroom,
        }

    @property
    def holds_margins(self) -> bool:
        return self.margins_run and not self.margin_failures


@dataclasses.dataclass(frozen=True)
class Probe:
    name: str
    gain: float = 1.0  # the command's deviation from its neutral × this
    delay: int = 0  # extra samples of delay
    noise: float = 1.0  # the sensor noise the step tests saw at rest × this (in total)
    #: each state read to this many bits over twice its peak in the candidate's own run (0: exact)
    bits: int = 0
    #: (state index, factor): that state's measurement read × factor (a sensor's gain off)
    sensor: tuple[tuple[int, float], ...] = ()
    #: a margin probe: stricter than the harness's verdict (which varies no delay); its
    #: failure is reported and breaks ties, it does not fail the candidate
    margin: bool = False
    #: run on the profile's own reference program (its first `robustness.DURATION_CAP` s, as
    #: the harness runs it), judged against the candidate's own run there, instead of on the
    #: test trajectory
    on_reference: bool = False


def latency_of(layers) -> int:
    """The largest delay the step tests saw on a real-input layer (samples, uncapped)."""
    return max((ly.delay_seen for ly in layers if ly.driver.startswith("u")), default=0)


def every_gain_doubled(spec) -> tuple[tuple[tuple[int, float], ...], float]:
    """(sensor factors, command gain) that double every layer's gain at once, as the
    controller sees it: along the chain x2 → x3 → … each inner state read × ½ of the one it
    serves (the layer it serves then sees twice its gain per measured unit), the command ×
    2 / (the factor of the state it drives), and every other real-input state (a drive's
    i_d) read × 2 / that command gain. Measurements and the command only: no plant
    parameter."""
    ch = adv.chain(spec)
    f = {0: 1.0, 1: 1.0}
    for a, b in zip(ch, ch[1:]):
        if b >= 2:
            f[b] = f[a] / 2.0
    gain = 2.0 / f.get(ch[-1], 1.0)
    dr = adv.drivers(spec)
    for j in range(2, spec.n):
        if j not in f and dr[j][0] == "input":
            f[j] = 2.0 / gain
    return tuple((j, v) for j, v in sorted(f.items()) if j >= 2 and v != 1.0), gain


def doubled_probe(spec) -> Probe:
    """Every layer's gain ×2 at once (`every_gain_doubled`), on the profile's own reference."""
    sensor, gain = every_gain_doubled(spec)
    return Probe("every layer's gain ×2 on the reference", gain=gain, sensor=sensor, on_reference=True)


def probes(latency: int = 0, inner: tuple[int, ...] = (), doubled: Probe | None = None) -> list[Probe]:
    """Every probe: first those that decide (the harness's model-free variations: the
    device's gain; each chained inner state `inner` (indices) read × SENSOR_PROBE, which
    moves its layer's gain and that of the layer it serves against each other, as the
    harness's size and parameter variations do; the sensor noise; and one more sample of
    delay where the device has a latency of its own, `latency` ≥ LATENCY_SAMPLES, and there
    also `doubled`, every layer's gain ×2 at once on the profile's own reference), then the
    margin probes (one more sample of delay elsewhere)."""
    margin = latency < LATENCY_SAMPLES
    hi, lo = max(GAIN_PROBES), min(GAIN_PROBES)
    every = [
        Probe(f"gain ×{hi:g}", gain=hi),
        *(Probe(f"x{j + 1} read ×{SENSOR_PROBE:g}", sensor=((j, SENSOR_PROBE),)) for j in inner),
        Probe(f"sensor noise ×{NOISE_PROBE:g}, {QUANT_BITS}-bit", noise=NOISE_PROBE, bits=QUANT_BITS),
        Probe(f"gain ×{lo:g}", gain=lo),
        Probe(f"+{DELAY_PROBE} sample delay", delay=DELAY_PROBE, margin=margin),
        # two at once, as the harness's plants move several factors together
        Probe(f"gain ×{lo:g} and +{DELAY_PROBE} sample delay", gain=lo, delay=DELAY_PROBE, margin=margin),
    ]
    if doubled is not None and not margin:
        every.append(doubled)
    return [p for p in every if not p.margin] + [p for p in every if p.margin]


class _Search:
    def __init__(self, profile, device, advice, layers, max_runs: int):
        self.profile, self.device, self.advice, self.layers = profile, device, advice, layers
        self.max_runs = max_runs
        self.runs = 0
        self.trials: list[Trial] = []
        self.ref, self.description = test_trajectory(profile)
        self.cache: dict = {}
        self.latency = latency_of(layers)
        spec = profile.control
        inner = tuple(j for j in range(2, spec.n) if type(spec.states[j].desired) is int)  # Sat(u_{j−1})
        self.doubled = doubled_probe(spec)
        self.probes = probes(self.latency, inner, self.doubled)
        #: the profile's own reference program, as the harness runs it (its first
        #: robustness.DURATION_CAP s): the user's, not a plant parameter
        self.program = _Program(profile.reference, rb.duration_of(profile) - DWELL_S)
        #: closed-loop runs on that program (not counted in `max_runs`: at most two per
        #: candidate that passes every probe on the test trajectory)
        self.reference_runs = 0
        #: whether the step tests' gains may prune candidates (`out_of_order`): not once the
        #: advice built on them failed its own closed-loop check (their linear margins said
        #: it holds ×0.5…2 of every chained gain: the device is not what the fits describe)
        self.fits_hold = True

    def candidate(self, scales: dict):
        a = adv.with_scales(self.profile, self.advice, self.layers, scales)
        from grc_hil.config.profile import parse_profile

        raw = adv.advised_profile(self.profile, a)
        return a, parse_profile(raw, self.profile.source, self.profile.text)

    def evaluate(self, scales: dict, beat: float = math.inf) -> Trial | None:
        key = tuple(sorted(scales.items()))
        if key in self.cache:
            return self.cache[key]
        if self.runs >= self.max_runs:
            return None
        a, prof = self.candidate(scales)
        disorder = self.out_of_order(a)
        if disorder:
            t = Trial(scales, False, math.inf, math.nan, 0, 0, math.inf, [disorder], {})
            return self._keep(key, t)
        spec = prof.control
        s_err = abs(spec.states[spec.error_state].scale)
        f = spec.states[0].scale / self.profile.control.states[0].scale
        ref = _Scaled(self.ref, f)
        rms: dict = {}
        nominal = closed_loop(self.device, prof, ref)
        self.runs += 1
        v = rb.verdict(nominal, nominal)
        nom_rms = nominal.get("rms_error", math.inf) / s_err
        rms["nominal"] = nom_rms
        if not v["ok"]:
            t = Trial(
                scales,
                False,
                math.inf,
                nom_rms,
                1,
                0,
                v["score"],
                [f"nominal: {r}" for r in v["reasons"]],
                rms,
            )
            return self._keep(key, t)
        if nom_rms > beat:  # its score is at least nom_rms: it cannot win
            t = Trial(
                scales,
                False,
                math.nan,
                nom_rms,
                1,
                1,
                v["score"],
                ["not probed: its own run cannot beat the current one"],
                rms,
            )
            self.trials.append(t)
            return t
        worst, margin = nom_rms, v["score"]
        margin_failures: list[str] = []

        def failed(i: int, pv: dict, where: str) -> Trial:
            """The trial that failed probe i's verdict `pv` (after the nominal run)."""
            reasons = [f"{where}: {r}" for r in pv["reasons"]]
            return Trial(scales, False, math.inf, nom_rms, 2 + i, 1 + i, pv["score"], reasons, rms)

        decisive = [p for p in self.probes if not p.margin]
        on_ref = _Scaled(self.program, f)
        #: the candidate's own run on the profile's reference, once a probe needs it
        program: dict | None = None
        for i, pr in enumerate(self.probes):
            name = pr.name
            if pr.on_reference and program is None:
                program = closed_loop(self.device, prof, on_ref)
                self.reference_runs += 1
                pv = rb.verdict(program, program)
                rms["reference"] = program.get("rms_error", math.inf) / s_err
                if not pv["ok"]:
                    return self._keep(key, failed(i, pv, "on the reference"))
                worst = max(worst, rms["reference"])
            if self.runs >= self.max_runs and not pr.on_reference:
                if pr.margin:  # it passed every probe that decides: it passes, margins unknown
                    break
                t = Trial(scales, False, math.inf, nom_rms, 1 + i, 1 + i, math.inf, ["run budget spent"], rms)
                self.trials.append(t)
                return t
            noise = None
            if pr.noise != 1.0:  # added to what is there: total std × pr.noise
                extra = math.sqrt(max(pr.noise**2 - 1.0, 0.0))
                noise = [extra * ly.white_noise * abs(st.scale) for ly, st in zip(self.layers, spec.states)]
            quantum = None
            if pr.bits:  # as the harness: 2 × twice the peak over 2^bits levels
                own = program if pr.on_reference and program is not None else nominal
                quantum = [4.0 * pk / 2.0**pr.bits for pk in own["x_peak"]]
            m = closed_loop(
                self.device,
                prof,
                on_ref if pr.on_reference else ref,
                gain=pr.gain,
                extra_delay=pr.delay,
                noise=noise,
                sensor=dict(pr.sensor),
                quantum=quantum,
            )
            if pr.on_reference:
                self.reference_runs += 1
            else:
                self.runs += 1
            pv = rb.verdict(m, program if pr.on_reference and program is not None else nominal)
            rms[name] = m.get("rms_error", math.inf) / s_err
            if pr.margin:
                if not pv["ok"]:
                    margin_failures += [f"{name}: {r}" for r in pv["reasons"]]
                continue
            worst, margin = max(worst, rms[name]), max(margin, pv["score"])
            if not pv["ok"]:
                return self._keep(key, failed(i, pv, name))
        survived = 1 + len(decisive) + (program is not None)
        t = Trial(scales, True, worst, nom_rms, len(rms), survived, margin, [], rms)
        t.margin_failures = margin_failures
        t.margins_run = len(rms) == 1 + len(self.probes) + (program is not None)
        t.headroom = self.headroom(prof, on_ref, program, rms, s_err)
        return self._keep(key, t)

    def headroom(self, prof, on_ref, program, rms: dict, s_err: float) -> float:
        """The verdict score (robustness.verdict, against the candidate's own run on the
        profile's reference) with every virtual control's limits × HEADROOM: how much the
        candidate degrades, relative to its own run, when less of its demands' range is
        left for what the load and the device take (inf when its own run there fails)."""
        if program is None:
            program = closed_loop(self.device, prof, on_ref)
            self.reference_runs += 1
            rms["reference"] = program.get("rms_error", math.inf) / s_err
            if not rb.verdict(program, program)["ok"]:
                return math.inf
        spec = prof.control
        real = set(spec.real_inputs)
        laws = tuple(
            law
            if v in real
            else dataclasses.replace(law, u_min=law.u_min * HEADROOM, u_max=law.u_max * HEADROOM)
            for v, law in enumerate(spec.controls)
        )
        q = dataclasses.replace(prof, control=dataclasses.replace(spec, controls=laws))
        m = closed_loop(self.device, q, on_ref)
        self.reference_runs += 1
        rms[f"virtual limits ×{HEADROOM:g} on the reference"] = m.get("rms_error", math.inf) / s_err
        v = rb.verdict(m, program)
        return float(max(v["rms_ratio"] / rb.RMS_FACTOR, v["max_ratio"] / rb.MAX_FACTOR))

    def out_of_order(self, a) -> str:
        """Why a candidate's chained layers are out of order, or "": an inner layer slower
        than the one it serves (½k·α in the candidate's units, from the step tests) where
        both layers' fits are reliable (R² ≥ advise.FIT_R2_MIN): GRC drops the derivative
        of each virtual control, so an inner layer must be the faster one. Layers the fits
        do not explain (the PDA's) are left to the runs."""
        if not self.fits_hold:
            return ""
        ch = adv.chain(self.profile.control)
        for i in range(len(ch) - 1):
            outer, inner = self.layers[ch[i]], self.layers[ch[i + 1]]
            if not all(ly.j == 0 or ly.fit_r2 >= adv.FIT_R2_MIN for ly in (outer, inner)):
                continue
            if self.profile.control.states[ch[i + 1]].integral is not None:
                continue  # its integral layer carries it (½k·α is not its bandwidth): the runs decide
            g_out, g_in = a.bandwidths[ch[i]], a.bandwidths[ch[i + 1]]
            if g_in < g_out:
                return (
                    f"not run: x{ch[i + 1] + 1}'s layer ({g_in:.3g} 1/s) is slower than the "
                    f"x{ch[i] + 1} layer it serves ({g_out:.3g} 1/s)"
                )
        return ""

    def _keep(self, key, t: Trial) -> Trial:
        spec = self.profile.control
        sc = {j: t.scales[f"x{j + 1}"] for j in range(spec.n)}
        t.noise_gain = max(adv.carried_noise(spec, sc, [ly.noise for ly in self.layers]), default=0.0)
        t.own = sum(
            not st.auto and math.isclose(sc[j], st.scale, rel_tol=1e-9) for j, st in enumerate(spec.states)
        )
        self.cache[key] = t
        self.trials.append(t)
        return t


def _better(a: Trial, b: Trial) -> bool:
    """Whether a replaces b (module docstring, "Choice")."""
    if a.ok != b.ok:
        return a.ok
    if a.ok:
        if b.headroom <= 1.0 and not a.headroom <= b.headroom * IMPROVE:
            return False  # with less headroom it degrades more, relative to its own run (`_better`)
        if a.score * IMPROVE <= b.score:
            return True
        alike = all(y / TIE <= x <= y * TIE for x, y in ((a.score, b.score), (a.nominal_rms, b.nominal_rms)))
        if not alike:
            return False
        if a.holds_margins != b.holds_margins:
            return a.holds_margins
        if not math.isclose(a.noise_gain, b.noise_gain, rel_tol=0.01):
            return a.noise_gain < b.noise_gain
        return a.own > b.own  # alike: the profile's own units (its limits and tunings are in them)
    return (a.survived, -a.margin) > (b.survived, -b.margin)


def _step(profile, scales: dict, group: tuple[int, ...], up: bool) -> dict | None:
    spec = profile.control
    out = dict(scales)
    if group == (0, 1):
        s_prof = spec.states[0].scale
        if getattr(spec.states[0], "auto", False) or getattr(spec.states[1], "auto", False):
            s_prof = 1.0
        f = scales["x1"] / s_prof
        ladder = adv.LADDER_125
        i = min(range(len(ladder)), key=lambda i: abs(math.log(ladder[i] / f)))
        i += 1 if up else -1
        if not 0 <= i < len(ladder):
            return None
        s = adv._round_sig(s_prof * ladder[i], 6)
        out["x1"] = out["x2"] = s
    else:
        name = f"x{group[0] + 1}"
        st = spec.states[group[0]]
        if st.auto:  # no unit of the profile's to come back to
            out[name] = adv._round_sig(scales[name] * (2.0 if up else 0.5))
            return out
        # the next 1-2-5 multiple of the profile's own scale above or below, at least
        # MIN_STEP× away or the profile's own (its limits are in that unit: the search
        # can come back to it)
        f = scales[name] / st.scale

        def far(m: float) -> bool:
            r = m / f if up else f / m
            return r >= MIN_STEP or (m == 1.0 and r > 1.01)

        nxt = [m for m in adv.LADDER_125 if (m > f if up else m < f) and far(m)]
        if not nxt:
            return None
        out[name] = adv._round_sig(st.scale * (min(nxt) if up else max(nxt)), 6)
    return out


def refine(profile, device, advice, layers, max_runs: int = MAX_RUNS):
    """The advice verified in closed loop and refined (module docstring): a new Advice
    with `refinement` filled in; refused (rate_ok false) when no candidate passes."""
    if not advice.rate_ok:
        return advice
    if advice.rate_hz != profile.control.rate_hz:
        device.set_rate(advice.rate_hz)
        spec = dataclasses.replace(profile.control, rate_hz=advice.rate_hz)
        profile = dataclasses.replace(profile, control=spec)
    try:
        search = _Search(profile, device, advice, layers, max_runs)
    except ValueError as exc:
        return dataclasses.replace(advice, refinement={"skipped": str(exc)})
    spec = profile.control
    groups: list[tuple[int, ...]] = [] if profile.reference_section.get("kind") == "file" else [(0, 1)]
    groups += [(j,) for j in range(2, spec.n)]
    start = dict(advice.scales)
    cur = search.evaluate(start)
    assert cur is not None
    first = cur
    if not first.ok:
        search.fits_hold = False
        # the step tests' picture of the device, its latency too, is refuted: the delay
        # probes decide (module docstring, "Which probes decide")
        search.probes = [dataclasses.replace(pr, margin=False) for pr in search.probes]
        if search.doubled not in search.probes:
            search.probes.append(search.doubled)
        # the inner layers first, innermost outward: the outer layers' accuracy rests on
        # the inner ones being stable (module docstring, "Candidates")
        groups = groups[1:][::-1] + groups[:1] if groups[:1] == [(0, 1)] else groups[::-1]
    for _ in range(MAX_PASSES):
        moved = False
        for g in groups:
            for up in (True, False):
                went = False
                at = cur.scales
                # while the current candidate fails, a direction is walked on through
                # candidates that fail no closer to passing (each costs the runs up to its
                # first failure), up to FAIL_STEPS of them
                for _ in range(MAX_STEPS if cur.ok else FAIL_STEPS):
                    nxt = _step(profile, at, g, up)
                    if nxt is None:
                        break
                    t = search.evaluate(nxt, beat=cur.score * TIE if cur.ok else math.inf)
                    if t is None:
                        break
                    if _better(t, cur):
                        cur, went, moved = t, True, True
                    elif cur.ok or t.ok:
                        break
                    at = t.scales
                if went:
                    break
        if not moved or search.runs >= max_runs:
            break
    info = {
        "test_trajectory": search.description,
        "probes": [p.name for p in search.probes],
        "margin_probes": [p.name for p in search.probes if p.margin],
        "latency_samples": search.latency,
        "latency_threshold": LATENCY_SAMPLES,
        "criteria": "robustness.verdict against the candidate's own run",
        "improve": IMPROVE,
        "runs": search.runs,
        "max_runs": max_runs,
        "reference_runs": search.reference_runs,
        "reference_s": search.program.duration + DWELL_S,
        "open_loop": first.as_json(),
        "chosen": cur.as_json(),
        "trials": [t.as_json() for t in search.trials],
        "changed": cur.scales != start,
    }
    if not cur.ok:
        reason = (
            "no candidate passes the closed-loop probes on the test trajectory "
            f"({search.runs} runs; closest: {_fmt(cur.scales)}: {'; '.join(cur.reasons[:3])})"
        )
        return dataclasses.replace(advice, rate_ok=False, reason=reason, refinement=info)
    out = adv.with_scales(profile, advice, layers, cur.scales)
    return dataclasses.replace(out, refinement=info, warnings=out.warnings + margin_warnings(cur))


def margin_warnings(t: Trial) -> list[str]:
    """The chosen candidate's failed margin probes, as warnings: it passes every probe that
    decides (the harness's variations), not these."""
    if not t.margin_failures:
        return []
    names = list(dict.fromkeys(r.split(":", 1)[0] for r in t.margin_failures))
    return [
        f"closed-loop margin: these scales do not hold {' nor '.join(names)} "
        f"({'; '.join(t.margin_failures[:3])}); the robustness harness varies no delay, and "
        "they pass every probe that mirrors it: a device with more latency than this one "
        "needs another rate or coarser units"
    ]


def _fmt(scales: dict) -> str:
    return ", ".join(f"{k} {v:.3g}" for k, v in scales.items())
