"""Does `grc-hil advise` reproduce the shipped profiles' scales, or better ones?

    python tools/advise_audit.py [PROFILE ...] [--plants N] [--search] [--json]

For every shipped profile (or the ones named), at the profile's own rate:

1. **Advise.** The machinery `grc-hil advise PROFILE --out FILE` uses
   (`grc_hil.analysis.advise.advise` on an `EmulatedDevice` with seed 0, its closed-loop
   check and refinement included unless `--no-refine`, then `write_profile`) writes the advised profile to a temporary file. A profile the advisor
   refuses (`rate_ok` false, or a step test it cannot use) is a row saying so, with the reason.
2. **Compare the scales.** Per state: the shipped scale, the advised one and their ratio
   (advised / shipped), and the advisor's warnings.
3. **Judge them.** The robustness harness (`grc_hil.analysis.robustness.harness`, GRC with
   each profile's own control section, the same seeded plants and variations for both) on the
   shipped and on the advised profile, summarised by `summary_row`. Error figures are
   converted to the error state's signal unit (the error is in that state's unit, which the
   advice may change), so the two profiles are compared on the same physical error.

Verdicts:

* `reproduced`: every advised scale within 1 % of the shipped one;
* `advised better or equal`: the advised profile passes the harness, and its nominal RMS and
  its worst RMS over the harness's cases are at most 1 % above the shipped profile's;
* `advised worse`: it fails where the shipped profile passes (the harness's reasons are
  given), or it passes but tracks worse (nominal or worst RMS more than 1 % above);
* `advised passes, shipped fails`: the shipped scales fail the harness and the advised ones
  pass it but track coarser (on a plant nobody tuned the shipped scales for, e.g. a
  `tools/scaled_copy.py` copy);
* `neither passes`: the shipped profile fails the harness too, and the advised one does not
  track worse;
* `refused`: the advisor gave no profile (the reason is given).

The default (6 plants, no adversarial search, every variation) takes a few minutes on two
cores; `--plants 32 --search` is the harness `reproduce` runs, several times longer.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile

from grc_hil.analysis import advise as adv
from grc_hil.analysis import robustness as rb
from grc_hil.config.profile import load_profile, shipped_profiles
from grc_hil.emulation.probe import EmulatedDevice
from grc_hil.errors import GrcHilError

#: relative tolerance of "the same scale" and of "no worse"
TOL = 0.01


def _cases(res: dict) -> list[dict]:
    """Every case of a harness result: nominal, plants, adversarial, variations that ran."""
    out = [res["nominal"], *res["plants"]]
    if "adversarial" in res:
        out.append(res["adversarial"])
    out += [v for v in res.get("variations", []) if "verdict" in v]
    return out


def _short_warnings(a) -> list[str]:
    """The advisor's warnings in a few words each (the full text is in `warnings`)."""
    out = []
    for ly in a.layers:
        name = f"x{ly.j + 1}"
        if ly.j > 0 and not ly.fit_r2 >= adv.FIT_R2_MIN:
            out.append(f"{name} fit R² {ly.fit_r2:.2g}")
        if ly.delay_seen > ly.delay:
            over = any(w.startswith(f"{name} ") and "expect a limit-cycle" in w for w in a.warnings)
            out.append(f"{name} delay {ly.delay_seen} samples" + (" (over its limit)" if over else ""))
    out += [w.split(":", 1)[0] + " limits widened" for w in a.warnings if "limits widen to" in w]
    return out


