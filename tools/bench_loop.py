#!/usr/bin/env python3
"""Loop benchmark (the loop section of `grc-hil bench`): what the daemon costs on top of the
bus I/O it has to do anyway, what a hand-written loop doing the same work costs, and what the
loop adds to the operating system's wake-up latency.

For 1, 2, 4, 8, 12 and 16 axes of a shipped profile (GRC, the state mapping, the CAN driver
with its DBC, on python-can's `virtual` bus, one channel per axis), in alternating rounds of
the same run (8 rounds):

* the full cycle (read → update → write → publish, from the loop's own stage timing) p50/p99;
* raw I/O: python-can `recv(timeout=0)` until empty + `send`, of exactly the frames the
  drivers send in one cycle (sniffed, re-made as the drivers make them: `bytes` payloads),
  paced at the same rate. `cost_ratio` = cycle p50 / raw p50;
* the ceiling (`Ceiling`): the same I/O plus the layouts, the state mapping, GRC and the
  limit written out inline: what a hand-written Python program doing this one job costs.
  `ceiling_ratio` = cycle p50 / ceiling p50. Its commands are checked against the loop's on
  the same frames (`ceiling_check`: largest difference, V);
* the highest rate on a doubling ladder (250 Hz …) that runs with overruns in at most
  `overrun_tolerance` of the deadlines (1 % by default) in one of three tries. A loop that
  cannot carry a rate overruns in most of its cycles; on a shared machine a burst of other
  load (or hypervisor steal time) causes isolated overruns that are not the loop's cost.

Scale (`scale`): the cost per cycle as fixed + per-axis part (least-squares fit over the axis
counts above), and the loop alone at 250 Hz … 5 kHz with 1, 4 and 16 axes, one run each,
with the fraction of deadlines that overran.

Wake-up latency (actual wake − deadline) of the loop with one axis against a bare
sleep-and-spin loop with the same period and spin window and, when rt-tests is installed, a
bare `cyclictest --laptop` at the same period, interleaved in rounds in the same run (20
rounds by default); `wake_p99_ratio` = loop p99 / bare p99 over all rounds.

The emulated device side (sending the sensor frames, draining the commands) runs in the loop
thread between cycles, outside the timed cycle, in the loop and in both baselines; it
does take idle time, so `max_rate_hz` is a conservative figure.

    python tools/bench_loop.py [--json] [--seconds S] [--rate HZ] [--axes 1,2,4,8,12,16]
                               [--fifo PRIO] [--dma-latency US] [--quick]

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

AXES = (1, 2, 4, 8, 12, 16)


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
        # synthetic sensor frames, not a plant that follows: the program as written, from
        # t = 0, as the ceiling runs it (no approach from wherever the frames say x1 is)
        p.reference.start = "program"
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
        """The frames of one cycle of axis 0, as the drivers send them: (sensor frames,
        command frames)."""
        import can

        spy = can.Bus(interface="virtual", channel=self.channels[0])
        try:
            now = time.monotonic()
            self.devs[0].write_sensors(self.values, now)
            sensors = [_as_sent(m) for m in _drain(spy)]
            self.buses[0].read(now)
            self.buses[0].write(dict(self.profile.control.safe_command), now)
            commands = [_as_sent(m) for m in _drain(spy)]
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


def _as_sent(m):
    """The frame as the driver sends it: a Message refilled with immutable ``bytes`` (what
    python-can hands to a receiver is a copy whose data is a ``bytearray``, which the virtual
    bus deep-copies at two to three times the cost)."""
    import can

    f = can.Message(
        arbitration_id=m.arbitration_id,
        is_extended_id=m.is_extended_id,
        is_fd=m.is_fd,
        bitrate_switch=m.bitrate_switch,
        check=False,
    )
    f.data = bytes(m.data)
    f.dlc = len(f.data)
    return f


def _layout(db, name: str):
    """(message, signal) of a DBC signal, for a hand-written codec."""
    for m in db.messages:
        for s in m.signals:
            if s.name == name:
                return m, s
    raise KeyError(name)


class Ceiling:
    """The hand-written ceiling of one axis: python-can ``recv``/``send`` of the same frames,
    the layouts as shifts and masks, the E2E CRC-8 of the DBC's ``*_crc`` signals (checked on
    receive, written on send, with the driver's table), the state mapping, GRC (eqs. 20–22)
    and the limit written out inline; no counters, safety, timing or telemetry. Constants
    come from the DBC and the profile at set-up; nothing per cycle. Direct and difference
    states, chained GRC only (the loop benchmark's profiles).
    """

    def __init__(self, profile, ctl):
        import can

        from grc_hil.bus.can import CRC8_INIT, CRC8_TABLE, crc8_update, load_dbc
        from grc_hil.bus.spec import device_files, parse_spec

        def crc_of(m):
            """(byte index, seed over the little-endian ID) of a message's CRC, or None."""
            c = [x for x in m.signals if x.name.endswith("_crc")]
            if not c:
                return None
            return c[0].start // 8, crc8_update(CRC8_INIT, m.frame_id.to_bytes(4, "little"))

        self.table = CRC8_TABLE

        spec = profile.control
        self.ctl = ctl
        self.ref = profile.reference.sample
        db = load_dbc(device_files(spec.kind, parse_spec("virtual"), "bench")["dbc"])
        names = list(spec.signals_used)
        self.vals = [0.0] * len(names)
        rx: dict[int, list] = {}
        for i, n in enumerate(names):
            m, s = _layout(db, n)
            sign = 1 << (s.length - 1) if s.is_signed else 0
            rx.setdefault(m.frame_id, []).append(
                (i, s.start, (1 << s.length) - 1, sign, float(s.scale), float(s.offset))
            )
        self.rx = {k: tuple(v) for k, v in rx.items()}
        self.rx_crc = {m.frame_id: crc_of(m) for m in db.messages if m.frame_id in rx}
        self.states = []
        for st in spec.states:
            src = st.signal.sources
            if st.signal.kind == "direct":
                self.states.append((names.index(src[0]), -1, st.scale, st.offset))
            elif st.signal.kind == "difference":
                self.states.append((names.index(src[0]), names.index(src[1]), st.scale, st.offset))
            else:
                raise ValueError(f"the ceiling has no {st.signal.kind} state")
        laws = spec.controls
        dt = 1.0 / spec.rate_hz
        self.hk = [0.5 * c.k for c in laws]
        self.he = [0.5 * c.eps for c in laws]
        self.lo = [c.u_min for c in laws]
        self.hi = [c.u_max for c in laws]
        self.decay, self.gain = [], []
        for c in laws:
            a = c.gamma * c.delta
            d = math.exp(-a * dt) if a > 0 else 1.0
            self.decay.append(d)
            self.gain.append(0.5 * c.eps * c.gamma * (1.0 - d) / a if a > 0 else 0.5 * c.eps * c.gamma * dt)
        self.desired = [s.desired for s in spec.states]
        self.chi0 = [c.chi_hat0 for c in laws]
        self.chi = list(self.chi0)
        (v,) = spec.real_inputs  # one real input: the benchmark's profiles
        self.v = v
        (self.neutral,) = spec.command_neutral
        ((self.u_min, self.u_max),) = spec.command_limits
        m, s = _layout(db, spec.commands[0])
        _, c = _layout(db, next(x.name for x in m.signals if x.name.endswith("_counter")))
        self.cmd_field = (s.start, (1 << s.length) - 1, float(s.scale), float(s.offset))
        lim = 1 << (s.length - 1) if s.is_signed else 0
        self.cmd_raw = (-lim, lim - 1) if s.is_signed else (0, (1 << s.length) - 1)
        self.counter_field = (c.start, (1 << c.length) - 1)
        self.tx_crc = crc_of(m)
        self.length = m.length
        self.frame = can.Message(arbitration_id=m.frame_id, is_extended_id=False, check=False)
        self.counter = 0
        self.u = 0.0

    def reset(self) -> None:
        self.chi = list(self.chi0)

    def cycle(self, t: float) -> float:
        """One cycle at control time t: drain, decode, GRC, limit, encode, send; the command."""
        recv = self.ctl.recv
        vals, rx, table = self.vals, self.rx, self.table
        while True:
            m = recv(timeout=0)
            if m is None:
                break
            fields = rx.get(m.arbitration_id)
            if fields is None:
                continue
            data = m.data
            crc = self.rx_crc[m.arbitration_id]
            if crc is not None:
                cb, c = crc
                for j, b in enumerate(data):
                    if j != cb:
                        c = table[c ^ b]
                if data[cb] != c ^ 0xFF:
                    continue
            raw = int.from_bytes(data, "little")
            for i, start, mask, sign, scale, offset in fields:
                r = (raw >> start) & mask
                if r & sign:
                    r -= sign << 1
                vals[i] = r * scale + offset
        x = [sc * ((vals[a] if b < 0 else vals[a] - vals[b]) - off) for a, b, sc, off in self.states]
        xd, xd_dot, _ = self.ref(t)
        hk, he, lo, hi, chi = self.hk, self.he, self.lo, self.hi, self.chi
        n = len(x)
        z = [0.0] * n
        us = [0.0] * n
        z[0] = z1 = x[0] - xd
        u = -(hk[0] + he[0] * chi[0]) * z1
        us[0] = u0s = lo[0] if u < lo[0] else hi[0] if u > hi[0] else u
        z[1] = z2 = x[1] - xd_dot - u0s
        u = -(hk[1] + he[1] * chi[1]) * z2 - z1
        us[1] = lo[1] if u < lo[1] else hi[1] if u > hi[1] else u
        for j in range(2, n):
            d = self.desired[j]
            z[j] = zj = x[j] - (us[d] if type(d) is int else d)
            u = -(hk[j] + he[j] * chi[j]) * zj
            us[j] = lo[j] if u < lo[j] else hi[j] if u > hi[j] else u
        for j in range(n):
            chi[j] = chi[j] * self.decay[j] + self.gain[j] * z[j] * z[j]
        u = us[self.v] + self.neutral
        u = self.u_min if u < self.u_min else self.u_max if u > self.u_max else u
        self.u = u
        start, mask, scale, offset = self.cmd_field
        r = round((u - offset) / scale)
        rmin, rmax = self.cmd_raw
        r = rmin if r < rmin else rmax if r > rmax else r
        cstart, cmask = self.counter_field
        acc = ((r & mask) << start) | ((self.counter & cmask) << cstart)
        self.counter += 1
        payload = acc.to_bytes(self.length, "little")
        if self.tx_crc is not None:
            cb, c = self.tx_crc
            for j, b in enumerate(payload):
                if j != cb:
                    c = table[c ^ b]
            payload = payload[:cb] + bytes((c ^ 0xFF,)) + payload[cb + 1 :]
        f = self.frame
        f.data = payload
        f.dlc = self.length
        self.ctl.send(f)
        return u


def ceiling_matches_daemon(profile_name: str = "universal_motor_eda", cycles: int = 1500) -> dict:
    """The ceiling's commands against the daemon's on the same sensor frames, cycle by cycle,
    from the cycle the daemon's axis enters RUNNING (its control time 0): the largest
    difference in the command's unit (V), and of the adaptive gains χ̂ (eq. 22). Sensors
    move (a sine on every signal) so the gains and the saturations are exercised; 1500
    cycles reach into the reference's motion."""
    import can

    from grc_hil.bus import open_bus
    from grc_hil.runtime.clock import FakeClock
    from grc_hil.runtime.loop import Loop, LoopConfig
    from grc_hil.runtime.safety import AxisState

    rig = _Rig(1, profile_name)
    p = rig.profile
    ch = f"bench-ceiling-{os.getpid()}-{time.monotonic_ns()}"
    cdev = open_bus(f"virtual:channel={ch}", p.control.kind, "device")
    ctl = can.Bus(interface="virtual", channel=ch)
    ceiling = Ceiling(p, ctl)
    base = dict(rig.values)
    clock = FakeClock()
    period = 1.0 / p.control.rate_hz
    state = {"k": 0, "k0": None}
    pairs: list[tuple[float, float, float]] = []
    chi_diff: list[float] = []

    def values(k):
        return {n: v + 0.5 * (1 + abs(v)) * math.sin(0.01 * k + i) for i, (n, v) in enumerate(base.items())}

    def hook(_next_deadline):
        k = state["k"]
        now = clock.now()
        u_daemon = rig.devs[0].read_commands(now)[p.control.commands[0]].value
        if loop.axis_state("axis0") is AxisState.RUNNING:
            if state["k0"] is None:
                state["k0"] = k
            cdev.write_sensors(values(k), now)
            u_ceiling = ceiling.cycle((k - state["k0"]) * period)
            sent = cdev.read_commands(now)[p.control.commands[0]].value
            pairs.append((u_daemon, u_ceiling, sent))
            chi = rig.axes[0].controller.diagnostics()["chi_hat"]
            chi_diff.append(max(abs(a - b) for a, b in zip(chi, ceiling.chi)))
        state["k"] = k + 1
        rig.devs[0].write_sensors(values(k + 1), now)

    try:
        rig.devs[0].write_sensors(values(0), clock.now())
        loop = Loop(
            rig.axes, LoopConfig(rate_hz=p.control.rate_hz, spin_s=0.0), clock=clock, idle_hooks=[hook]
        )
        loop.run(max_cycles=cycles)
    finally:
        rig.close()
        cdev.close()
        ctl.shutdown()
    diffs = [abs(d - s) for d, _, s in pairs]
    return {
        "cycles_compared": len(pairs),
        "commands_max_diff": max(diffs) if diffs else math.nan,
        "chi_hat_max_diff": max(chi_diff) if chi_diff else math.nan,
        "command_span": (min(d for d, _, _ in pairs), max(d for d, _, _ in pairs)) if pairs else None,
        "unit": "V",
    }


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
    """Cycle cost of the loop with n axes against two baselines on the same frames, measured
    in alternating rounds so all three see the same machine:

    * raw I/O: python-can ``recv(timeout=0)`` until empty and ``send`` of the frames one
      cycle of the drivers moves, as the drivers send them (``bytes`` payloads);
    * the hand-written ceiling (`Ceiling`): the same I/O plus the layouts, the state mapping,
      GRC and the limit inline.

    Per cycle the loop also reads, checks, times and publishes; its stage times show where.
    """
    import can

    rig = _Rig(n, profile)
    pairs, ceilings = [], []
    try:
        sensor_frames, command_frames = rig.sniff()
        # raw python-can: the same frames per axis, each axis on its own channel
        for i in range(n):
            ch = f"bench-raw-{os.getpid()}-{i}-{time.monotonic_ns()}"
            pairs.append((can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)))
        ceilings = [Ceiling(rig.profile, ctl) for ctl, _ in pairs]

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

        k_ceiling = [0]
        dt = 1.0 / rate

        def ceiling():
            t = k_ceiling[0] * dt
            k_ceiling[0] += 1
            for c in ceilings:
                c.cycle(t)

        _run_loop(rig, rate, min(0.3, seconds))  # warm-up (imports, caches)
        device()
        _paced(rate, min(0.3, seconds), _spin(rate), io, device)
        _paced(rate, min(0.3, seconds), _spin(rate), ceiling, device)
        totals, stages, raws, ceils, overruns, states = [], [], [], [], 0, set()
        for _ in range(rounds):
            loop = _run_loop(rig, rate, seconds / rounds)
            t = loop.timing
            totals.append(t.total.window_values())
            stages.append([getattr(t, s).window_values() for s in ("read", "update", "write", "publish")])
            overruns += t.overruns
            states |= set(loop.summary()["states"].values())
            device()
            raws.append(_paced(rate, seconds / rounds, _spin(rate), io, device)[1])
            device()
            ceils.append(_paced(rate, seconds / rounds, _spin(rate), ceiling, device)[1])
    finally:
        rig.close()
        for x, y in pairs:
            x.shutdown()
            y.shutdown()
    cyc, raw = _pcts(np.concatenate(totals)), _pcts(np.concatenate(raws))
    ceil = _pcts(np.concatenate(ceils))
    stage_p50 = {
        s: round(_pcts(np.concatenate([r[j] for r in stages]))["p50"], 1)
        for j, s in enumerate(("read", "update", "write", "publish"))
    }
    ratio = lambda a, b: round(a / b, 2) if b > 0 else None
    return {
        "n": n,
        "cycle_p50_us": round(cyc["p50"], 1),
        "cycle_p99_us": round(cyc["p99"], 1),
        "cycle_max_us": round(cyc["max"], 1),
        "stage_p50_us": stage_p50,
        "raw_io_p50_us": round(raw["p50"], 1),
        "raw_io_p99_us": round(raw["p99"], 1),
        "cost_ratio": ratio(cyc["p50"], raw["p50"]),
        "ceiling_p50_us": round(ceil["p50"], 1),
        "ceiling_p99_us": round(ceil["p99"], 1),
        "ceiling_ratio": ratio(cyc["p50"], ceil["p50"]),
        "ceiling_over_raw": ratio(ceil["p50"], raw["p50"]),
        "frames_in_per_cycle": n * len(sensor_frames),
        "frames_out_per_cycle": n * len(command_frames),
        "frame_bytes": sorted({len(m.data) for m in sensor_frames + command_frames}),
        "frame_data_types": sorted({type(m.data).__name__ for m in sensor_frames + command_frames}),
        "cycles": int(cyc["n"]),
        "overruns": overruns,
        "axis_states": sorted(states),
    }


