"""Reproduction of the paper's two experiments in the emulator, with robustness runs and an
honest check of every claim.

Experiment 1: profiles/pmsm_linear_eda.yaml (linear PMSM EDA, 73 kN load, quintic
reference): GRC vs PID. Experiment 2: profiles/hda_wheel_motor.yaml (valve-controlled
hydraulic motor driving a wheel, joystick-like velocity program ≥ 60 s): GRC vs PID vs
MFAC vs BSMC. GRC runs with the profile's (paper) gains. A baseline's tuning is the
profile's `controllers.<name>` section (found by `grc-hil tune`) when present, else its
defaults; results say which.

Nominal runs use sensor-noise seed 0 and are exactly what `grc-hil sim PROFILE
--controller NAME --seed 0 --duration D` computes (same `sim.run`). Robustness runs
(seeds 1…N): every listed plant parameter multiplied by 0.8 or 1.2 and the load by 0.7
or 1.3 (a random corner of the ±20 % / ±30 % box, drawn from the seed), the same
perturbed plant for every controller of that seed, GRC's gains unchanged.
"""

from __future__ import annotations

import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

import numpy as np

from grc_hil.analysis.robustness import uncertain
from grc_hil.config.profile import PROFILE_DIR, load_profile
from grc_hil.control import make_controller
from grc_hil.control.baseline import TuningError
from grc_hil.errors import ConfigError

REPO_DIR = os.path.dirname(PROFILE_DIR)
#: "slightly": the loser within this factor of the winner
SLIGHTLY = 1.5
#: GRC in the paper's literal form (README "Readings of the paper"), run as GRC
LITERAL = "grc_literal"


def law(controller: str) -> str:
    """The controller law a reported name runs."""
    return "grc" if controller == LITERAL else controller


#: the corners of the paper's robustness runs: every uncertain parameter of the model (the
#: harness's table, grc_hil/analysis/robustness.py) at ×(1 ± PARAM_RANGE), the load at
#: ×(1 ± LOAD_RANGE)
PARAM_RANGE, LOAD_RANGE = 0.2, 0.3

METRIC_UNITS = {
    "rms_error": "{e}",
    "max_error": "{e}",
    "steady_state_error": "{e}",
    "saturated_fraction": "1 (fraction of cycles with a command at its limit)",
    "control_effort": "1 (RMS command / command span)",
    "command_rate_rms": "1/s (RMS command rate / command span)",
    "plateau_rms": "{e}",
    "plateau_rms_first_third": "{e}",
    "plateau_rms_last_third": "{e}",
    "transient_rms": "{e}",
    "settling_s": "s",
    "motion_roughness": "{e}/s",
}
SPREAD_KEYS = ("rms_error", "max_error", "steady_state_error", "command_rate_rms")


@dataclass(frozen=True)
class Experiment:
    key: str
    profile: str
    controllers: tuple
    title: str
    quick_duration: float | None  # None: the full reference (+1 s) also in --quick


EXPERIMENTS = (
    Experiment(
        "exp1",
        "pmsm_linear_eda",
        ("grc", "grc_literal", "pid"),
        "Experiment 1: linear PMSM EDA, 73 kN load, quintic reference",
        None,
    ),
    Experiment(
        "exp2",
        "hda_wheel_motor",
        ("grc", "grc_literal", "pid", "mfac", "bsmc"),
        "Experiment 2: valve-controlled hydraulic motor driving a wheel, joystick velocity",
        20.0,
    ),
)


# --- tuning sources -------------------------------------------------------------------------


def tuning_for(profile, controller: str) -> tuple[dict, str]:
    """(tuning, where it came from) for a controller on a profile."""
    if controller == "grc":
        return {}, "paper gains (profile controls section)"
    if controller == LITERAL:
        return {"literal": True}, (
            "paper gains, the paper's literal form (u0 unsaturated; PDA x3d = ẍ_d; no integral layer)"
        )
    given = profile.tuning.get(controller)
    if given:
        return dict(given), f"profile controllers.{controller}"
    return {}, "controller defaults (untuned)"


