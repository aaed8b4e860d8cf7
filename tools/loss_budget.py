"""What datagram loss the default safety budget tolerates: `python tools/loss_budget.py`.

Feeds `AxisSafety.check_bus` (the daemon's own check) with lost cycles drawn at random: over
ecat-udp a cycle is lost when its request or its reply is lost, p = 1 − (1 − q)², q the
datagram loss. Prints, per q, the median time to the first fault at the loop rate and which
trigger fired (`bus_errors`: more than error_burst errors within error_window cycles;
`lost_cycles`: lost cycles in lost_streak consecutive cycles).
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys

from grc_hil.bus.base import Health
from grc_hil.runtime.safety import AxisSafety, SafetyConfig


def time_to_fault(p: float, cfg: SafetyConfig, max_cycles: int, rng: random.Random) -> tuple[int, str]:
    s = AxisSafety("x", {}, cfg)
    h = Health()
    for k in range(max_cycles):
        if rng.random() < p:
            h.lost_cycles += 1
        f = s.check_bus(h, k * 1e-3)
        if f is not None:
            return k + 1, f.code
    return max_cycles, "none"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=1000.0, help="loop rate, Hz (default 1000)")
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--max-s", type=float, default=600.0, help="give up after this many seconds of loop time")
    d = SafetyConfig()
    ap.add_argument("--error-burst", type=int, default=d.error_burst)
    ap.add_argument("--error-window", type=int, default=d.error_window)
    ap.add_argument("--lost-streak", type=int, default=d.lost_streak)
    a = ap.parse_args(argv)
    cfg = SafetyConfig(a.error_burst, a.error_window, a.lost_streak)
    rng = random.Random(1)
    print(
        f"error_burst {cfg.error_burst}, error_window {cfg.error_window}, lost_streak {cfg.lost_streak}, {a.rate:g} Hz"
    )
    print("datagram loss | cycle loss | median time to fault | trigger")
    for q in (0.001, 0.005, 0.01, 0.02, 0.03, 0.05, 0.10, 0.20):
        p = 1 - (1 - q) ** 2
        res = [time_to_fault(p, cfg, int(a.max_s * a.rate), rng) for _ in range(a.runs)]
        med = statistics.median(r[0] for r in res) / a.rate
        codes = sorted({r[1] for r in res})
        shown = f"> {a.max_s:g} s" if med >= a.max_s else f"{med:.3g} s"
        print(f"{100 * q:.1f} % | {100 * p:.2f} % | {shown} | {', '.join(codes)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