def judge(profile, plants: int, search: bool, jobs: int = 2) -> dict:
    """Harness summary of GRC on `profile`, with the nominal and worst RMS error in the
    error state's signal unit (the error is in that state's unit: divided by its scale)."""
    res = rb.harness(profile, "grc", n=plants, search=search, jobs=jobs)
    row = rb.summary_row(res)
    spec = profile.control
    s = abs(spec.states[spec.error_state].scale)
    rms = [c.get("rms_error", math.inf) for c in _cases(res)]
    return {
        "ok": row["ok"],
        "passed": row["passed"],
        "adversarial_ok": row["adversarial_ok"],
        "variations_failed": row["variations_failed"],
        "worst_case": row["worst_case"],
        "worst_rms_ratio": row["worst_rms_ratio"],
        "worst_max_ratio": row["worst_max_ratio"],
        "worst_reasons": row["worst_reasons"],
        "nominal_ok": res["nominal"]["verdict"]["ok"],
        "nominal_reasons": res["nominal"]["verdict"]["reasons"],
        "nominal_rms": res["nominal"]["rms_error"] / s,
        "worst_rms": max(rms) / s,
    }


def _check_cell(r: dict) -> str:
    """The closed-loop check in a few words: the open-loop advice's result, what was chosen."""
    if not r:
        return "not run"
    if "skipped" in r:
        return f"skipped: {r['skipped']}"
    ol = r["open_loop"]
    first = "open-loop advice passes" if ol["ok"] else f"open-loop advice fails ({ol['reasons'][0]})"
    if not r["chosen"]["ok"]:
        return f"{first}; no candidate passes ({r['runs']} runs)"
    fails = list(dict.fromkeys(x.split(":", 1)[0] for x in r["chosen"].get("margin_failures", [])))
    margin = f"; margin probes not held: {', '.join(fails)}" if fails else ""
    if not r["changed"]:
        return f"{first}; kept ({r['runs']} runs){margin}"
    sc = ", ".join(f"{k} {v:.3g}" for k, v in ol["scales"].items() if v != r["chosen"]["scales"][k])
    return f"{first}; refined from {sc} ({r['runs']} runs){margin}"


def compare(path: str, plants: int = 6, search: bool = False, jobs: int = 2, refine: bool = True) -> dict:
    """One audit row: shipped vs advised scales, warnings, the harness on both, a verdict.
    `refine`: the advice with its closed-loop check and refinement, as `grc-hil advise` gives
    it (False: the step tests' advice only, `--no-refine`)."""
    p = load_profile(path)
    sig = p.signals.get(p.control.states[p.control.error_state].signal.sources[0])
    unit = sig.unit if sig is not None else "?"
    row: dict = {"profile": p.name, "rate_hz": p.control.rate_hz, "error_unit": unit}
    try:
        a = adv.advise(p, EmulatedDevice(p, seed=0), refine=refine)
    except GrcHilError as exc:
        return {**row, "verdict": "refused", "why": str(exc)}
    row["warnings"] = list(a.warnings)
    row["warnings_short"] = _short_warnings(a)
    row["refinement"] = a.refinement
    row["check"] = _check_cell(a.refinement)
    row["scales"] = {
        k: {"shipped": a.old_scales[k], "advised": v, "ratio": v / a.old_scales[k]}
        for k, v in a.scales.items()
    }
    if not a.rate_ok:
        return {**row, "verdict": "refused", "why": a.reason}
    row["reproduced"] = all(abs(s["ratio"] - 1.0) <= TOL for s in row["scales"].values())
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, f"{p.name}.yaml")
        adv.write_profile(p, a, out, f"grc-hil advise {p.name} --out {out}")
        row["shipped"] = judge(p, plants, search, jobs)
        row["advised"] = judge(load_profile(out), plants, search, jobs)
    sh, ad = row["shipped"], row["advised"]
    worse_tracking = [
        f"{what} RMS {ad[key]:.3g} {unit} against {sh[key]:.3g}"
        for what, key in (("nominal", "nominal_rms"), ("worst", "worst_rms"))
        if not ad[key] <= sh[key] * (1.0 + TOL)
    ]
    fails = f"{ad['worst_case']}: {'; '.join(ad['worst_reasons'])}"
    if row["reproduced"]:
        verdict = "reproduced"
        why = "every scale within 1 %" + ("" if ad["ok"] == sh["ok"] else f"; the harness differs ({fails})")
    elif sh["ok"] and not ad["ok"]:
        verdict, why = "advised worse", f"fails the harness ({fails})"
        if not worse_tracking:
            why += ", although its nominal and worst RMS are no worse"
    elif ad["ok"] and not sh["ok"] and worse_tracking:
        verdict = "advised passes, shipped fails"
        why = f"the shipped profile fails ({sh['worst_case']}: {'; '.join(sh['worst_reasons'])})"
        why += "; the advised one tracks coarser: " + ", ".join(worse_tracking)
    elif worse_tracking:
        verdict, why = "advised worse", "tracks worse: " + ", ".join(worse_tracking)
        if not ad["ok"]:
            why += f"; both fail the harness (advised: {fails})"
    elif ad["ok"]:
        verdict, why = "advised better or equal", "passes; nominal and worst RMS no worse"
        if not sh["ok"]:
            why += f"; the shipped profile fails ({sh['worst_case']}: {'; '.join(sh['worst_reasons'])})"
    else:
        verdict, why = "neither passes", f"both fail the harness (advised: {fails}); advised tracks no worse"
    return {**row, "verdict": verdict, "why": why}


