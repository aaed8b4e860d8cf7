"""The robustness harness: does a controller, with the profile's own settings, track on
plants nobody tuned for?

For one profile and one controller:

* **Plant set.** `n` seeded plants (default 32): every uncertain parameter of the model
  (`UNCERTAIN`; `SPOOL_LOOP` for a valve closing its own spool loop) × U(1 − 0.3, 1 + 0.3), the load × U(0.3, 1.5), drawn independently.
* **Adversarial search.** From the worst plant of the set, one coordinate pass over the
  perturbation vector: each factor is tried at both bounds (0.7 / 1.3, the load 0.3 / 1.5)
  and kept where the verdict's score gets worse.
* **Variations.** Actuator size (2× inertia; 2× bore or displacement; both), sensor noise ×3
  with 16-bit quantisation (over twice each state's nominal peak), and half the loop rate
  where the layers allow it (the linearised sampled loop with the profile's scales and the
  gains `grc-hil advise` measures is stable there).
* **Verdict** (`verdict`), against the same controller's nominal run: finite; RMS error
  ≤ 3× nominal; max error ≤ 5× nominal; no real command at a limit more than 25 % of cycles;
  no layer limit-cycling: no control, virtual or real, switches between its two limits more
  than `SWITCHES` times, and no virtual control sits at a limit more than 25 % of cycles
  (virtual controls are GRC's; the baselines have real commands only).

Only the emulator side reads the plant section (to perturb it); the controller gets the
profile's ControlSpec as always. Runs go through `grc_hil.analysis.sim.run`.
"""

from __future__ import annotations

import dataclasses
import math
from concurrent.futures import ProcessPoolExecutor
from types import MappingProxyType

import numpy as np

from grc_hil.errors import ConfigError

#: uncertain physical parameters per model (structural values, limits and smoothing excluded)
UNCERTAIN = {
    "pmsm": ("R_s", "L_d", "L_q", "psi", "J_m", "b_m", "J_load", "b_load", "F_c"),
    "universal_motor": (
        "R_a",
        "R_f",
        "L_a",
        "L_f",
        "k_phi",
        "phi_sat",
        "J_m",
        "b_m",
        "tau_fs",
        "J_load",
        "b_load",
    ),
    "hydraulic_cylinder": ("A", "beta_e", "q_rated", "C_t", "m", "b", "F_c"),
    "hydraulic_motor": (
        "D",
        "V",
        "beta_e",
        "C_d",
        "K_v",
        "tau_v",
        "C_t",
        "J",
        "b",
        "tau_c",
        "vehicle_mass",
        "rolling_coeff",
    ),
    "pneumatic_cylinder": ("bore", "V_d1", "V_d2", "C_d", "area_max", "m", "b", "F_c"),
    "pneumatic_cylinder_valve": ("bore", "V_d1", "V_d2", "C_d", "area_max", "m", "b", "F_c", "valve_tau"),
    "pneumatic_linear": ("a2", "a3", "b"),
}
#: a valve whose electronics close the spool loop (`spool_loop: true`) has no eq. 11 lag:
#: the spread is the closed loop's bandwidth instead, and the set-point → spool gain K_v is
#: the electronics' calibration, held by their loop
SPOOL_LOOP = {"valve_tau": "spool_bandwidth_hz", "tau_v": "spool_bandwidth_hz", "K_v": None}
#: actuator size: (inertia parameters, bore/displacement parameters) per model
SIZE = {
    "pmsm": (("J_load",), ()),
    "universal_motor": (("J_load",), ()),
    "hydraulic_cylinder": (("m",), ("A", "V0")),
    "hydraulic_motor": (("J", "vehicle_mass"), ("D",)),
    "pneumatic_cylinder": (("m",), ("bore",)),
    "pneumatic_cylinder_valve": (("m",), ("bore",)),
    "pneumatic_linear": ((), ()),
}
PARAM_RANGE = 0.3
LOAD_RANGE = (0.3, 1.5)
N_PLANTS = 32
RMS_FACTOR, MAX_FACTOR, SAT_LIMIT = 3.0, 5.0, 0.25
SWITCHES = 10
#: the wheel's 65 s program is cut to its first 20 s (the first grade, two speed steps)
DURATION_CAP = 20.0


