#!/usr/bin/env python3
"""Loop benchmark (the loop section of `grc-hil bench`): what the daemon costs on top of the
bus I/O it has to do anyway, and what it adds to the operating system's wake-up latency.

For 1, 2, 4 and 8 axes of a shipped profile (GRC, the state mapping, the CAN driver with its
DBC, on python-can's `virtual` bus, one channel per axis):

* the full cycle (read → update → write → publish, from the loop's own stage timing) p50/p99,
  against the raw python-can cost of the same frames (the same count, IDs and lengths, sniffed
  from one real cycle): `recv` of the sensor frames + `send` of the command frames, paced at
  the same rate in the same run. `cost_ratio` = cycle p50 / raw p50;
* the highest rate on a doubling ladder (250 Hz …) that runs with overruns in at most
  `overrun_tolerance` of the deadlines (1 % by default) in one of three tries. A loop that
  cannot carry a rate overruns in most of its cycles; on a shared machine a burst of other
  load (or hypervisor steal time) causes isolated overruns that are not the loop's cost.

Wake-up latency (actual wake − deadline) of the loop with one axis against a bare
sleep-and-spin loop with the same period and spin window, interleaved in rounds in the same
run (20 rounds by default); `wake_p99_ratio` = loop p99 / bare p99 over all rounds. The
cycle and raw I/O figures are interleaved the same way (8 rounds).

The emulated device side (sending the sensor frames, draining the commands) runs in the loop
thread between cycles, outside the timed cycle, in both the loop and the raw measurement; it
does take idle time, so `max_rate_hz` is a conservative figure.

    python tools/bench_loop.py [--json] [--seconds S] [--rate HZ] [--axes 1,2,4,8] [--quick]

`run_bench(...)` returns the same dict `--json` prints.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

AXES = (1, 2, 4, 8)


def _pcts(values, scale=1e6) -> dict:
    a = np.asarray(values, dtype=float)
    if not len(a):
        return {
            "p50": math.nan,
            "p90": math.nan,
            "p99": math.nan,
            "max": math.nan,
            "n": 0,
            "late_50us": math.nan,
        }
    return {
        "p50": float(np.percentile(a, 50)) * scale,
        "p90": float(np.percentile(a, 90)) * scale,
        "p99": float(np.percentile(a, 99)) * scale,
        "max": float(a.max()) * scale,
        "n": len(a),
        "late_50us": float(np.mean(a > 50e-6)),
    }


class _Rig:
    """n axes of one profile, each on its own python-can virtual channel, with the device
    side of each bus and the plant's initial measurement as constant sensor values."""

    _seq = 0

    def __init__(self, n: int, profile_name: str):
        from grc_hil.bus import open_lockstep_pair
        from grc_hil.config.profile import load_profile
        from grc_hil.emulation.plants import build_plant
        from grc_hil.runtime.axis import axis_from_profile

        self.profile = load_profile(profile_name)
        p = self.profile
        plant = build_plant(dict(p.plant), p.source, seed=0)
        self.values = plant.measure()
        self.channels, self.buses, self.devs, self.axes = [], [], [], []
        for i in range(n):
            _Rig._seq += 1
            ch = f"bench-{os.getpid()}-{_Rig._seq}"
            bus, dev, _ = open_lockstep_pair(p, f"virtual:channel={ch}")
            ax = axis_from_profile(p, bus, name=f"axis{i}")
            # the benchmark measures time, not freshness: an overrun must not fault the axis
            # (a faulted axis would skip the controller and flatter the figures)
            ax.max_age = {k: 3600.0 for k in ax.max_age}
            ax.__post_init__()
            self.channels.append(ch)
            self.buses.append(bus)
            self.devs.append(dev)
            self.axes.append(ax)

    def device_step(self, _next_deadline=None) -> None:
        now = time.monotonic()
        for d in self.devs:
            d.read_commands(now)
            d.write_sensors(self.values, now)

    def sniff(self) -> tuple[list, list]:
        """The frames of one cycle of axis 0: (sensor frames, command frames)."""
        import can

        spy = can.Bus(interface="virtual", channel=self.channels[0])
        try:
            now = time.monotonic()
            self.devs[0].write_sensors(self.values, now)
            sensors = _drain(spy)
            self.buses[0].read(now)
            self.buses[0].write(dict(self.profile.control.safe_command), now)
            commands = _drain(spy)
            self.devs[0].read_commands(now)
        finally:
            spy.shutdown()
        return sensors, commands

    def close(self) -> None:
        for b in self.buses + self.devs:
            try:
                b.close()
            except Exception:
                pass