def perturbation(profile, seed: int) -> dict:
    """The scale dict of robustness seed `seed` (a corner of the ±20 %/±30 % box) over the
    harness's uncertain parameters of the profile's plant (`robustness.uncertain`)."""
    rng = np.random.default_rng([seed, 0x20])
    scale = {}
    for name in uncertain(profile):
        scale[name] = 1.0 + PARAM_RANGE * float(rng.choice((-1.0, 1.0)))
    scale["load"] = 1.0 + LOAD_RANGE * float(rng.choice((-1.0, 1.0)))
    return scale


# --- extra metrics from the traces ----------------------------------------------------------


def phase_metrics(res, window_s: float = 1.0) -> dict:
    """Transient and plateau figures from the reference the run followed.

    A cycle is *changing* while the error state's reference moves (ramp or step); the
    *transient* window is changing cycles plus `window_s` after; the rest is *plateau*
    (held reference). settling_s: mean over the changes of the time from the end of a
    change until |e| enters a band of 5 % of that change's size and stays there for 0.2 s
    (the time to the next change when it never does)."""
    j = res.error_state
    dt = res.dt
    r = res.desired[:, j]
    e = res.error
    n = len(e)
    rate = res.ref[:, j + 1]
    dr = np.abs(np.diff(r, prepend=r[0]))
    expected = np.abs(rate) * dt
    # moving: an analytic rate (ramp), or a jump (a step) — holds are "not moving"
    if j == 1:
        moving = (np.abs(res.ref[:, 2]) > 0) | (dr > 1e-9 + 2 * expected)
    else:
        moving = np.abs(rate) > 1e-9 * max(1.0, float(np.max(np.abs(rate))))
    w = int(round(window_s / dt))
    trans = moving.copy()
    last = -(10**9)
    for k in range(n):
        if moving[k]:
            last = k
        elif k - last <= w:
            trans[k] = True
    plateau = ~trans
    settles = []
    hold = int(round(0.2 / dt))
    k = 0
    while k < n:  # each run of moving cycles is one change of the reference
        if not moving[k]:
            k += 1
            continue
        k_start = k
        while k < n and moving[k]:
            k += 1
        if k >= n:
            break
        nxt = next((i for i in range(k, n) if moving[i]), n)
        band = 0.05 * abs(r[k] - r[max(k_start - 1, 0)])
        if band <= 0:
            continue
        ok = np.abs(e[k:nxt]) <= band
        # settled: from here on |e| stays within the band for 0.2 s (or to the next change)
        t_set = None
        for i in range(len(ok)):
            if ok[i] and ok[i : i + hold].all():
                t_set = i
                break
        settles.append((t_set if t_set is not None else nxt - k) * dt)

    def rms(a):
        return float(np.sqrt(np.mean(a * a))) if a.size else math.nan

    thirds = np.array_split(np.arange(n), 3)
    out = {
        "plateau_rms": rms(e[plateau]),
        "transient_rms": rms(e[trans]),
        "plateau_rms_first_third": rms(e[thirds[0]][plateau[thirds[0]]]),
        "plateau_rms_last_third": rms(e[thirds[2]][plateau[thirds[2]]]),
        "settling_s": float(np.mean(settles)) if settles else math.nan,
    }
    if j == 0:
        # motion roughness: RMS of (ẍ from the measured x2, 10-sample mean) − ẍ_d
        v = res.x[:, 1]
        k = 10
        if n > 2 * k:
            vs = np.convolve(v, np.ones(k) / k, mode="same")
            acc = np.gradient(vs, dt)
            out["motion_roughness"] = rms((acc - res.ref[:, 2])[k:-k])
    return out


def _units(metrics: dict, error_unit: str) -> dict:
    return {k: METRIC_UNITS[k].format(e=error_unit) for k in metrics if k in METRIC_UNITS}


# --- the runs ---------------------------------------------------------------------------------