def plant_model(profile) -> str:
    from grc_hil.emulation.plants import resolve

    return resolve(dict(profile.plant), profile.source).get("model", "")


def uncertain(profile) -> tuple[str, ...]:
    """The uncertain parameters of the profile's plant (UNCERTAIN, with SPOOL_LOOP applied
    when the valve closes its own spool loop)."""
    from grc_hil.emulation.plants import resolve

    sec = resolve(dict(profile.plant), profile.source)
    names = UNCERTAIN.get(sec.get("model", ""), ())
    if (sec.get("params") or {}).get("spool_loop") is True:
        names = tuple(m for m in (SPOOL_LOOP.get(n, n) for n in names) if m)
    return names


def plant_set(profile, n: int = N_PLANTS, seed: int = 0) -> list[dict]:
    """n perturbation vectors (parameter → factor, and `load`), seeded."""
    names = uncertain(profile)
    rng = np.random.default_rng([seed, 0x30])
    out = []
    for _ in range(n):
        s = {p: float(rng.uniform(1 - PARAM_RANGE, 1 + PARAM_RANGE)) for p in names}
        s["load"] = float(rng.uniform(*LOAD_RANGE))
        out.append(_tied(s))
    return out


#: parameters that follow another one (the chamber volume grows with the area)
TIED = {"V0": "A"}


def _tied(scale: dict) -> dict:
    for dep, src in TIED.items():
        if src in scale:
            scale[dep] = scale[src]
    return scale


def duration_of(profile) -> float:
    full = float(getattr(profile.reference, "duration", 0.0)) + 1.0
    return min(full, DURATION_CAP)


# --- one run and its verdict ---------------------------------------------------------------


class _Controls:
    """Sink recording every control signal before and after Sat (GRC's diagnostics)."""

    def __init__(self):
        self.u: list = []
        self.u_sat: list = []
        #: GRC's integral layers (`ui4`): [(u, Sat(u))] per cycle, and their limits
        self.integral: dict[str, list] = {}
        self.integral_limits: dict[str, tuple[float, float]] = {}

    def __call__(self, k, t, x, r, u, cmd, diag):
        if diag and "u" in diag and "u_sat" in diag:
            self.u.append(diag["u"])
            self.u_sat.append(diag["u_sat"])
            for key, d in diag.get("integral", {}).items():
                self.integral.setdefault(key, []).append((d["u"], d["u_sat"]))
                self.integral_limits[key] = (d["u_min"], d["u_max"])


def switches(at_lo: np.ndarray, at_hi: np.ndarray) -> int:
    """How often a signal goes from one limit to the opposite one."""
    side = np.where(at_hi, 1, np.where(at_lo, -1, 0))
    nz = side[side != 0]
    return int(np.sum(nz[1:] != nz[:-1])) if len(nz) > 1 else 0


def _at_limits(raw: np.ndarray, sat: np.ndarray, lo: float, hi: float) -> tuple[float, int]:
    a_lo = (raw <= lo) & (sat == lo)
    a_hi = (raw >= hi) & (sat == hi)
    return float(np.mean(a_lo | a_hi)), switches(a_lo, a_hi)