LADDER = (250, 500, 1000, 2000, 4000, 8000)  # doubling, within loop.rate_hz's limit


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


def _fit(points) -> dict:
    """Least-squares cycle = fixed + per_axis · n over (n, µs) points."""
    n = np.array([p[0] for p in points], dtype=float)
    y = np.array([p[1] for p in points], dtype=float)
    if len(points) < 2 or np.ptp(n) == 0:
        return {"fixed_us": None, "per_axis_us": None, "points": len(points)}
    slope, icpt = np.polyfit(n, y, 1)
    resid = y - (icpt + slope * n)
    return {
        "fixed_us": round(float(icpt), 1),
        "per_axis_us": round(float(slope), 1),
        "max_residual_us": round(float(np.abs(resid).max()), 1),
        "points": len(points),
    }


SCALE_RATES = (250, 500, 1000, 2000, 4000, 5000)
SCALE_AXES = (1, 4, 16)


def measure_scale(profile: str, seconds: float, rates=SCALE_RATES, axes=SCALE_AXES, progress=None) -> dict:
    """The loop alone (no baselines) for every rate × axis count, one run each after a
    warm-up: cycle p50/p99, the fraction of deadlines that overran, and per rate the fit
    cycle = fixed + per_axis · n. ``overrun_fraction``: cycles that ended after the next
    deadline, of those run; ``missed_fraction``: deadlines skipped, of all deadlines. A run
    that cannot keep up still measures its cycles."""
    rows = []
    rigs = {n: _Rig(n, profile) for n in axes}
    try:
        for rig in rigs.values():
            _run_loop(rig, rates[0], 0.1)
        for rate in rates:
            pts = []
            for n in axes:
                loop = _run_loop(rigs[n], rate, seconds)
                t = loop.timing
                c = _pcts(t.total.window_values())
                rows.append(
                    {
                        "rate_hz": rate,
                        "n": n,
                        "cycle_p50_us": round(c["p50"], 1),
                        "cycle_p99_us": round(c["p99"], 1),
                        "per_axis_p50_us": round(c["p50"] / n, 1),
                        "overrun_fraction": round(t.overruns / max(1, t.cycles), 4),
                        "missed_fraction": round(t.missed / max(1, t.cycles + t.missed), 4),
                        "cycles": t.cycles,
                    }
                )
                pts.append((n, c["p50"]))
            rows.append({"rate_hz": rate, "fit": _fit(pts)})
            if progress:
                progress(0, f"scale at {rate} Hz")
    finally:
        for rig in rigs.values():
            rig.close()
    return {
        "axes": list(axes),
        "rates_hz": list(rates),
        "seconds_per_run": seconds,
        "runs": [r for r in rows if "fit" not in r],
        "fits": {str(r["rate_hz"]): r["fit"] for r in rows if "fit" in r},
    }