def _task(args):
    """One simulation (a worker process runs it): returns metrics and, if asked, traces."""
    from grc_hil.analysis import sim

    path, controller, duration, seed, scale, tuning, traces, mcap = args
    recorder = None
    try:
        profile = load_profile(path)
        if mcap:  # the same channels as `sim --mcap` and the daemon: `grc-hil report` reads it
            from grc_hil.telemetry.mcap import McapLogger
            from grc_hil.telemetry.records import open_telemetry
            from grc_hil.telemetry.runmeta import run_metadata

            recorder = open_telemetry(
                [
                    McapLogger(
                        mcap,
                        node="reproduce",
                        profile_text=profile.text,
                        profile_name=os.path.basename(path),
                        metadata=run_metadata(
                            "reproduce", [(controller, profile, controller, "inproc")], seed=seed
                        ),
                        start=False,
                        fsync="none",  # rerun, not recovered: closing fsyncs once
                    )
                ],
                "reproduce",
                mode="inline",
                rename={profile.name: controller},
            )
        try:
            res = sim.run(
                profile,
                law(controller),
                duration=duration,
                seed=seed,
                plant_scale=scale,
                tuning=tuning,
                sinks=[recorder] if recorder else (),
            )
        finally:
            if recorder:
                recorder.close()
    except ConfigError as exc:  # travels back as data: exceptions with 3 args do not pickle
        return {"error": (exc.source, exc.path, exc.message)}
    m = res.metrics()
    m.update(phase_metrics(res))
    out = {"metrics": m, "wall_s": res.wall_s}
    if traces:
        j = res.error_state
        step = max(1, len(res.t) // 4000)  # figures need no more than ~4000 points
        out["traces"] = {
            "t": res.t[::step],
            "x": res.x[::step, j],
            "r": res.desired[::step, j],
            "e": res.error[::step],
            "u": res.u[::step, 0],
            "pos": res.x[::step, 0],
            "pos_ref": res.ref[::step, 0],
            "commands": res.command_names,
            "state": res.state_names[j],
            "unit": res.state_units[j],
            "pos_unit": res.state_units[0],
        }
    return out


def _note(t) -> str:
    source, c, _duration, seed = t[:4]
    name = os.path.splitext(os.path.basename(source))[0]
    return f"{name} {c}" + (f" seed {seed}" if seed else "")


def _pool_map(tasks, jobs, progress=None):
    """The tasks' results in order; `progress(simulated_s, note)` after each one ends."""
    done = progress or (lambda amount, note: None)
    if jobs <= 1 or len(tasks) <= 1:
        outs = []
        for t in tasks:
            outs.append(_task(t))
            done(t[2], _note(t))
        return outs
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        futures = {ex.submit(_task, t): i for i, t in enumerate(tasks)}
        results: list = [None] * len(tasks)
        for f in as_completed(futures):
            i = futures[f]
            results[i] = f.result()
            done(tasks[i][2], _note(tasks[i]))
        return results


def total_simulated_s(quick: bool = False, seeds: int | None = None, experiments=EXPERIMENTS) -> float:
    """Simulated seconds `run_all` will run with these settings (the progress total)."""
    seeds = (2 if quick else 8) if seeds is None else seeds
    total = 0.0
    for ex in experiments:
        profile = load_profile(ex.profile)
        full = getattr(profile.reference, "duration", 0.0) + 1.0
        duration = min(full, ex.quick_duration) if quick and ex.quick_duration else full
        total += duration * len(ex.controllers) * (1 + seeds)
    return total


def run_all(
    quick: bool = False,
    seeds: int | None = None,
    jobs: int = 1,
    experiments=EXPERIMENTS,
    log=None,
    mcap_dir: str | None = None,
    progress=None,
) -> dict:
    """Every nominal and robustness run; returns the results dict (see write_results).
    With `mcap_dir`, each nominal run is logged to <exp>_<controller>.mcap there;
    `progress(simulated_s, note)` is called as each run ends."""
    seeds = (2 if quick else 8) if seeds is None else seeds
    results: dict[str, Any] = {
        "meta": {"quick": quick, "seeds": seeds, "param_range": PARAM_RANGE, "load_range": LOAD_RANGE}
    }
    tasks: list[tuple] = []
    index: list[tuple[str, str, int | None]] = []
    plans = {}
    for ex in experiments:
        profile = load_profile(ex.profile)
        full = getattr(profile.reference, "duration", 0.0) + 1.0
        duration = min(full, ex.quick_duration) if quick and ex.quick_duration else full
        tunings = {c: tuning_for(profile, c) for c in ex.controllers}
        for c, (t, where) in tunings.items():  # bad tuning: one clear error before any run
            try:
                make_controller(law(c), profile.control, t)
            except TuningError as exc:
                src = profile.source if where.startswith("profile") else os.path.join(REPO_DIR, where)
                raise exc.with_source(src) from None
        plans[ex.key] = (ex, profile, duration, tunings)
        for c in ex.controllers:
            mcap = os.path.join(mcap_dir, f"{ex.key}_{c}.mcap") if mcap_dir else None
            tasks.append((profile.source, c, duration, 0, None, tunings[c][0], True, mcap))
            index.append((ex.key, c, None))
        for s in range(1, seeds + 1):
            scale = perturbation(profile, s)
            for c in ex.controllers:
                tasks.append((profile.source, c, duration, s, scale, tunings[c][0], False, None))
                index.append((ex.key, c, s))
    t0 = time.perf_counter()
    outs = _pool_map(tasks, jobs, progress)
    for out in outs:
        if "error" in out:
            raise ConfigError(*out["error"])
    wall = time.perf_counter() - t0
    for ex_key, (ex, profile, duration, tunings) in plans.items():
        err_unit = profile.control.states[profile.control.error_state].unit
        block: dict[str, Any] = {
            "profile": os.path.relpath(profile.source, REPO_DIR),
            "title": ex.title,
            "duration_s": duration,
            "seed": 0,
            "error_unit": err_unit,
            "controllers": {},
            "robustness": {},
        }
        for c in ex.controllers:
            block["controllers"][c] = {"tuning": tunings[c][0], "tuning_source": tunings[c][1]}
            block["robustness"][c] = {"runs": []}
        for (k, c, seed), out in zip(index, outs):
            if k != ex_key:
                continue
            if seed is None:
                m = out["metrics"]
                block["controllers"][c].update(metrics=m, units=_units(m, err_unit), wall_s=out["wall_s"])
                block["controllers"][c]["_traces"] = out["traces"]
            else:
                block["robustness"][c]["runs"].append({"seed": seed, **out["metrics"]})
        for c in ex.controllers:
            runs = block["robustness"][c]["runs"]
            block["robustness"][c]["spread"] = {
                key: {
                    "mean": float(np.mean(v)),
                    "min": float(np.min(v)),
                    "max": float(np.max(v)),
                    "std": float(np.std(v)),
                }
                for key in SPREAD_KEYS
                if (v := [r[key] for r in runs])
            }
        block["scales"] = {s: perturbation(profile, s) for s in range(1, seeds + 1)}
        results[ex_key] = block
    results["meta"]["wall_s"] = wall
    results["claims"] = check_claims(results)
    return results


# --- the claims --------------------------------------------------------------------------------


def _to_mm(value: float, unit: str) -> float | None:
    f = {"m": 1e3, "cm": 10.0, "mm": 1.0, "um": 1e-3, "µm": 1e-3}.get(unit.strip())
    return None if f is None else value * f


def _claim(exp, text, reading, ok, numbers):
    return {
        "experiment": exp,
        "claim": text,
        "reading": reading,
        "verdict": "reproduced" if ok else "not reproduced",
        "numbers": numbers,
    }


def check_claims(results: dict) -> list[dict]:
    """Each claim of the paper as a computed check (the reading is stated with it)."""
    claims = []
    if "exp1" in results:
        b = results["exp1"]
        u = b["error_unit"]
        g, p = b["controllers"]["grc"]["metrics"], b["controllers"]["pid"]["metrics"]
        gmax = _to_mm(g["max_error"], u)
        claims.append(
            _claim(
                "exp1",
                "GRC tracks position to about 1 mm",
                "GRC's maximum |position error| over the run ≤ 1.5 mm",
                gmax is not None and gmax <= 1.5,
                {"grc_max_error_mm": gmax, "grc_rms_error_mm": _to_mm(g["rms_error"], u)},
            )
        )
        ratio = p["rms_error"] / g["rms_error"] if g["rms_error"] > 0 else math.inf
        ratio_max = p["max_error"] / g["max_error"] if g["max_error"] > 0 else math.inf
        claims.append(
            _claim(
                "exp1",
                "GRC is over 200 % more accurate than PID",
                "(e_PID − e_GRC)/e_GRC > 200 %, i.e. PID's RMS position error > 3 × GRC's",
                ratio > 3.0,
                {
                    "rms_ratio_pid_over_grc": ratio,
                    "max_ratio_pid_over_grc": ratio_max,
                    "robust_runs_holding": _robust_count(
                        b, lambda r: r["pid"]["rms_error"] > 3.0 * r["grc"]["rms_error"]
                    ),
                },
            )
        )
        smoother = g["command_rate_rms"] < p["command_rate_rms"] and g.get("motion_roughness", 0) < p.get(
            "motion_roughness", 0
        )
        claims.append(
            _claim(
                "exp1",
                "GRC's motion is smoother than PID's",
                "GRC has the lower RMS command rate AND the lower motion roughness "
                "(RMS of measured acceleration − ẍ_d)",
                smoother,
                {
                    "command_rate_rms": {"grc": g["command_rate_rms"], "pid": p["command_rate_rms"]},
                    "motion_roughness": {"grc": g.get("motion_roughness"), "pid": p.get("motion_roughness")},
                },
            )
        )
    if "exp2" in results:
        b = results["exp2"]
        m = {c: v["metrics"] for c, v in b["controllers"].items()}
        st = {c: m[c]["settling_s"] for c in m}
        claims.append(
            _claim(
                "exp2",
                "PID, GRC and MFAC have fast transients",
                "each of PID, GRC and MFAC settles sooner on average than BSMC after the reference "
                "stops changing (|e| within 5 % of the change for 0.2 s)",
                all(st[c] < st["bsmc"] for c in ("pid", "grc", "mfac")),
                {"settling_s": st},
            )
        )
        pl = {c: m[c]["plateau_rms"] for c in m}
        claims.append(
            _claim(
                "exp2",
                "GRC and BSMC are best in steady state",
                "plateau RMS velocity error (held reference, ≥ 1 s after a change) of both GRC and "
                "BSMC below both PID's and MFAC's",
                max(pl["grc"], pl["bsmc"]) < min(pl["pid"], pl["mfac"]),
                {"plateau_rms": pl},
            )
        )
        claims.append(
            _claim(
                "exp2",
                "GRC slightly outperforms BSMC",
                f"GRC's plateau RMS error < BSMC's, and BSMC's within {SLIGHTLY:g}× GRC's "
                '("slightly": a larger gap is not this claim)',
                pl["grc"] < pl["bsmc"] <= SLIGHTLY * pl["grc"],
                {
                    "plateau_rms": {"grc": pl["grc"], "bsmc": pl["bsmc"]},
                    "bsmc_over_grc": pl["bsmc"] / pl["grc"] if pl["grc"] > 0 else math.inf,
                    "robust_runs_holding": _robust_count(
                        b,
                        lambda r: (
                            r["grc"]["plateau_rms"]
                            < r["bsmc"]["plateau_rms"]
                            <= SLIGHTLY * r["grc"]["plateau_rms"]
                        ),
                    ),
                },
            )
        )
        grow = {
            c: (
                m[c]["plateau_rms_last_third"] / m[c]["plateau_rms_first_third"]
                if m[c]["plateau_rms_first_third"] > 0
                else math.nan
            )
            for c in m
        }
        for c, text in (
            ("mfac", "MFAC's accuracy decays over time"),
            ("pid", "PID loses effectiveness after a while"),
        ):
            claims.append(
                _claim(
                    "exp2",
                    text,
                    f"{c.upper()}'s plateau RMS error in the last third ≥ 1.2 × the first third's, "
                    "and its growth exceeds GRC's",
                    grow[c] >= 1.2 and grow[c] > grow["grc"],
                    {"growth_last_over_first": grow},
                )
            )
    return claims


def _robust_count(block, pred) -> str:
    runs = {c: {r["seed"]: r for r in v["runs"]} for c, v in block["robustness"].items()}
    seeds = sorted(next(iter(runs.values())).keys()) if runs else []
    held = sum(1 for s in seeds if pred({c: runs[c][s] for c in runs}))
    return f"{held}/{len(seeds)}"


# --- output ---------------------------------------------------------------------------------


def json_view(results: dict) -> dict:
    """The --json object: {"exp1": {"grc": {...}, "pid": {...}}, "exp2": {...}, ...}."""
    out = {}
    for ex in ("exp1", "exp2"):
        if ex not in results:
            continue
        b = results[ex]
        out[ex] = {
            c: {
                "metrics": v["metrics"],
                "units": v["units"],
                "tuning": v["tuning"],
                "tuning_source": v["tuning_source"],
                "robustness": b["robustness"][c]["spread"],
            }
            for c, v in b["controllers"].items()
        }
        out[ex]["_run"] = {
            "profile": b["profile"],
            "duration_s": b["duration_s"],
            "seed": 0,
            "error_unit": b["error_unit"],
        }
    out["claims"] = results["claims"]
    out["meta"] = results["meta"]
    if results.get("harness"):
        out["harness"] = results["harness"]
    return out


def _fmt(v):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


_COLS = (
    ("rms_error", "RMS error"),
    ("max_error", "max error"),
    ("steady_state_error", "steady-state error (last third, RMS)"),
    ("control_effort", "control effort"),
    ("saturated_fraction", "saturated fraction"),
    ("command_rate_rms", "command rate RMS"),
)


def results_markdown(results: dict, command: str) -> str:
    L = [
        "# Reproduction of the paper's experiments in the emulator",
        "",
        f"Generated by `{command}`"
        + (" (quick: shortened runs, fewer seeds)" if results["meta"]["quick"] else "")
        + ".",
        "GRC runs with the paper's gains; baselines with the tuning named per row "
        "(see `grc-hil tune`). Nominal runs: sensor-noise seed 0.",
        "",
    ]
    for ex in ("exp1", "exp2"):
        if ex not in results:
            continue
        b = results[ex]
        e = b["error_unit"]
        L += [
            f"## {b['title']}",
            "",
            f"Profile `{b['profile']}`, {b['duration_s']:g} s at the profile's rate; error state in {e}.",
            "",
        ]
        L.append(
            "| controller | "
            + " | ".join(f"{n} [{METRIC_UNITS[k].split(' ')[0].format(e=e)}]" for k, n in _COLS)
            + " |"
        )
        L.append("|---" * (len(_COLS) + 1) + "|")
        for c, v in b["controllers"].items():
            L.append(f"| {c.upper()} | " + " | ".join(_fmt(v["metrics"][k]) for k, _ in _COLS) + " |")
        L += [
            "",
            "Units: effort = RMS command / command span; command rate = RMS d(command)/dt / "
            "span (1/s, lower is smoother); saturated = fraction of cycles at a limit.",
            "",
        ]
        extra = (
            ["transient_rms", "motion_roughness"]
            if ex == "exp1"
            else [
                "plateau_rms",
                "transient_rms",
                "settling_s",
                "plateau_rms_first_third",
                "plateau_rms_last_third",
            ]
        )
        L.append("| controller | " + " | ".join(f"{k} [{METRIC_UNITS[k].format(e=e)}]" for k in extra) + " |")
        L.append("|---" * (len(extra) + 1) + "|")
        for c, v in b["controllers"].items():
            L.append(f"| {c.upper()} | " + " | ".join(_fmt(v["metrics"].get(k)) for k in extra) + " |")
        L += ["", "Tuning used:", ""]
        for c, v in b["controllers"].items():
            L.append(
                f"- {c.upper()}: {v['tuning_source']}"
                + (f" `{json.dumps(v['tuning'])}`" if v["tuning"] else "")
            )
        n_seeds = results["meta"]["seeds"]
        L += [
            "",
            f"### Robustness: {n_seeds} seeds, parameters ×(1 ± {PARAM_RANGE:g}), load "
            f"×(1 ± {LOAD_RANGE:g}) (random corners), GRC gains unchanged",
            "",
            "| controller | metric | mean | min | max | std |",
            "|---|---|---|---|---|---|",
        ]
        for c, rb in b["robustness"].items():
            for key, s in rb["spread"].items():
                unit = METRIC_UNITS[key].split(" ")[0].format(e=e)
                L.append(
                    f"| {c.upper()} | {key} [{unit}] | {_fmt(s['mean'])} | {_fmt(s['min'])} | "
                    f"{_fmt(s['max'])} | {_fmt(s['std'])} |"
                )
        if b.get("scales"):
            names = sorted(next(iter(b["scales"].values())))
            L += ["", "Perturbed parameters: " + ", ".join(f"`{n}`" for n in names) + ".", ""]
    L += [
        "## The paper's claims",
        "",
        "| experiment | claim | reading | verdict | numbers |",
        "|---|---|---|---|---|",
    ]
    for c in results["claims"]:
        nums = json.dumps(c["numbers"], default=_fmt).replace("|", "/")
        L.append(f"| {c['experiment']} | {c['claim']} | {c['reading']} | **{c['verdict']}** | `{nums}` |")
    L.append("")
    if results.get("harness"):
        from grc_hil.analysis import robustness

        h = results["meta"].get("harness", {})
        L.append(robustness.markdown(results["harness"], h.get("plants", 0), h.get("search", False)))
    return "\n".join(L)


def write_figures(results: dict, out_dir: str) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    colors = {
        "grc": "tab:blue",
        "grc_literal": "tab:cyan",
        "pid": "tab:red",
        "mfac": "tab:green",
        "bsmc": "tab:purple",
    }
    for ex in ("exp1", "exp2"):
        if ex not in results:
            continue
        b = results[ex]
        fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
        first = True
        for c, v in b["controllers"].items():
            tr = v["_traces"]
            if first:
                axes[0].plot(tr["t"], tr["r"], "k--", lw=1.2, label="reference")
                first = False
            axes[0].plot(tr["t"], tr["x"], color=colors.get(c), lw=0.9, label=c.upper())
            axes[1].plot(tr["t"], tr["e"], color=colors.get(c), lw=0.8, label=c.upper())
            axes[2].plot(tr["t"], tr["u"], color=colors.get(c), lw=0.6, alpha=0.7, label=c.upper())
        axes[0].set_ylabel(f"{tr['state']} [{tr['unit']}]")
        axes[1].set_ylabel(f"error [{tr['unit']}]")
        axes[2].set_ylabel(f"{tr['commands'][0]}")
        axes[2].set_xlabel("t [s]")
        for ax in axes:
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize=8)
        axes[0].set_title(b["title"])
        fig.tight_layout()
        path = os.path.join(out_dir, f"{ex}_tracking.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(path)
    # robustness spread
    blocks = [ex for ex in ("exp1", "exp2") if ex in results]
    fig, axes = plt.subplots(1, len(blocks), figsize=(5 * len(blocks), 4), squeeze=False)
    for ax, ex in zip(axes[0], blocks):
        b = results[ex]
        names = list(b["robustness"])
        data = [[r["rms_error"] for r in b["robustness"][c]["runs"]] or [math.nan] for c in names]
        nominal = [b["controllers"][c]["metrics"]["rms_error"] for c in names]
        ax.boxplot(data)
        ax.set_xticks(range(1, len(names) + 1), [c.upper() for c in names])
        ax.plot(range(1, len(names) + 1), nominal, "k*", label="nominal")
        ax.set_yscale("log")
        ax.set_ylabel(f"RMS error [{b['error_unit']}]")
        ax.set_title(f"{ex}: perturbed plants ({results['meta']['seeds']} seeds)")
        ax.legend(fontsize=8)
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    path = os.path.join(out_dir, "robustness.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    files.append(path)
    return files


def jsonable(o):
    """Results as JSON data: keys as strings, no traces, numpy scalars as numbers, and a
    non-finite number as null."""
    if isinstance(o, dict):
        return {str(k): jsonable(v) for k, v in o.items() if str(k) != "_traces"}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, np.generic):
        return o.item()
    return o


def write_results(results: dict, out_dir: str, command: str) -> list[str]:
    os.makedirs(out_dir, exist_ok=True)
    md = os.path.join(out_dir, "results.md")
    with open(md, "w", encoding="utf-8") as f:
        f.write(results_markdown(results, command))
    js = os.path.join(out_dir, "results.json")
    with open(js, "w", encoding="utf-8") as f:
        json.dump(jsonable(results), f, indent=1)
    return [md, js] + write_figures(results, out_dir)