def markdown(rows: list[dict]) -> str:
    L = [
        "| profile | scales shipped → advised (ratio) | advisor's warnings | closed-loop check | shipped: harness, nominal / worst RMS | advised: harness, nominal / worst RMS | verdict: why |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        sc = ", ".join(
            f"{k} {s['shipped']:.3g} → {s['advised']:.3g}"
            + ("" if abs(s["ratio"] - 1) <= TOL else f" ({s['ratio']:.2g}×)")
            for k, s in r.get("scales", {}).items()
        )
        warn = "; ".join(r.get("warnings_short", [])) or "–"
        cells = []
        for side in ("shipped", "advised"):
            h = r.get(side)
            if h is None:
                cells.append("–")
                continue
            parts = [f"plants {h['passed']}"]
            if not h["nominal_ok"]:
                parts.insert(0, "nominal FAIL")
            if h["adversarial_ok"] is not None:
                parts.append(f"adversarial {'pass' if h['adversarial_ok'] else 'FAIL'}")
            if h["variations_failed"]:
                parts.append("failed: " + ", ".join(h["variations_failed"]))
            cells.append(
                f"**{'pass' if h['ok'] else 'FAIL'}** ({', '.join(parts)}); "
                f"{h['nominal_rms']:.3g} / {h['worst_rms']:.3g} {r['error_unit']}"
            )
        L.append(
            f"| `{r['profile']}` ({r['rate_hz']:g} Hz) | {sc or '–'} | {warn} | {r.get('check', '–')} | {cells[0]} | {cells[1]} | "
            f"**{r['verdict']}**: {r['why']} |"
        )
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("profiles", nargs="*", help="profile names or files (default: every shipped profile)")
    ap.add_argument(
        "--plants", type=int, default=6, help="seeded plants per harness run (default 6; reproduce: 32)"
    )
    ap.add_argument("--search", action="store_true", help="add the harness's adversarial coordinate search")
    ap.add_argument("--jobs", type=int, default=2, help="harness worker processes (default 2)")
    ap.add_argument("--json", action="store_true", help="print the rows as one JSON list")
    ap.add_argument(
        "--no-refine", action="store_true", help="audit the step tests' advice without its closed-loop check"
    )
    args = ap.parse_args(argv)
    if args.plants < 1:
        print(f"--plants must be ≥ 1, got {args.plants}", file=sys.stderr)
        return 2
    try:
        paths = [load_profile(x).source for x in args.profiles] if args.profiles else shipped_profiles()
    except GrcHilError as exc:
        print(exc, file=sys.stderr)
        return 2
    rows = []
    for path in paths:
        rows.append(compare(path, args.plants, args.search, args.jobs, refine=not args.no_refine))
        if not args.json:
            print(f"{rows[-1]['profile']}: {rows[-1]['verdict']}", file=sys.stderr)
    if args.json:
        print(json.dumps(rows, default=float, indent=1))
    else:
        print(markdown(rows), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