def virtual_use(spec, u: np.ndarray | None, us: np.ndarray | None, integral: dict) -> tuple[dict, dict]:
    """Per virtual control (u_v before and after Sat, one row per cycle) and per integral
    layer (`integral`: name → ((u_min, u_max), rows of (u_I, Sat(u_I)))): the fraction of
    cycles at a limit and the limit-to-limit switches."""
    sat: dict[str, float] = {}
    sw: dict[str, int] = {}
    if u is not None and us is not None:
        for v, c in enumerate(spec.controls):
            if v not in spec.real_inputs:
                sat[f"u{v}"], sw[f"u{v}"] = _at_limits(u[:, v], us[:, v], c.u_min, c.u_max)
    for key, ((lo_i, hi_i), ui) in integral.items():
        sat[key], sw[key] = _at_limits(ui[:, 0], ui[:, 1], lo_i, hi_i)
    return sat, sw


def run_metrics(profile, controller, tuning, scale=None, duration=None, seed=0, keep_x=False) -> dict:
    from grc_hil.analysis import sim

    rec = _Controls()
    try:
        res = sim.run(
            profile,
            controller,
            duration=duration or duration_of(profile),
            seed=seed,
            bus="inproc",
            plant_scale=scale,
            tuning=tuning,
            sinks=[rec],
        )
    except (FloatingPointError, OverflowError, ValueError) as exc:
        return {"finite": False, "error": str(exc)}
    except ConfigError as exc:  # a perturbed plant the emulator cannot run: a failed case, named
        return {"finite": False, "error": f"the emulator refused this plant: {exc}"}
    m = res.metrics()
    faults = [f.get("text", str(f)) if isinstance(f, dict) else str(f) for f in getattr(res, "faults", ())]
    finite = bool(np.isfinite(res.x).all() and np.isfinite(m["rms_error"])) and not faults
    lo = np.array([c[0] for c in res.command_limits])
    hi = np.array([c[1] for c in res.command_limits])
    at_lo, at_hi = res.u_raw <= lo, res.u_raw >= hi
    real_sat = [float(np.mean(at_lo[:, i] | at_hi[:, i])) for i in range(len(lo))]
    real_sw = [switches(at_lo[:, i], at_hi[:, i]) for i in range(len(lo))]
    virt_sat, virt_sw = virtual_use(
        profile.control,
        np.array(rec.u, dtype=float) if rec.u else None,
        np.array(rec.u_sat, dtype=float) if rec.u else None,
        # an integral layer's u_I is a virtual control too
        {k: (rec.integral_limits[k], np.array(rows, dtype=float)) for k, rows in rec.integral.items()},
    )
    out = {
        "finite": finite,
        "faults": faults,
        "rms_error": m["rms_error"] if finite else math.inf,
        "max_error": m["max_error"] if finite else math.inf,
        "real_saturated": dict(zip(res.command_names, real_sat)),
        "real_switches": dict(zip(res.command_names, real_sw)),
        "virtual_saturated": virt_sat,
        "virtual_switches": virt_sw,
    }
    if keep_x:
        out["_x"] = res.x
    return out


def verdict(m: dict, nominal: dict) -> dict:
    """Pass/fail with the reasons and a score (> 1 fails) for the adversarial search."""
    reasons = []
    if not m.get("finite", False):
        why = (
            ["not finite"]
            + [f"fault: {f}" for f in m.get("faults", [])]
            + ([m["error"]] if "error" in m else [])
        )
        return {"ok": False, "score": math.inf, "reasons": why, "rms_ratio": math.inf, "max_ratio": math.inf}
    rr = m["rms_error"] / nominal["rms_error"] if nominal["rms_error"] > 0 else math.inf
    mr = m["max_error"] / nominal["max_error"] if nominal["max_error"] > 0 else math.inf
    score = max(rr / RMS_FACTOR, mr / MAX_FACTOR)
    if rr > RMS_FACTOR:
        reasons.append(f"RMS {rr:.3g}× nominal")
    if mr > MAX_FACTOR:
        reasons.append(f"max {mr:.3g}× nominal")
    for name, f in m["real_saturated"].items():
        score = max(score, f / SAT_LIMIT)
        if f > SAT_LIMIT:
            reasons.append(f"{name} at a limit {100 * f:.0f} % of cycles")
    for name, f in m["virtual_saturated"].items():
        score = max(score, f / SAT_LIMIT)
        if f > SAT_LIMIT:
            reasons.append(f"virtual {name} at a limit {100 * f:.0f} % of cycles")
    for kind, sw in (("", m["real_switches"]), ("virtual ", m["virtual_switches"])):
        for name, n in sw.items():
            score = max(score, n / SWITCHES)
            if n > SWITCHES:
                reasons.append(f"{kind}{name} limit-cycles ({n} limit-to-limit switches)")
    return {"ok": not reasons, "score": float(score), "reasons": reasons, "rms_ratio": rr, "max_ratio": mr}


