"""Can the actuator do the trajectory at all? The emulator-side check behind the PMSM rows of
the README's robustness harness table.

    python tools/pmsm_feasibility.py PROFILE [--scale NAME=F,...] [--run]

This reads the emulated plant's parameters (the true values the plant integrates, after the
harness's perturbation factors `--scale`, e.g. the adversarial plant), never the controller's
view. Along the profile's reference it computes the current and the voltage the trajectory
needs with i_d = 0 (eqs. 3, 4, 6/6'):

    i_q = (r/η)·(J_eq ẍ + b_eq ẋ + F_c·tanh(ẋ/v_s) + k_eq x + f_eq f_L(t)) / (3/2 n_p ψ')
    u_q = R i_q + L_q' di_q/dt + n_p ω ψ',   u_d = −n_p ω L_q' i_q

and prints their peaks next to the profile's current limit (the i_q layer's limit, or the
drive's set-point limit in cascade form) and the inverter's voltage limit u_dc/√3.

For a profile whose GRC closes the d axis itself (x4 = i_d, Table 1's full decomposition),
`--grc-d` adds what that proportional layer allows: u_d = −K·i_d with K = ½k₃·s₄ (V/A;
χ̂ ≈ 0) lets i_d = n_p ω L_q' i_q / (K + R) through, and eq. 4's torque
3/2 n_p i_q (ψ' − (L_q' − L_d') i_d) then has a maximum over i_q at each speed. It prints the
first point of the reference where the torque needed is above that maximum (with i_q within
the profile's current limit), and the K, hence the loop rate, that would carry the whole
reference: one K serves every plant of the harness's box, and the sampled layer is stable
for K < 2 L_d f_s on the smallest L_d in it (× 0.7). This is optimistic for GRC: the
q layer's own lag is left out.

`--plant-set N` applies `--grc-d` to the robustness harness's N seeded plants instead (the
same `plant_set` the harness draws) and prints which fall short, with the rate each needs.
Both are about the proportional layer: a profile whose x4 declares an integral layer
(`integral: C`, the 1-2 pair form that drives i_d to 0) is not bounded by them, and the
tool says so.

`--run` adds a best-effort run on the same plant: an ideal drive (the plant's own PI current
loops at 800 Hz, `current_loop: true`) fed the feed-forward i_q above plus a stiff PD on the
position error, clipped to the profile's current limit; it prints the position error and
how long the set-point sat at that limit. If even this run cannot follow, no controller
within those limits can.

`--set-points A,B,...` holds each i_q set-point for 3 s from rest on the same drive and plant
and prints the speed it has reached, the mean i_d and the voltage vector over the last 1.5 s: where the inverter
voltage runs out, the drive's PI loops no longer hold i_d = 0, and on a salient motor the
(L_d' − L_q') i_d term of eq. 4 then takes the torque away (a larger set-point, a lower speed).
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np

from grc_hil.analysis.robustness import PARAM_RANGE
from grc_hil.config.profile import load_profile
from grc_hil.emulation.plants import build_plant, resolve


def parse_scale(text: str) -> dict:
    out: dict = {}
    for part in filter(None, (text or "").split(",")):
        k, v = part.split("=")
        out[k.strip()] = float(v)
    return out


def current_limit(profile) -> float:
    """The profile's limit on i_q (A): the i_q layer's u1 in cascade form (a drive set-point
    in A), else u1 in the i_q state's unit."""
    spec = profile.control
    u1 = spec.controls[1]
    if spec.n <= 2:  # cascade form: u1 is the drive's set-point in A
        return float(u1.u_max)
    return float(u1.u_max) / abs(spec.states[2].scale)


def demand(profile, scale: dict, dt: float = 1e-4) -> dict:
    plant: Any = build_plant(dict(profile.plant), profile.source, seed=0, scale=scale)
    p = plant.p
    spec = profile.control
    s1 = spec.states[0].scale
    ref = profile.reference
    t0 = float(getattr(ref, "t_start", 0.0) or 0.0)
    T = float(ref.duration)
    t = np.arange(0.0, t0 + T + 0.5, dt)
    xva = np.array([ref.sample(ti) for ti in t]) / s1  # SI (m or rad)
    x, v, a = xva[:, 0], xva[:, 1], xva[:, 2]
    fl = np.array([plant.load.value(ti) for ti in t])
    force = plant.M * a + plant.B * v + p["F_c"] * np.tanh(v / p["v_s"]) + p["k_eq"] * x + p["f_eq"] * fl
    tau_m = force * plant.r / p["efficiency"]
    kt = 1.5 * p["n_p"] * plant.psit
    iq = tau_m / kt
    we = p["n_p"] * v / plant.r
    uq = plant.Rt * iq + plant.Lqt * np.gradient(iq, dt) + we * plant.psit
    ud = -we * plant.Lqt * iq
    mag = np.hypot(uq, ud)
    k = int(np.argmax(np.abs(iq)))
    return {
        "true": {
            "R": plant.Rt,
            "L_d": plant.Ldt,
            "L_q": plant.Lqt,
            "psi": plant.psit,
            "k_t": kt,
            "J_eq": plant.M,
            "b_eq": plant.B,
        },
        "peak_iq": float(np.max(np.abs(iq))),
        "peak_iq_t": float(t[k]),
        "load_share": float(abs(p["f_eq"] * fl[k] * plant.r / p["efficiency"] / kt)),
        "hold_iq": float(np.max(np.abs(p["f_eq"] * fl * plant.r / p["efficiency"] / kt))),
        "peak_u": float(np.max(mag)),
        "u_lim": plant.u_lim,
        "i_lim": current_limit(profile),
        "t": t,
        "iq": iq,
        "we": we,
        "v": v,
    }