def _drain(bus) -> list:
    out = []
    while True:
        m = bus.recv(timeout=0)
        if m is None:
            return out
        out.append(m)


def _paced(rate: float, seconds: float, spin_s: float, body=None, idle=None):
    """A bare sleep-and-spin loop on absolute deadlines; returns (wake latencies, body times)."""
    period = 1.0 / rate
    now = time.monotonic
    n = max(1, int(seconds * rate))
    wake = np.empty(n)
    cost = np.empty(n)
    start = now() + 0.001
    k = 0
    for i in range(n):
        deadline = start + k * period
        t = now()
        if deadline - t > spin_s:
            time.sleep(deadline - t - spin_s)
        while now() < deadline:
            pass
        w = now()
        wake[i] = w - deadline
        if body is not None:
            body()
            cost[i] = now() - w
        else:
            cost[i] = 0.0
        if idle is not None:
            idle()
        k += 1
        end = now()
        nxt = start + k * period
        if end > nxt:  # skip like the loop, so both see the same deadlines
            k += int((end - nxt) // period) + 1
    return wake, cost


def _spin(rate: float) -> float:
    return min(200e-6, 0.25 / rate)


def _run_loop(rig: _Rig, rate: float, seconds: float, gc_mode: str = "idle"):
    from grc_hil.runtime.handoff import RingSink
    from grc_hil.runtime.loop import Loop, LoopConfig
    from grc_hil.runtime.rt import GCControl

    n = max(1, int(seconds * rate))

    class Discard(RingSink):  # the loop's hand-off with a consumer that does nothing
        def _handle(self, batch):
            pass

        def close(self):
            self._join(timeout=None)

    sink = Discard(1 << 16, name="bench-sink", mode="gated")
    sink._start_thread()
    rig.device_step()
    loop = Loop(
        rig.axes,
        LoopConfig(
            rate_hz=rate,
            spin_s=_spin(rate),
            stats_window=n + 16,
            status_interval_s=3600.0,
            start_delay_s=0.001,
        ),
        sinks=[sink],
        gc=GCControl(gc_mode),
        idle_hooks=[rig.device_step],
    )
    loop.run(max_cycles=n)
    return loop


def measure_axes(n: int, rate: float, seconds: float, profile: str, rounds: int = 8) -> dict:
    """Cycle cost of the loop with n axes vs raw python-can I/O of the same frames, measured
    in alternating rounds so both see the same machine."""
    import can

    rig = _Rig(n, profile)
    pairs = []
    try:
        sensor_frames, command_frames = rig.sniff()
        # raw python-can: the same frames per axis, each axis on its own channel
        for i in range(n):
            ch = f"bench-raw-{os.getpid()}-{i}-{time.monotonic_ns()}"
            pairs.append((can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)))

        def device():
            for _ctl, dev in pairs:
                while dev.recv(timeout=0) is not None:
                    pass
                for m in sensor_frames:
                    dev.send(m)

        def io():
            for ctl, _ in pairs:
                while ctl.recv(timeout=0) is not None:
                    pass
                for m in command_frames:
                    ctl.send(m)

        _run_loop(rig, rate, min(0.3, seconds))  # warm-up (imports, caches)
        device()
        _paced(rate, min(0.3, seconds), _spin(rate), io, device)
        totals, raws, overruns, states = [], [], 0, set()
        for _ in range(rounds):
            loop = _run_loop(rig, rate, seconds / rounds)
            totals.append(loop.timing.total.window_values())
            overruns += loop.timing.overruns
            states |= set(loop.summary()["states"].values())
            device()
            raws.append(_paced(rate, seconds / rounds, _spin(rate), io, device)[1])
    finally:
        rig.close()
        for x, y in pairs:
            x.shutdown()
            y.shutdown()
    cyc, raw = _pcts(np.concatenate(totals)), _pcts(np.concatenate(raws))
    return {
        "n": n,
        "cycle_p50_us": round(cyc["p50"], 1),
        "cycle_p99_us": round(cyc["p99"], 1),
        "cycle_max_us": round(cyc["max"], 1),
        "raw_io_p50_us": round(raw["p50"], 1),
        "raw_io_p99_us": round(raw["p99"], 1),
        "cost_ratio": round(cyc["p50"] / raw["p50"], 2) if raw["p50"] > 0 else None,
        "frames_in_per_cycle": n * len(sensor_frames),
        "frames_out_per_cycle": n * len(command_frames),
        "frame_bytes": sorted({len(m.data) for m in sensor_frames + command_frames}),
        "cycles": int(cyc["n"]),
        "overruns": overruns,
        "axis_states": sorted(states),
    }