# --- variations ------------------------------------------------------------------------------


def _with_plant(profile, section: dict):
    return dataclasses.replace(profile, plant=MappingProxyType(section))


def noisy_profile(profile, nominal_x: np.ndarray):
    """Sensor noise ×3 and 16-bit quantisation over twice each state's nominal peak."""
    from grc_hil.emulation.plants import resolve

    sec = resolve(dict(profile.plant), profile.source)
    sensors = {k: dict(v) for k, v in (sec.get("sensors") or {}).items()}
    spec = profile.control
    for j, st in enumerate(spec.states):
        peak = float(np.max(np.abs(nominal_x[:, j]))) / abs(st.scale) if len(nominal_x) else 0.0
        fs = 2.0 * peak if peak > 0 else 1.0
        q16 = 2.0 * fs / 65536.0
        for name in st.signal.sources:
            if name == "theta_e":
                continue  # the electrical angle keeps its 12-bit encoder
            s = sensors.setdefault(name, {})
            s["noise_std"] = 3.0 * float(s.get("noise_std", 0.0))
            s["quantum"] = max(float(s.get("quantum", 0.0)), q16)
    sec["sensors"] = sensors
    sec.pop("preset", None)
    return _with_plant(profile, sec)


def half_rate_allowed(profile) -> tuple[bool, str]:
    """Whether the profile's own scales give a stable sampled loop at half its rate, with
    the gains the advisor's step tests measure (model-free)."""
    from grc_hil.analysis import advise as adv
    from grc_hil.emulation.probe import EmulatedDevice

    spec = profile.control
    layers = adv.identify(profile, adv.measure(profile, EmulatedDevice(profile)))
    half = dataclasses.replace(spec, rate_hz=spec.rate_hz / 2)
    sc = [s.scale for s in spec.states]
    r = adv.closed_loop_radius(half, [ly.alpha for ly in layers], [ly.lam for ly in layers], 0, sc)
    if r < 1.0:
        return True, f"linearised loop radius {r:.4f} at {half.rate_hz:g} Hz"
    return False, f"the layers do not allow {half.rate_hz:g} Hz with these scales (radius {r:.3f})"


def variations(profile, nominal_x) -> list[tuple[str, object, dict | None, str]]:
    """(name, profile, plant scale, note) of each variation that applies."""
    model = plant_model(profile)
    inertia, bore = SIZE.get(model, ((), ()))
    out: list = []
    if inertia:
        out.append(("inertia ×2", profile, {p: 2.0 for p in inertia}, ", ".join(inertia)))
    if bore:
        out.append(("bore/displacement ×2", profile, {p: 2.0 for p in bore}, ", ".join(bore)))
    if inertia and bore:
        out.append(("larger actuator (both ×2)", profile, {p: 2.0 for p in inertia + bore}, ""))
    out.append(("noise ×3, 16-bit", noisy_profile(profile, nominal_x), None, ""))
    ok, why = half_rate_allowed(profile)
    if ok:
        spec = profile.control
        half = dataclasses.replace(profile, control=dataclasses.replace(spec, rate_hz=spec.rate_hz / 2))
        out.append((f"half rate ({spec.rate_hz / 2:g} Hz)", half, None, why))
    else:
        out.append((f"half rate ({profile.control.rate_hz / 2:g} Hz)", None, None, why))
    return out


