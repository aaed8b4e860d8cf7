"""Experiment 1 on the preset's salient motor at several loop rates: GRC's integral layers
(the 1-2 pair form on i_q and i_d, as shipped) against the proportional layers of eq. 21.

    python tools/exp1_rates.py [--rates 1000,2000,4000,6000] [--adversarial]

For each rate, profiles/pmsm_linear_eda.yaml runs at that rate with its i_d scale set to
g·dt = 1.25 (the stiffest the sampling allows with a 1.6 margin, as `grc-hil advise`
picks it; g = ½k·s_4·α_d with α_d = 1/L_d measured by `grc-hil advise`), every other
setting as shipped (the integral layers' C and limits too), once with its integral
layers and once without them (the proportional d and q layers of eq. 21, as the profile
ran before); prints RMS and max position error and the peak and RMS |i_d| while moving.
`--adversarial` runs the robustness harness's adversarial plant of the shipped profile
instead of the nominal one.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from grc_hil.analysis import advise, sim
from grc_hil.config.profile import load_profile
from grc_hil.emulation.probe import EmulatedDevice

#: the adversarial plant `rb.harness(load_profile('pmsm_linear_eda'), 'grc', n=32, search=True)`
#: finds for the shipped profile (rounded)
ADVERSARIAL = {
    "R_s": 1.074,
    "L_d": 0.7,
    "L_q": 1.3,
    "psi": 0.7,
    "J_m": 0.7,
    "b_m": 1.3,
    "J_load": 0.872,
    "b_load": 0.864,
    "F_c": 1.253,
    "load": 1.5,
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", default="1000,2000,4000,6000")
    ap.add_argument("--adversarial", action="store_true", help="the harness's adversarial plant")
    args = ap.parse_args()
    p = load_profile("pmsm_linear_eda")
    alpha_d = advise.identify(p, advise.measure(p, EmulatedDevice(p)))[3].alpha
    half_k = 0.5 * p.control.controls[3].k
    scale = ADVERSARIAL if args.adversarial else None
    print(f"measured α_d = {alpha_d:.4g} A/s per V (1/L_d)" + (f"; plant × {scale}" if scale else ""))
    print(
        "| rate [Hz] | i_d scale | current layers | RMS error [mm] | max error [mm] | peak abs(i_d) [A] | RMS i_d [A] |"
    )
    print("|---|---|---|---|---|---|---|")
    for rate in (float(r) for r in args.rates.split(",")):
        s4 = 1.25 * rate / (half_k * alpha_d)
        spec = p.control
        for label, integral in (("integral (1-2 pair)", True), ("proportional", False)):
            states = [s if integral else dataclasses.replace(s, integral=None) for s in spec.states]
            states[3] = dataclasses.replace(states[3], scale=s4)
            q = dataclasses.replace(p, control=dataclasses.replace(spec, rate_hz=rate, states=tuple(states)))
            res = sim.run(q, bus="inproc", plant_scale=scale)
            m = res.metrics()
            to_mm = 10.0 / (states[0].scale / 100.0)  # x1 in cm at scale 100
            i_d = res.x[:, 3] / s4
            moving = i_d[int(1.0 * rate) : int(4.0 * rate)]  # the quintic runs 0.5–4.5 s
            print(
                f"| {rate:g} | {s4:.3g} | {label} | {m['rms_error'] * to_mm:.3g} | {m['max_error'] * to_mm:.3g} "
                f"| {float(np.nanmax(np.abs(i_d))):.0f} | {float(np.sqrt(np.nanmean(moving**2))):.1f} |"
            )


if __name__ == "__main__":
    main()