def grc_d_layer(profile, scale: dict, d: dict) -> dict:
    """What GRC's proportional i_d layer allows on this plant (see the module docstring)."""
    plant: Any = build_plant(dict(profile.plant), profile.source, seed=0, scale=scale)
    spec = profile.control
    K = 0.5 * spec.controls[3].k * abs(spec.states[3].scale)
    psi, R, Ld, Lq = plant.psit, plant.Rt, plant.Ldt, plant.Lqt
    dL = Lq - Ld
    L_d_box = plant.p["L_d"] / float(scale.get("L_d", 1.0)) * (1.0 - PARAM_RANGE) + plant.p["dL_d"]
    t, iq = d["t"], d["iq"]
    need = np.abs(iq) * plant.psit  # τ/(3/2 n_p) the trajectory needs
    we = np.abs(d["we"])
    i_lim = d["i_lim"]

    def best(k_v: float) -> np.ndarray:
        c = we * Lq / (k_v + R)
        with np.errstate(divide="ignore"):
            i_star = np.where(c * dL > 0, psi / (2.0 * dL * c), np.inf)
        i = np.minimum(i_star, i_lim)
        return i * (psi - dL * c * i)

    ok = best(K) >= need
    first = int(np.argmin(ok)) if not ok.all() else None
    lo, hi = 0.0, K  # the least K that carries the reference (bisection)
    while not (best(hi) >= need).all() and hi < 1e6:
        lo, hi = hi, 2.0 * hi
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if not (best(mid) >= need).all() else (lo, mid)
    return {
        "K": K,
        "first_t": None if first is None else float(t[first]),
        "first_v": None if first is None else float(d["v"][first]),
        "stall_torque_ratio": float(np.min(best(K)[need > 0] / need[need > 0])) if (need > 0).any() else 1.0,
        "K_needed": hi,
        # one K serves every plant of the harness's box: stable on the smallest L_d in it
        "fs_needed": hi / (2.0 * L_d_box),
        "rate_hz": spec.rate_hz,
    }


def _ideal_drive(profile, scale: dict):
    sec = resolve(dict(profile.plant), profile.source)
    sec.pop("preset", None)
    sec["params"] = {**sec["params"], "current_loop": True, "current_bandwidth_hz": 800.0}
    sec["step_s"] = 6.25e-5
    return build_plant(sec, profile.source, seed=0, scale=scale)


def hold(profile, scale: dict, i_q: float, seconds: float = 3.0) -> dict:
    """A constant i_q set-point on the drive's own PI loops, from rest."""
    plant: Any = _ideal_drive(profile, scale)
    ids, us = [], []
    n = int(seconds * 1000)
    for k in range(n):
        plant.step({"i_q_ref": i_q, "i_d_ref": 0.0}, 1e-3)
        if k >= n // 2:
            ids.append(plant.i_d)
            us.append(math.hypot(plant.ud, plant.uq))
    return {
        "v": plant.v,
        "i_d": float(np.mean(ids)),
        "u": float(np.mean(us)),
        "u_lim": plant.u_lim,
        "unit": "m" if plant.p["transmission"] == "ball_screw" else "rad",
    }