# --- the harness -----------------------------------------------------------------------------


def _task(args):
    from grc_hil.config.profile import load_profile

    path, controller, tuning, scale, seed = args
    return run_metrics(load_profile(path), controller, tuning, scale, seed=seed)


def _map(tasks, jobs):
    if jobs <= 1 or len(tasks) <= 1:
        return [_task(t) for t in tasks]
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        return list(ex.map(_task, tasks))


def harness(
    profile,
    controller: str = "grc",
    tuning: dict | None = None,
    n: int = N_PLANTS,
    seed: int = 0,
    search: bool = True,
    with_variations: bool = True,
    jobs: int = 1,
) -> dict:
    """Every run of the harness for one profile and controller, with verdicts."""
    if tuning is None:
        tuning = {} if controller == "grc" else dict(profile.tuning.get(controller, {}))
    nominal = run_metrics(profile, controller, tuning, seed=seed, keep_x=True)
    nominal_x = nominal.pop("_x")
    scales = plant_set(profile, n, seed)
    outs = _map([(profile.source, controller, tuning, s, seed + 1 + i) for i, s in enumerate(scales)], jobs)
    runs = []
    for i, (s, m) in enumerate(zip(scales, outs)):
        runs.append({"plant": i, "scale": s, **m, "verdict": verdict(m, nominal)})
    worst = max(runs, key=lambda r: r["verdict"]["score"])
    nominal_v = verdict(nominal, nominal)
    result = {
        "profile": profile.name,
        "controller": controller,
        "nominal": {**nominal, "verdict": nominal_v},
        "plants": runs,
        "passed": sum(r["verdict"]["ok"] for r in runs),
        "n": len(runs),
        "worst": worst,
    }
    if search:
        result["adversarial"] = coordinate_search(
            profile, controller, tuning, dict(worst["scale"]), nominal, seed
        )
    if with_variations:
        vs: list[dict] = []
        for name, prof, sc, note in variations(profile, nominal_x):
            if prof is None:
                vs.append({"name": name, "skipped": note})
                continue
            m = run_metrics(prof, controller, tuning, sc, seed=seed)
            vs.append({"name": name, "note": note, **m, "verdict": verdict(m, nominal)})
        result["variations"] = vs
    cases = [nominal_v] + [r["verdict"] for r in runs]
    if search:
        cases.append(result["adversarial"]["verdict"])
    cases += [v["verdict"] for v in result.get("variations", []) if "verdict" in v]
    result["ok"] = all(c["ok"] for c in cases)
    return result


def coordinate_search(profile, controller, tuning, start: dict, nominal: dict, seed: int = 0) -> dict:
    """One pass over the factors, each tried at both bounds, keeping what scores worse."""
    cur = dict(start)
    best_m = run_metrics(profile, controller, tuning, cur, seed=seed)
    best_v = verdict(best_m, nominal)
    evals = 1
    for name in [k for k in cur if k not in TIED]:
        bounds = LOAD_RANGE if name == "load" else (1 - PARAM_RANGE, 1 + PARAM_RANGE)
        for b in bounds:
            trial = dict(cur)
            trial[name] = b
            trial = _tied(trial)
            m = run_metrics(profile, controller, tuning, trial, seed=seed)
            v = verdict(m, nominal)
            evals += 1
            if v["score"] > best_v["score"]:
                cur, best_m, best_v = trial, m, v
    return {"scale": cur, **best_m, "verdict": best_v, "evaluations": evals}


