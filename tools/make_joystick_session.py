#!/usr/bin/env python3
"""Generate the human-like joystick session used by Experiment 2 (wheel HDA, joystick).

    python tools/make_joystick_session.py [--seed 7] [--out tests/data/joystick/exp2_session.jsonl]
                                          [--raw tests/data/joystick/sample_js_events.bin]

A scripted sequence of intended stick positions (steps, ramps, fast reversals, a sine
sweep, fine moves near the dead band, full-stroke steps, a staircase, and a pause with the
enable button released while the stick is still moved) passed through what a hand and a
gamepad add: a second-order hand response (about 0.1 s, slightly underdamped, so steps
overshoot a little), tremor (band-limited noise), a small resting offset at neutral and
16-bit quantisation. Axis 1 is the commanded axis (pushed forward = negative, as on
gamepads: the profile sets `invert: true`); axis 0 carries cross-talk; button 0 is the
enable button. Deterministic for a given seed.

The raw file holds the first 8 s as js_event records (init events, then changes only),
the way /dev/input/js0 delivers them.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from grc_hil.inputs.jsdev import JS_EVENT_AXIS, JS_EVENT_BUTTON, JS_EVENT_INIT, encode
from grc_hil.inputs.session import Snapshot, header, write_jsonl

RATE = 50.0  # Hz, snapshot rate of the JSON lines session
# (t_start, t_end, kind, args): intended position of the commanded axis, before inversion
SCRIPT = [
    (0.0, 2.0, "hold", 0.0),
    (2.0, 6.0, "step", 0.6),
    (6.0, 8.0, "step", 0.0),
    (8.0, 11.0, "ramp", (0.0, -0.8)),
    (11.0, 14.0, "hold", -0.8),
    (14.0, 14.3, "ramp", (-0.8, 0.8)),  # fast reversal
    (14.3, 18.0, "hold", 0.8),
    (18.0, 22.0, "step", 0.4),
    (22.0, 24.0, "step", 0.0),
    (24.0, 27.0, "hold", 0.0),  # enable released from 24 s to 32 s ...
    (27.0, 29.0, "step", 0.7),  # ... while the stick is pushed anyway
    (29.0, 33.0, "step", 0.0),
    (33.0, 40.0, "chirp", (0.5, 0.2, 1.0)),  # amplitude, f0, f1
    (40.0, 43.0, "steps", (0.08, -0.12, 0.15, -0.1, 0.2, 0.0)),  # around the dead band
    (43.0, 46.0, "hold", 0.0),
    (46.0, 49.0, "step", 1.0),
    (49.0, 52.0, "step", -1.0),  # full-stroke reversal
    (52.0, 53.0, "step", 0.0),
    (53.0, 58.0, "steps", (0.25, 0.5, 0.75, 0.5, 0.0)),
    (58.0, 62.0, "hold", 0.0),
]
ENABLE_OFF = [(0.0, 1.0), (24.0, 32.0), (61.0, 62.5)]
DURATION = 62.0


def intended(t: float) -> float:
    prev = 0.0
    for t0, t1, kind, arg in SCRIPT:
        if t < t0:
            break
        if t >= t1:
            prev = _end(kind, arg, prev)
            continue
        s = (t - t0) / (t1 - t0)
        if kind in ("hold", "step"):
            return arg
        if kind == "ramp":
            return arg[0] + (arg[1] - arg[0]) * s
        if kind == "chirp":
            amp, f0, f1 = arg
            tt = t - t0
            k = (f1 - f0) / (t1 - t0)
            return amp * math.sin(2 * math.pi * (f0 * tt + 0.5 * k * tt * tt))
        if kind == "steps":
            return arg[min(len(arg) - 1, int(s * len(arg)))]
    return prev


def _end(kind, arg, prev):
    if kind in ("hold", "step"):
        return arg
    if kind == "ramp":
        return arg[1]
    if kind == "chirp":
        return 0.0
    return arg[-1]


def generate(seed: int):
    rng = np.random.default_rng(seed)
    dt_sim = 0.002
    n = int(DURATION / dt_sim) + 1
    wn, zeta = 2 * math.pi * 2.2, 0.75  # hand response: ~0.1 s rise, small overshoot
    pos = vel = 0.0
    tremor = 0.0
    snaps = []
    every = int(round(1 / (RATE * dt_sim)))
    for k in range(n):
        t = k * dt_sim
        u = intended(t)
        acc = wn * wn * (u - pos) - 2 * zeta * wn * vel
        vel += acc * dt_sim
        pos += vel * dt_sim
        tremor += (-tremor / 0.05 + 0.25 * rng.standard_normal() / math.sqrt(dt_sim)) * dt_sim
        if k % every:
            continue
        rest = 0.004 * math.sin(0.7 * t + 0.3)  # centring spring never quite returns to 0
        amp = 0.006 + 0.01 * abs(pos)  # tremor grows with deflection
        x1 = max(-1.0, min(1.0, pos + rest + amp * tremor))
        x0 = max(-1.0, min(1.0, 0.05 * pos + 0.003 * tremor))  # cross-talk on the other axis
        q = lambda v: round(v * 32767) / 32767
        enable = not any(a <= t < b for a, b in ENABLE_OFF)
        snaps.append(Snapshot(round(t, 4), (q(x0), q(-x1)), (enable, False, False, False)))
    return snaps


def to_js_events(snaps, until: float) -> bytes:
    out = bytearray()
    t0_ms = 1_234_567  # device clock: ms since boot, arbitrary origin
    first = snaps[0]
    for i, a in enumerate(first.axes):
        out += encode(t0_ms, round(a * 32767), JS_EVENT_AXIS | JS_EVENT_INIT, i)
    for i, b in enumerate(first.buttons):
        out += encode(t0_ms, int(b), JS_EVENT_BUTTON | JS_EVENT_INIT, i)
    prev = first
    for s in snaps[1:]:
        if s.t > until:
            break
        ms = t0_ms + round(s.t * 1000)
        for i, (a, p) in enumerate(zip(s.axes, prev.axes)):
            if a != p:
                out += encode(ms, round(a * 32767), JS_EVENT_AXIS, i)
        for i, (b, p) in enumerate(zip(s.buttons, prev.buttons)):
            if b != p:
                out += encode(ms, int(b), JS_EVENT_BUTTON, i)
        prev = s
    return bytes(out)


def main() -> int:
    here = Path(__file__).resolve().parents[1] / "tests" / "data" / "joystick"
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--out", default=str(here / "exp2_session.jsonl"))
    ap.add_argument("--raw", default=str(here / "sample_js_events.bin"))
    a = ap.parse_args()
    snaps = generate(a.seed)
    write_jsonl(
        a.out,
        header(
            2,
            4,
            rate_hz=RATE,
            device="synthetic gamepad (tools/make_joystick_session.py)",
            seed=a.seed,
            note="axis 1 commands the wheel (invert), button 0 = enable",
            mapping={"axis": 1, "invert": True, "enable_button": 0},
        ),
        snaps,
    )
    Path(a.raw).write_bytes(to_js_events(snaps, 8.0))
    print(f"{a.out}: {len(snaps)} snapshots, {snaps[-1].t:.1f} s; {a.raw}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