def best_effort(profile, scale: dict, iq_ff: np.ndarray, dt_ff: float, i_lim: float) -> dict:
    """An ideal drive (the plant's PI current loops) fed feed-forward + PD, clipped to i_lim."""
    plant: Any = _ideal_drive(profile, scale)
    spec = profile.control
    s1 = spec.states[0].scale
    ref = profile.reference
    rate = 1000.0
    dt = 1.0 / rate
    n = int(round((len(iq_ff) * dt_ff) / dt))
    # PD in A per m (or rad): a 20 rad/s position loop on the plant's own inertia
    kt = 1.5 * plant.p["n_p"] * plant.psit
    gain = plant.M * plant.r / plant.p["efficiency"] / kt
    kp, kd = gain * 20.0**2, gain * 2 * 20.0
    err, at_lim = [], 0
    for i in range(n):
        t = i * dt
        xr, vr, _ = (c / s1 for c in ref.sample(t))
        m = plant.truth()
        ff = float(iq_ff[min(int(round(t / dt_ff)), len(iq_ff) - 1)])
        cmd = ff + kp * (xr - m["position"]) + kd * (vr - m["velocity"])
        if abs(cmd) >= i_lim:
            at_lim += 1
            cmd = math.copysign(i_lim, cmd)
        plant.step({"i_q_ref": cmd, "i_d_ref": 0.0}, dt)
        err.append(xr - plant.truth()["position"])
    e = np.array(err)
    return {"rms": float(np.sqrt(np.mean(e * e))), "max": float(np.max(np.abs(e))), "at_limit": at_lim / n}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("profile")
    ap.add_argument("--scale", default="", help="perturbation factors NAME=F,... (as the harness's)")
    ap.add_argument("--run", action="store_true", help="add the best-effort run")
    ap.add_argument("--set-points", default="", help="hold each i_q set-point A,B,... (A) for 3 s")
    ap.add_argument("--plant-set", type=int, default=0, help="--grc-d on the harness's N seeded plants")
    ap.add_argument("--grc-d", action="store_true", help="add what GRC's proportional i_d layer allows")
    args = ap.parse_args()
    prof = load_profile(args.profile)
    spec = prof.control
    if (
        (args.grc_d or args.plant_set)
        and spec.n == 4
        and spec.states[3].integral is not None
        and not spec.literal
    ):
        print(
            f"note: {prof.name}'s x4 has an integral layer ({spec.states[3].integral.key}); the i_d bound "
            "below is the proportional layer's without it, not this profile's"
        )
    if args.plant_set:
        from grc_hil.analysis.robustness import plant_set

        rows = []
        for i, s in enumerate(plant_set(prof, args.plant_set)):
            g = grc_d_layer(prof, s, demand(prof, s))
            rows.append((i, g["stall_torque_ratio"], g["fs_needed"]))
        short = [i for i, r, _ in rows if r < 1.0]
        print(
            f"{prof.name} at {prof.control.rate_hz:g} Hz, {len(rows)} seeded plants: GRC's i_d layer "
            f"falls short on {len(short)}: {short}; the most demanding needs a loop rate ≥ "
            f"{max(f for *_, f in rows) / 1e3:.3g} kHz (K at the sampling limit of the box's smallest L_d, no margin)"
        )
        for i, r, f in rows:
            if r < 1.0:
                print(f"  plant {i}: least torque reachable / needed {r:.2f}, needs ≥ {f / 1e3:.3g} kHz")
        return
    sc = parse_scale(args.scale)
    d = demand(prof, sc)
    tr = d["true"]
    unit = (
        "m" if "ball" in str(resolve(dict(prof.plant), prof.source)["params"].get("transmission")) else "rad"
    )
    print(f"{prof.name}, scale {sc or 'nominal'}")
    print(
        "  true plant: "
        + ", ".join(f"{k} {v:.4g}" for k, v in tr.items())
        + f"  (J_eq, b_eq at the load, in {unit})"
    )
    print(
        f"  i_q needed: peak {d['peak_iq']:.1f} A at t = {d['peak_iq_t']:.2f} s "
        f"(load alone {d['load_share']:.1f} A there; holding the largest load {d['hold_iq']:.1f} A); "
        f"the profile's limit {d['i_lim']:.1f} A"
    )
    print(f"  |u_dq| needed: peak {d['peak_u']:.1f} V; the inverter's limit {d['u_lim']:.1f} V")
    if args.grc_d and prof.control.n == 4:
        g = grc_d_layer(prof, sc, d)
        where = (
            "carries the whole reference"
            if g["first_t"] is None
            else f"falls short from t = {g['first_t']:.2f} s (speed {g['first_v']:.4g} {unit}/s) on"
        )
        print(
            f"  GRC's i_d layer: K = {g['K']:.3g} V/A (sampling limit 2·L_d'·f_s = "
            f"{2 * tr['L_d'] * g['rate_hz']:.3g} V/A at {g['rate_hz']:g} Hz) {where}; "
            f"least torque reachable / needed {g['stall_torque_ratio']:.2f}; "
            + (
                "the stator resistance alone would hold i_d low enough"
                if g["K_needed"] < 1e-3 * g["K"]
                else f"the whole reference needs K ≥ {g['K_needed']:.3g} V/A, a loop rate ≥ "
                f"{g['fs_needed'] / 1e3:.3g} kHz (K at the sampling limit of the box's smallest L_d, no margin)"
            )
        )
    for sp in (float(a) for a in filter(None, args.set_points.split(","))):
        h = hold(prof, sc, sp)
        print(
            f"  i_q set-point {sp:g} A held 3 s: speed {h['v']:.4g} {h['unit']}/s, mean i_d {h['i_d']:.1f} A, "
            f"|u_dq| {h['u']:.1f} V of {h['u_lim']:.1f} V"
        )
    if args.run:
        b = best_effort(prof, sc, d["iq"], d["t"][1] - d["t"][0], d["i_lim"])
        to = 1e3
        print(
            f"  best effort (ideal drive, feed-forward + PD, clipped to {d['i_lim']:.0f} A): "
            f"RMS {b['rms'] * to:.3g} m{unit}, max {b['max'] * to:.3g} m{unit}, "
            f"at the limit {100 * b['at_limit']:.0f} % of cycles"
        )


if __name__ == "__main__":
    main()