def summary_row(res: dict) -> dict:
    """The worst case over plants, the adversarial plant and the variations."""
    cases = [("nominal", res["nominal"]["verdict"], res["nominal"])]
    cases += [("plant set", r["verdict"], r) for r in res["plants"]]
    if "adversarial" in res:
        cases.append(("adversarial", res["adversarial"]["verdict"], res["adversarial"]))
    for v in res.get("variations", []):
        if "verdict" in v:
            cases.append((v["name"], v["verdict"], v))
    where, v, m = max(cases, key=lambda c: c[1]["score"])
    sat = max(list(m.get("real_saturated", {}).values()) or [0.0])
    return {
        "profile": res["profile"],
        "controller": res["controller"],
        "passed": f"{res['passed']}/{res['n']}",
        "adversarial_ok": res.get("adversarial", {}).get("verdict", {}).get("ok"),
        "variations_failed": [
            x["name"] for x in res.get("variations", []) if "verdict" in x and not x["verdict"]["ok"]
        ],
        "worst_case": where,
        "worst_rms_ratio": v["rms_ratio"],
        "worst_max_ratio": v["max_ratio"],
        "worst_saturated": sat,
        "worst_reasons": v["reasons"],
        "ok": res["ok"],
    }


# --- every shipped profile (reproduce) -------------------------------------------------------


def controllers_of(profile) -> list[str]:
    """GRC and every baseline the profile carries a tuning for (untuned defaults would not
    be a fair test of a baseline)."""
    return ["grc"] + [c for c in ("pid", "mfac", "bsmc") if profile.tuning.get(c)]


def harness_all(n: int = N_PLANTS, search: bool = True, jobs: int = 1, profiles=None, log=None) -> dict:
    """{profile: {controller: summary_row}} over the shipped profiles."""
    from grc_hil.config.profile import load_profile, shipped_profiles

    out: dict = {}
    for path in profiles or shipped_profiles():
        p = load_profile(path)
        if not p.plant:
            continue
        out[p.name] = {}
        for c in controllers_of(p):
            res = harness(p, c, n=n, search=search, jobs=jobs)
            out[p.name][c] = summary_row(res)
            if log:
                log(p.name, c, out[p.name][c])
    return out


def markdown(table: dict, n: int, search: bool) -> str:
    L = [
        "## Robustness harness: worst case per profile and controller",
        "",
        f"`grc_hil/analysis/robustness.py`: {n} seeded plants per profile (every uncertain "
        f"parameter ×U(1 ± {PARAM_RANGE:g}), load ×U({LOAD_RANGE[0]:g}…{LOAD_RANGE[1]:g}))"
        + (", one adversarial coordinate pass from the worst of them" if search else "")
        + ", and the variations 2× inertia, 2× bore/displacement, both, noise ×3 with 16-bit "
        "quantisation, half rate where the layers allow. A case passes when it is finite, "
        f"RMS ≤ {RMS_FACTOR:g}× and max ≤ {MAX_FACTOR:g}× the controller's nominal, no command "
        f"and no virtual control at a limit more than {100 * SAT_LIMIT:.0f} % of cycles, and no "
        f"control switches between its limits more than {SWITCHES} times. Runs are capped at "
        f"{DURATION_CAP:g} s. Baselines run where the profile carries their tuning.",
        "",
        "| profile | controller | plants passed | adversarial | variations failed | worst case | RMS / nominal | max / nominal | worst command saturation | why | verdict |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for prof, rows in table.items():
        for c, r in rows.items():
            adv = "–" if r["adversarial_ok"] is None else ("pass" if r["adversarial_ok"] else "FAIL")
            why = "; ".join(r["worst_reasons"]) or "–"
            L.append(
                f"| {prof} | {c.upper()} | {r['passed']} | {adv} | {', '.join(r['variations_failed']) or '–'} | "
                f"{r['worst_case']} | {r['worst_rms_ratio']:.3g} | {r['worst_max_ratio']:.3g} | "
                f"{r['worst_saturated']:.2f} | {why} | **{'pass' if r['ok'] else 'FAIL'}** |"
            )
    L.append("")
    return "\n".join(L)