def _cyclictest(rate: float, seconds: float, prio: int | None) -> dict | None:
    """One bare `cyclictest` run (rt-tests) at the loop's period: {latency µs: count},
    overflows, or None when it is not installed. ``--laptop``: it leaves /dev/cpu_dma_latency
    alone, as the loop does unless asked (the bench holds it with --dma-latency)."""
    import json as _json
    import shutil
    import subprocess
    import tempfile

    exe = shutil.which("cyclictest")
    if exe is None:
        return None
    loops = max(1, int(seconds * rate))
    with tempfile.TemporaryDirectory() as d:
        js = os.path.join(d, "c.json")
        cmd = [exe, "-q", "-t", "1", "-i", str(max(1, round(1e6 / rate))), "-l", str(loops)]
        cmd += ["-h", "100000", f"--histfile={os.path.join(d, 'h.txt')}", f"--json={js}", "--laptop"]
        if prio:
            cmd += ["-p", str(prio)]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds + 30)
        if r.returncode != 0 or not os.path.exists(js):
            return {"error": (r.stderr or r.stdout).strip().splitlines()[-1:] or ["failed"]}
        with open(js) as f:
            th = _json.load(f)["thread"]["0"]
    hist = {int(k): int(v) for k, v in th.get("histogram", {}).items()}
    return {"hist": hist, "cycles": int(th.get("cycles", sum(hist.values()))), "max": th.get("max")}