LADDER = (250, 500, 1000, 2000, 4000, 8000, 16000, 32000)


def max_rate(
    n: int, profile: str, seconds: float, tolerance: float, ladder=LADDER, attempts: int = 3
) -> tuple[float | None, list]:
    """Highest ladder rate whose overruns stay within `tolerance` of the deadlines in at
    least one of `attempts` runs (a run spoiled by another process' burst is retried; a rate
    the loop cannot carry fails every time)."""
    rig = _Rig(n, profile)
    tried = []
    best = None
    try:
        _run_loop(rig, ladder[0], 0.2)
        for rate in ladder:
            ok = False
            for _ in range(attempts):
                loop = _run_loop(rig, rate, seconds)
                t = loop.timing
                frac = t.overruns / max(1, t.cycles + t.missed)
                tried.append(
                    {"rate_hz": rate, "cycles": t.cycles, "overruns": t.overruns, "missed": t.missed}
                )
                if frac <= tolerance:
                    ok = True
                    break
            if not ok:
                break
            best = rate
    finally:
        rig.close()
    return best, tried


def measure_wake(rate: float, seconds: float, rounds: int, profile: str) -> dict:
    """Loop (one axis) vs bare sleep-and-spin wake-up latency, interleaved."""
    rig = _Rig(1, profile)
    loop_w, bare_w = [], []
    try:
        _run_loop(rig, rate, 0.2)
        for _ in range(rounds):
            w, _ = _paced(rate, seconds / rounds, _spin(rate))
            bare_w.append(w)
            loop = _run_loop(rig, rate, seconds / rounds)
            loop_w.append(loop.timing.wake.window_values())
    finally:
        rig.close()
    lw, bw = _pcts(np.concatenate(loop_w)), _pcts(np.concatenate(bare_w))
    return {
        "wake_p50_us": round(lw["p50"], 1),
        "wake_p90_us": round(lw["p90"], 1),
        "wake_p99_us": round(lw["p99"], 1),
        "bare_wake_p90_us": round(bw["p90"], 1),
        "wake_late_fraction": round(lw["late_50us"], 4),
        "bare_wake_late_fraction": round(bw["late_50us"], 4),
        "wake_max_us": round(lw["max"], 1),
        "bare_wake_p50_us": round(bw["p50"], 1),
        "bare_wake_p99_us": round(bw["p99"], 1),
        "bare_wake_max_us": round(bw["max"], 1),
        "wake_p99_ratio": round(lw["p99"] / bw["p99"], 2) if bw["p99"] > 0 else None,
        "wake_rounds": rounds,
        "wake_samples": lw["n"],
    }


