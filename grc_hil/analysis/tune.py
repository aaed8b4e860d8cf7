"""Fair, stated tuning of the baseline controllers (PID, MFAC, BSMC).

GRC is never tuned here: it runs with the paper's gains. Each baseline gets the same
procedure, on a trajectory that is NOT the one `reproduce` reports:

* Trajectory: the profile's `controllers.tuning_reference` section (any reference kind)
  when present, else a built-in alternative derived from the reported reference:
  - position profiles: a via-point quintic to 60 % of the reported excursion in 60 % of
    its time, a hold, a return to 20 %, a hold;
  - velocity profiles: a different joystick-like program (a ramp to 50 % of the
    reported peak speed, a step to 90 %, a reversal ramp to −70 %, a step to −30 %, a
    ramp to 0) over 24 s.
* Cost (dimensionless, lower is better), on the nominal plant with sensor-noise seed S:

      J = RMS(e)/y_ref + W_RATE · RMS(du/dt / span) + W_SAT · max(0, sat − SAT_BUDGET)
      (W_RATE = 1e-4 s, W_SAT = 10, SAT_BUDGET = 0.10)

  y_ref is the excursion of the error state's reference (max |x_d − x_d(0)| or max |ẋ_d|);
  the second term is `command_rate_rms` of SimResult.metrics(), a small penalty on
  chattering; the third keeps a tuning off its command limits (sat = fraction of cycles
  with a command at a limit; the budget of 10 % leaves room under the 15 % that reported
  runs are held to, as the reported trajectory differs). A run whose error exceeds 5·y_ref (divergence), or that produces
  non-finite values, is stopped and costs 10 + log10(1 + its error ratio).
* Search, seeded (numpy default_rng(S)), in a unit cube mapped to log/linear ranges set
  by the profile's own scales (reference excursion, command span, limits), never by plant
  parameters:
  1. the starting tuning (the profile's, else the controller defaults);
  2. ⌊budget/2⌋ uniform random points;
  3. coordinate refinement from the best point: each coordinate ±step in turn, step
     halved after a sweep without improvement (start 0.2, stop below 0.01), until the
     budget is spent.
  Every evaluation is deterministic, so `grc-hil tune` with the same seed and budget
  reproduces the result exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from grc_hil.errors import ConfigError
from grc_hil.inputs.trajectory import VelocityProgram, build_reference

W_RATE = 1e-4
W_SAT = 10.0
SAT_BUDGET = 0.10
DIVERGE_RATIO = 5.0
TUNABLE = ("pid", "mfac", "bsmc")


@dataclass
class Dim:
    key: str
    lo: float
    hi: float
    log: bool = True
    choices: tuple | None = None  # categorical: the unit interval split evenly

    def decode(self, z: float):
        z = min(max(z, 0.0), 1.0)
        if self.choices is not None:
            return self.choices[min(int(z * len(self.choices)), len(self.choices) - 1)]
        if self.log:
            return 10.0 ** (math.log10(self.lo) + z * (math.log10(self.hi) - math.log10(self.lo)))
        return self.lo + z * (self.hi - self.lo)

    def encode(self, value) -> float:
        if self.choices is not None:
            i = self.choices.index(value) if value in self.choices else 0
            return (i + 0.5) / len(self.choices)
        if isinstance(value, list):
            value = value[0]
        if self.log:
            if not value > 0:
                return 0.0
            z = (math.log10(value) - math.log10(self.lo)) / (math.log10(self.hi) - math.log10(self.lo))
        else:
            z = (value - self.lo) / (self.hi - self.lo)
        return min(max(z, 0.0), 1.0)


@dataclass
class Space:
    dims: list[Dim]
    fixed: dict = field(default_factory=dict)
    #: keys whose value is stored relative to another (e.g. MFAC λ relative to φ̂(1)²)
    derived: dict = field(default_factory=dict)

    def decode(self, zvec) -> dict:
        t = dict(self.fixed)
        for d, z in zip(self.dims, zvec):
            t[d.key] = d.decode(z)
        for _key, fn in self.derived.items():
            fn(t)
        return {k: _clean(v) for k, v in t.items()}


def _clean(v):
    if isinstance(v, float):
        return float(f"{v:.4g}")
    if isinstance(v, list):
        return [_clean(x) for x in v]
    return v


# --- the trajectory and its scales ----------------------------------------------------------


def _sample(ref, duration, n=4000):
    ts = np.linspace(0.0, duration, n)
    return np.array([ref.sample(t) for t in ts])


def reference_excursion(ref, error_state: int, duration: float) -> float:
    s = _sample(ref, duration)
    if error_state == 0:
        return float(np.max(np.abs(s[:, 0] - s[0, 0])))
    return float(np.max(np.abs(s[:, 1])))


def tuning_reference(profile):
    """(reference, description): the trajectory the search runs on."""
    section = profile.tuning.get("tuning_reference")
    if section:
        return (
            build_reference(dict(section), profile.source, "controllers.tuning_reference"),
            "the profile's controllers.tuning_reference",
        )
    ref = profile.reference
    T = max(getattr(ref, "duration", 0.0), 1.0)
    j = profile.control.error_state
    if j == 1:
        vmax = reference_excursion(ref, 1, T) or 1.0
        pts = [
            [0.0, 0.0],
            [1.0, 0.0],
            [4.0, 0.5 * vmax],
            [8.0, 0.5 * vmax],
            [8.0, 0.9 * vmax],
            [12.0, 0.9 * vmax],
            [14.0, -0.7 * vmax],
            [18.0, -0.7 * vmax],
            [18.0, -0.3 * vmax],
            [21.0, -0.3 * vmax],
            [23.0, 0.0],
            [24.0, 0.0],
        ]
        x0 = ref.sample(0.0)[0]
        return VelocityProgram(pts, x0=x0), "built-in velocity program (24 s, see grc_hil/tune.py)"
    s = _sample(ref, T)
    q0 = float(s[0, 0])
    i = int(np.argmax(np.abs(s[:, 0] - q0)))
    H = float(s[i, 0] - q0) or 1.0
    t1, t2, t3, t4 = 0.6 * T, 0.9 * T, 1.4 * T, 1.7 * T
    section = {
        "kind": "via_points",
        "points": [
            {"t": 0.0, "q": q0},
            {"t": t1, "q": q0 + 0.6 * H, "v": 0.0},
            {"t": t2, "q": q0 + 0.6 * H, "v": 0.0},
            {"t": t3, "q": q0 + 0.2 * H, "v": 0.0},
            {"t": t4, "q": q0 + 0.2 * H},
        ],
    }
    return (
        build_reference(section, profile.source, "tuning_reference"),
        "built-in via-point quintic (60 % out, hold, back to 20 %, hold; see grc_hil/tune.py)",
    )


# --- search spaces ------------------------------------------------------------------------


def _scales(spec, y_ref):
    st_main = next(v for v in spec.real_inputs if not isinstance(spec.states[v].desired, float))
    c = spec.controls[st_main]
    span = c.u_max - c.u_min
    return st_main, span, max(y_ref, 1e-12)


def _aux_dims(spec):
    aux = [v for v in spec.real_inputs if isinstance(spec.states[v].desired, float)]
    if not aux:
        return []
    v = aux[0]
    span = spec.controls[v].u_max - spec.controls[v].u_min
    # the state's scale: the limit of the virtual control of the chained state beside it
    i_scale = max(abs(spec.controls[1].u_min), abs(spec.controls[1].u_max), 1e-12)
    g = span / i_scale
    return [Dim("aux_k", g * 1e-2, g * 1e2), Dim("aux_ti", 1e-4, 1e-1)]


def space_for(controller: str, spec, y_ref: float) -> Space:
    m, span, y = _scales(spec, y_ref)
    g0 = span / y  # full command span per reference excursion
    if controller == "pid":
        return Space(
            [
                Dim("k", g0 * 1e-2, g0 * 1e3),
                Dim("ti", 1e-3, 30.0),
                Dim("td", 1e-5, 0.3),
                Dim("b", 0.0, 1.0, log=False),
            ]
            + _aux_dims(spec),
            fixed={"n": 10.0},
        )
    if controller == "mfac":

        def rel(t):
            # λ and μ are searched relative to φ̂(1)² and span² (scale-free ranges)
            t["lam"] = t.pop("lam_rel") * t["phi0"] ** 2
            t["mu"] = t.pop("mu_rel") * span**2

        return Space(
            [
                Dim("phi0", 1e-7 / g0, 1e1 / g0),
                Dim("lam_rel", 1e-3, 1e3),
                Dim("mu_rel", 1e-8, 1.0),
                Dim("eta", 0.01, 2.0),
                Dim("rho", 0.01, 1.0),
                Dim("decimation", 0, 1, choices=(1, 2, 5, 10, 20, 50)),
            ]
            + _aux_dims(spec),
            derived={"rel": rel},
        )
    if controller == "bsmc":
        a = spec.error_state
        L = m - a + 1
        dims = [Dim("c", 0.1, 300.0), Dim("c_ratio", 1.0, 10.0)]
        # nominal gains: state i's rate per unit of x_{i+1}, scaled by the limits
        scale = [y]
        for i in range(a, m):
            lim = spec.controls[i]
            scale.append(max(abs(lim.u_min), abs(lim.u_max), 1e-12))
        if a == 0:
            scale[1] = max(scale[1], y)  # x2 also carries ẋ_d
        for lvl in range(L):
            nom = scale[lvl] / (scale[lvl + 1] if lvl + 1 < L else span)
            dims.append(Dim(f"g{lvl}", nom * 1e-3, nom * 1e3))
        last = scale[L - 1]

        def gains(t):
            t["g"] = [t.pop(f"g{lvl}") for lvl in range(L)]
            t["phi"] = t.pop("phi_rel") * last
            t["eta"] = t.pop("eta_rel") * last

        dims += [
            Dim("phi_rel", 1e-4, 1.0),
            Dim("eta_rel", 1e-3, 1e3),
            Dim("tau_f", 1e-4, 0.1),
            Dim("tde", 0, 1, choices=(False, True)),
        ]
        return Space(dims + _aux_dims(spec), derived={"gains": gains})
    raise ValueError(f"no tuning search for controller {controller!r}; tunable: {list(TUNABLE)}")


def _params(controller, spec):
    import importlib

    from grc_hil.control.baseline import params_for

    return params_for(spec, importlib.import_module(f"grc_hil.control.{controller}").PARAMS)


def _last_scale(spec, y):
    m, _, _ = _scales(spec, y)
    if m - 1 < spec.error_state:
        return y
    lim = spec.controls[m - 1]
    return max(abs(lim.u_min), abs(lim.u_max), 1e-12)


def encode_start(space: Space, tuning: dict, spec, y_ref, controller) -> list[float] | None:
    """The unit-cube point of a given tuning (controller defaults filling the missing
    keys), where it can be expressed (else None: the search starts from the centre)."""
    try:
        z = []
        t = {k: p.default for k, p in _params(controller, spec).items()}
        t.update(tuning)
        _m, span, y = _scales(spec, y_ref)
        last = _last_scale(spec, y)
        if "phi" in t:
            t["phi_rel"] = t["phi"] / last
        if "eta" in t:
            t["eta_rel"] = t["eta"] / last
        if "lam" in t and "phi0" in t:
            t["lam_rel"] = t["lam"] / t["phi0"] ** 2
        if "mu" in t:
            t["mu_rel"] = t["mu"] / span**2
        if "g" in t:
            g = t["g"] if isinstance(t["g"], list) else [t["g"]]
            for lvl in range(len([d for d in space.dims if d.key.startswith("g")])):
                t[f"g{lvl}"] = g[min(lvl, len(g) - 1)]
        for d in space.dims:
            if d.key not in t:
                return None
            z.append(d.encode(t[d.key]))
        return z
    except (TypeError, ValueError, ZeroDivisionError):
        return None


# --- cost ----------------------------------------------------------------------------------


class _Diverged(Exception):
    def __init__(self, ratio):
        self.ratio = ratio


def evaluate(profile, controller, tuning, reference, duration, seed, y_ref) -> tuple[float, dict]:
    """(cost, metrics) of one candidate on the tuning trajectory (see the module doc)."""
    from grc_hil.analysis.sim import run

    limit = DIVERGE_RATIO * y_ref
    j = profile.control.error_state

    def guard(k, t, x, r, u, cmd, diag):
        e = x[j] - r[j]
        if not math.isfinite(e) or abs(e) > limit:
            raise _Diverged(abs(e) / y_ref if math.isfinite(e) else 1e12)

    try:
        res = run(
            profile,
            controller,
            duration=duration,
            seed=seed,
            reference=reference,
            tuning=tuning,
            sinks=(guard,),
        )
    except _Diverged as d:
        return 10.0 + math.log10(1.0 + d.ratio), {"diverged": True}
    except ConfigError:
        raise
    except (ArithmeticError, ValueError) as exc:
        return 1e3, {"failed": str(exc)}
    m = res.metrics()
    if not all(math.isfinite(m[k]) for k in ("rms_error", "command_rate_rms")):
        return 1e3, {"failed": "non-finite metrics"}
    sat = max(0.0, m["saturated_fraction"] - SAT_BUDGET)
    return m["rms_error"] / y_ref + W_RATE * m["command_rate_rms"] + W_SAT * sat, m


@dataclass
class TuneResult:
    controller: str
    profile: str
    tuning: dict
    cost: float
    start_cost: float
    evaluations: int
    seed: int
    budget: int
    reference: str
    duration: float
    y_ref: float
    metrics: dict
    history: list


def search(profile, controller: str, budget: int = 60, seed: int = 0, log=None) -> TuneResult:
    """The documented search (module docstring). `log(i, cost, tuning)` sees each step."""
    if controller not in TUNABLE:
        raise ValueError(
            f"no tuning search for {controller!r} (GRC keeps the paper's gains); tunable: {list(TUNABLE)}"
        )
    if budget < 1:
        raise ValueError("budget must be ≥ 1")
    spec = profile.control
    ref, ref_desc = tuning_reference(profile)
    duration = max(getattr(ref, "duration", 0.0), 1.0) + 1.0
    y_ref = reference_excursion(ref, spec.error_state, duration) or 1.0
    space = space_for(controller, spec, y_ref)
    rng = np.random.default_rng(seed)
    start = dict(profile.tuning.get(controller, {}))
    history = []
    cache = {}

    def cost_of(tuning):
        key = repr(sorted(tuning.items()))
        if key not in cache:
            c, m = evaluate(profile, controller, tuning, ref, duration, seed, y_ref)
            cache[key] = (c, m)
            history.append({"cost": c, "tuning": tuning})
            if log:
                log(len(history), c, tuning)
        return cache[key]

    # 1. the starting tuning, as given (profile's or the controller defaults)
    start_cost, start_m = cost_of(start)
    best_t, best_c, best_m = start, start_cost, start_m
    z0 = encode_start(space, start, spec, y_ref, controller)
    best_z = z0 if z0 is not None else [0.5] * len(space.dims)
    # 2. random points
    n_rand = budget // 2
    for _ in range(n_rand):
        if len(history) >= budget:
            break
        z = list(rng.uniform(0.0, 1.0, len(space.dims)))
        t = space.decode(z)
        c, m = cost_of(t)
        if c < best_c:
            best_t, best_c, best_m, best_z = t, c, m, z
    # 3. coordinate refinement
    step = 0.2
    while len(history) < budget and step >= 0.01:
        improved = False
        for i in range(len(space.dims)):
            for sgn in (1.0, -1.0):
                if len(history) >= budget:
                    break
                z = list(best_z)
                z[i] = min(max(z[i] + sgn * step, 0.0), 1.0)
                if z[i] == best_z[i]:
                    continue
                before = len(history)
                t = space.decode(z)
                c, m = cost_of(t)
                if len(history) == before and c >= best_c:
                    continue  # a cached point: no budget spent
                if c < best_c:
                    best_t, best_c, best_m, best_z = t, c, m, z
                    improved = True
                    break
        if not improved:
            step /= 2.0
    if best_t is start:  # nothing beat the start: state its values explicitly
        best_t = {k: _clean(p.default) for k, p in _params(controller, spec).items() if k not in start}
        best_t.update(start)
    return TuneResult(
        controller,
        profile.name,
        best_t,
        best_c,
        start_cost,
        len(history),
        seed,
        budget,
        ref_desc,
        duration,
        y_ref,
        best_m,
        history,
    )


def result_yaml(res: TuneResult, command: str) -> str:
    """The tuned block as YAML to paste under the profile's `controllers:` section."""
    import yaml

    head = (
        f"# {command}\n"
        f"# search: seed {res.seed}, {res.evaluations} evaluations of budget {res.budget}, on "
        f"{res.reference} ({res.duration:g} s)\n"
        f"# cost J = RMS(e)/y_ref + {W_RATE:g}·RMS(command rate/span) + {W_SAT:g}·max(0, sat − {SAT_BUDGET:g}): "
        f"{res.cost:.4g} (start {res.start_cost:.4g}); y_ref = {res.y_ref:.4g}\n"
    )
    body = yaml.safe_dump(
        {"controllers": {res.controller: res.tuning}}, sort_keys=False, default_flow_style=None
    )
    return head + body