def _hist_pcts(hist: dict, total: int, maxv) -> dict:
    """p50/p99 (µs) from a {µs: count} histogram of `total` samples; a percentile among
    the overflows (above the last bin) is the maximum."""
    out = {}
    keys = sorted(hist)
    top = float(maxv) if maxv is not None else (float(keys[-1]) if keys else math.nan)
    for name, q in (("p50", 0.50), ("p99", 0.99)):
        need, acc, val = q * total, 0, top
        for k in keys:
            acc += hist[k]
            if acc >= need:
                val = float(k)
                break
        out[name] = val
    out["max"] = top
    out["n"] = total
    return out


def measure_wake(rate: float, seconds: float, rounds: int, profile: str, fifo: int | None = None) -> dict:
    """Loop (one axis) vs bare sleep-and-spin wake-up latency and, when rt-tests is
    installed, a bare `cyclictest` (clock_nanosleep, no spin) at the same period, all three
    interleaved in rounds."""
    rig = _Rig(1, profile)
    loop_w, bare_w = [], []
    ct_hist: dict[int, int] = {}
    ct_cycles, ct_max, ct_error = 0, None, None
    have_ct = True
    try:
        _run_loop(rig, rate, 0.2)
        for _ in range(rounds):
            w, _ = _paced(rate, seconds / rounds, _spin(rate))
            bare_w.append(w)
            loop = _run_loop(rig, rate, seconds / rounds)
            loop_w.append(loop.timing.wake.window_values())
            if have_ct and ct_error is None:
                ct = _cyclictest(rate, seconds / rounds, fifo)
                if ct is None:
                    have_ct = False
                elif "error" in ct:
                    ct_error = ct["error"]
                else:
                    for k, v in ct["hist"].items():
                        ct_hist[k] = ct_hist.get(k, 0) + v
                    ct_cycles += ct["cycles"]
                    if ct["max"] is not None:
                        ct_max = max(ct_max or 0, ct["max"])
    finally:
        rig.close()
    lw, bw = _pcts(np.concatenate(loop_w)), _pcts(np.concatenate(bare_w))
    out = {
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
    if not have_ct:
        out["cyclictest"] = {"available": False, "note": "rt-tests not installed"}
    elif ct_error is not None:
        out["cyclictest"] = {"available": True, "error": " ".join(ct_error)}
    else:
        c = _hist_pcts(ct_hist, ct_cycles, ct_max)
        out["cyclictest"] = {
            "available": True,
            "wake_p50_us": c["p50"],
            "wake_p99_us": c["p99"],
            "wake_max_us": c["max"],
            "samples": c["n"],
            "rounds": rounds,
            "loop_wake_p99_ratio": round(lw["p99"] / c["p99"], 2) if c["p99"] > 0 else None,
        }
    return out


def run_bench(
    axes=AXES,
    rate: float = 1000.0,
    seconds: float = 2.0,
    rate_seconds: float = 0.5,
    rounds: int = 20,
    profile: str = "universal_motor_eda",
    overrun_tolerance: float = 0.01,
    progress=None,
    scale_seconds: float = 0.5,
    scale_rates=SCALE_RATES,
    scale_axes=SCALE_AXES,
    fifo: int | None = None,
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
        "baselines": {
            "raw_io": "python-can recv(timeout=0) until empty + send of the frames the drivers "
            "send in one cycle (bytes payloads), paced at the same rate",
            "ceiling": "the same I/O plus hand-written decode, state mapping, GRC (eqs. 20-22) "
            "and limit inline; commands checked equal to the loop's",
            "bare_wake": "a sleep-and-spin loop on the same deadlines, nothing else",
            "cyclictest": "rt-tests cyclictest --laptop at the same period (clock_nanosleep, no spin)",
        },
        "axes": [],
    }
    out["ceiling_check"] = ceiling_matches_daemon(profile)
    for n in axes:
        row = measure_axes(n, rate, seconds, profile, rounds=max(1, rounds // 2))
        row["max_rate_hz"], row["rate_ladder"] = max_rate(n, profile, rate_seconds, overrun_tolerance)
        out["axes"].append(row)
        if progress:
            progress(1, f"loop with {n} axes")
    one = out["axes"][0]
    out["ceiling"] = {
        "n": one["n"],
        "cycle_p50_us": one["ceiling_p50_us"],
        "ratio": one["ceiling_ratio"],
        "over_raw_io": one["ceiling_over_raw"],
        "commands_max_diff": out["ceiling_check"]["commands_max_diff"],
        "commands_unit": out["ceiling_check"]["unit"],
    }
    out["scale"] = {
        "at_rate_hz": rate,
        "per_axes": [
            {
                "n": r["n"],
                "cycle_p50_us": r["cycle_p50_us"],
                "per_axis_p50_us": round(r["cycle_p50_us"] / r["n"], 1),
                "overrun_fraction": round(r["overruns"] / max(1, r["cycles"]), 4),
            }
            for r in out["axes"]
        ],
        "fit": _fit([(r["n"], r["cycle_p50_us"]) for r in out["axes"]]),
        "rates": measure_scale(profile, scale_seconds, scale_rates, scale_axes),
    }
    out.update(measure_wake(rate, seconds, rounds, profile, fifo))
    if progress:
        progress(1, "wake-up latency")
    return out


def table(res: dict) -> str:
    lines = [
        f"loop benchmark: {res['profile']} on {res['bus']}, {res['rate_hz']:g} Hz, "
        f"{res['seconds']:g} s per figure (load {res['load_avg_1min']:.1f})",
        "baselines: raw I/O = python-can recv+send of the drivers' frames; ceiling = the same I/O "
        "+ inline decode, states, GRC, limit",
        f"{'axes':>4} {'cycle p50':>10} {'cycle p99':>10} {'raw I/O p50':>12} {'/raw':>6} "
        f"{'ceiling p50':>12} {'/ceiling':>9} {'max rate':>9}",
    ]
    for r in res["axes"]:
        mr = f"{r['max_rate_hz']:g} Hz" if r["max_rate_hz"] else "-"
        lines.append(
            f"{r['n']:>4} {r['cycle_p50_us']:>8.1f}µs {r['cycle_p99_us']:>8.1f}µs "
            f"{r['raw_io_p50_us']:>10.1f}µs {r['cost_ratio']:>5.2f}x "
            f"{r['ceiling_p50_us']:>10.1f}µs {r['ceiling_ratio']:>8.2f}x {mr:>9}"
        )
    cc = res["ceiling_check"]
    lines.append(
        f"ceiling commands vs the loop's over {cc['cycles_compared']} cycles: largest difference "
        f"{cc['commands_max_diff'] * 1e3:.3f} m{cc['unit']}"
    )
    f = res["scale"]["fit"]
    if f["fixed_us"] is not None:
        lines.append(
            f"cost at {res['rate_hz']:g} Hz: {f['fixed_us']:.1f} µs per cycle + "
            f"{f['per_axis_us']:.1f} µs per axis (fit over {f['points']} axis counts, largest "
            f"residual {f['max_residual_us']:.1f} µs)"
        )
    sc = res["scale"]["rates"]
    lines.append(
        f"{'rate':>7} " + " ".join(f"{f'{n} axes p50 / overruns':>24}" for n in sc["axes"]) + "   fit"
    )
    for rate in sc["rates_hz"]:
        cells = []
        for n in sc["axes"]:
            r = next(x for x in sc["runs"] if x["rate_hz"] == rate and x["n"] == n)
            cells.append(f"{r['cycle_p50_us']:>11.1f}µs / {r['overrun_fraction'] * 100:>6.2f} %")
        fit = sc["fits"][str(rate)]
        ft = f"{fit['fixed_us']:.1f} + {fit['per_axis_us']:.1f}·n µs" if fit["fixed_us"] is not None else "-"
        lines.append(f"{rate:>5g}Hz " + " ".join(f"{c:>24}" for c in cells) + f"   {ft}")
    lines.append(
        f"wake-up latency: loop p50/p99/max {res['wake_p50_us']:.1f}/"
        f"{res['wake_p99_us']:.1f}/{res['wake_max_us']:.0f} µs, bare sleep-and-spin "
        f"{res['bare_wake_p50_us']:.1f}/{res['bare_wake_p99_us']:.1f}/"
        f"{res['bare_wake_max_us']:.0f} µs, p99 ratio {res['wake_p99_ratio']:.2f}; "
        f"woken > 50 µs late: loop {res['wake_late_fraction'] * 100:.1f} %, bare "
        f"{res['bare_wake_late_fraction'] * 100:.1f} %"
    )
    ct = res.get("cyclictest", {})
    if ct.get("wake_p99_us") is not None:
        lines.append(
            f"cyclictest (same period, interleaved): p50/p99/max {ct['wake_p50_us']:.0f}/"
            f"{ct['wake_p99_us']:.0f}/{ct['wake_max_us']:.0f} µs; loop p99 / cyclictest p99 "
            f"{ct['loop_wake_p99_ratio']}"
        )
    elif ct:
        lines.append(f"cyclictest: {ct.get('note') or ct.get('error')}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--axes", default=",".join(str(n) for n in AXES))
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
    ap.add_argument(
        "--dma-latency",
        type=int,
        metavar="US",
        default=None,
        help="hold /dev/cpu_dma_latency at US µs for the whole benchmark, as "
        "realtime.cpu_dma_latency_us does for the daemon (0: idle CPUs wake fastest)",
    )
    a = ap.parse_args(argv)
    held = None
    if a.fifo is not None or a.dma_latency is not None:
        from grc_hil.runtime.rt import RTConfig, RTError, apply

        try:
            rt = RTConfig(policy="fifo" if a.fifo is not None else "other", priority=a.fifo or 0)
            rt.required = True
            if a.dma_latency is not None:
                rt.cpu_dma_latency_us = a.dma_latency
            held = apply(rt)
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
    kw = dict(
        axes=axes,
        rate=a.rate,
        seconds=a.seconds,
        profile=a.profile,
        overrun_tolerance=a.tolerance,
        fifo=a.fifo,
    )
    if a.quick:
        kw.update(seconds=0.5, rate_seconds=0.25, rounds=4, scale_seconds=0.2)
    res = run_bench(**kw)
    res["scheduler"] = f"SCHED_FIFO {a.fifo}" if a.fifo is not None else "SCHED_OTHER"
    res["cpu_dma_latency_us"] = a.dma_latency
    if a.dma_latency is not None:
        held.release()
    print(json.dumps(res) if a.json else table(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
