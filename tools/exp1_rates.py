"""Experiment 1 on the preset's salient motor at several loop rates: how fast GRC must run
to hold i_d = 0 with its proportional d layer.

    python tools/exp1_rates.py [--rates 1000,2000,4000,5000,10000]

For each rate, profiles/pmsm_linear_eda.yaml runs at that rate with its i_d scale set to
g·dt = 1.25 (the stiffest the sampling allows with a 1.6 margin, as `grc-hil advise`
picks it; g = ½k·s_4·α_d with α_d = 1/L_d measured by `grc-hil advise`), every other
setting as shipped; prints RMS and max position error and the peak |i_d|.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from grc_hil.analysis import advise, sim
from grc_hil.config.profile import load_profile
from grc_hil.emulation.probe import EmulatedDevice


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", default="1000,2000,4000,5000,10000")
    args = ap.parse_args()
    p = load_profile("pmsm_linear_eda")
    alpha_d = advise.identify(p, advise.measure(p, EmulatedDevice(p)))[3].alpha
    half_k = 0.5 * p.control.controls[3].k
    print(f"measured α_d = {alpha_d:.4g} A/s per V (1/L_d)")
    print("| rate [Hz] | i_d scale | RMS error [mm] | max error [mm] | peak abs(i_d) [A] |")
    print("|---|---|---|---|---|")
    for rate in (float(r) for r in args.rates.split(",")):
        s4 = 1.25 * rate / (half_k * alpha_d)
        spec = p.control
        states = list(spec.states)
        states[3] = dataclasses.replace(states[3], scale=s4)
        q = dataclasses.replace(p, control=dataclasses.replace(spec, rate_hz=rate, states=tuple(states)))
        res = sim.run(q, bus="inproc")
        m = res.metrics()
        to_mm = 10.0 / (states[0].scale / 100.0)  # x1 in cm at scale 100
        peak_id = float(np.nanmax(np.abs(res.x[:, 3]))) / s4
        print(
            f"| {rate:g} | {s4:.3g} | {m['rms_error'] * to_mm:.3g} | {m['max_error'] * to_mm:.3g} | {peak_id:.0f} |"
        )


if __name__ == "__main__":
    main()