def run_bench(
    axes=AXES,
    rate: float = 1000.0,
    seconds: float = 2.0,
    rate_seconds: float = 0.5,
    rounds: int = 20,
    profile: str = "universal_motor_eda",
    overrun_tolerance: float = 0.01,
    progress=None,
) -> dict:
    """The figures; `progress(steps, note)` after each axis count and after the wake-up
    measurement (len(axes) + 1 steps)."""
    import logging

    # overrun warnings would go to stderr for every ladder step; the figures carry the counts
    logging.getLogger("grc_hil.runtime.loop").setLevel(logging.ERROR)
    out = {
        "profile": profile,
        "bus": "python-can virtual (CAN driver + DBC)",
        "rate_hz": rate,
        "seconds": seconds,
        "overrun_tolerance": overrun_tolerance,
        "spin_us": _spin(rate) * 1e6,
        "load_avg_1min": os.getloadavg()[0],
        "python": sys.version.split()[0],
        "axes": [],
    }
    for n in axes:
        row = measure_axes(n, rate, seconds, profile, rounds=max(1, rounds // 2))
        row["max_rate_hz"], row["rate_ladder"] = max_rate(n, profile, rate_seconds, overrun_tolerance)
        out["axes"].append(row)
        if progress:
            progress(1, f"loop with {n} axes")
    out.update(measure_wake(rate, seconds, rounds, profile))
    if progress:
        progress(1, "wake-up latency")
    return out


def table(res: dict) -> str:
    lines = [
        f"loop benchmark: {res['profile']} on {res['bus']}, {res['rate_hz']:g} Hz, "
        f"{res['seconds']:g} s per figure (load {res['load_avg_1min']:.1f})",
        f"{'axes':>4} {'cycle p50':>10} {'cycle p99':>10} {'raw I/O p50':>12} {'ratio':>6} {'max rate':>9}",
    ]
    for r in res["axes"]:
        mr = f"{r['max_rate_hz']:g} Hz" if r["max_rate_hz"] else "-"
        lines.append(
            f"{r['n']:>4} {r['cycle_p50_us']:>8.1f}µs {r['cycle_p99_us']:>8.1f}µs "
            f"{r['raw_io_p50_us']:>10.1f}µs {r['cost_ratio']:>5.2f}x {mr:>9}"
        )
    lines.append(
        f"wake-up latency: loop p50/p99/max {res['wake_p50_us']:.1f}/"
        f"{res['wake_p99_us']:.1f}/{res['wake_max_us']:.0f} µs, bare sleep-and-spin "
        f"{res['bare_wake_p50_us']:.1f}/{res['bare_wake_p99_us']:.1f}/"
        f"{res['bare_wake_max_us']:.0f} µs, p99 ratio {res['wake_p99_ratio']:.2f}; "
        f"woken > 50 µs late: loop {res['wake_late_fraction'] * 100:.1f} %, bare "
        f"{res['bare_wake_late_fraction'] * 100:.1f} %"
    )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--axes", default="1,2,4,8")
    ap.add_argument("--profile", default="universal_motor_eda")
    ap.add_argument(
        "--tolerance",
        type=float,
        default=0.01,
        help="max_rate: largest fraction of deadlines that may overrun (default 0.01)",
    )
    ap.add_argument("--quick", action="store_true", help="short runs")
    ap.add_argument(
        "--fifo",
        type=int,
        metavar="PRIO",
        default=None,
        help="run the benchmark under SCHED_FIFO with this priority (needs "
        "CAP_SYS_NICE); default: the normal scheduler",
    )
    a = ap.parse_args(argv)
    if a.fifo is not None:
        from grc_hil.runtime.rt import RTConfig, RTError, apply

        try:
            apply(RTConfig(policy="fifo", priority=a.fifo, required=True))
        except RTError as exc:
            print(f"bench_loop: error: {exc}", file=sys.stderr)
            return 2
    try:
        axes = tuple(int(x) for x in a.axes.split(","))
        if not axes or min(axes) < 1:
            raise ValueError
    except ValueError:
        print(
            f"bench_loop: error: --axes must be a comma-separated list of counts >= 1, got {a.axes!r}",
            file=sys.stderr,
        )
        return 2
    kw = dict(axes=axes, rate=a.rate, seconds=a.seconds, profile=a.profile, overrun_tolerance=a.tolerance)
    if a.quick:
        kw.update(seconds=0.5, rate_seconds=0.25, rounds=4)
    res = run_bench(**kw)
    res["scheduler"] = f"SCHED_FIFO {a.fifo}" if a.fifo is not None else "SCHED_OTHER"
    print(json.dumps(res) if a.json else table(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
