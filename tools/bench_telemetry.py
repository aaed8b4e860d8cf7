#!/usr/bin/env python3
"""Telemetry benchmark: loop-side hand-off cost and a sustained multi-axis run without loss.

    python tools/bench_telemetry.py [--duration 60] [--axes 8] [--rate 1000]

A 1 kHz cyclic producer (sleep to absolute deadlines, like the loop) builds one state and one
command record per axis and a loop record per cycle and offers them to an McapLogger and a
ZenohTelemetry publisher (peer on 127.0.0.1). A subscriber in a separate process counts
what it receives. Printed: the loop-side cost of `offer` per axis (state + command record to
both sinks) p50/p99/max, the cost of building the records, hand-off drops, messages in the
MCAP file per channel vs offered, messages received by the subscriber vs published. Figures
come from this one run on this machine; they are not a pass/fail test.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def subscriber(ep: str, timeout: float) -> int:
    import zenoh

    from grc_hil.telemetry.zenoh import zenoh_config_text

    counts: Counter = Counter()
    done = []
    s = zenoh.open(zenoh.Config.from_json5(zenoh_config_text("peer", listen=[], connect=[ep])))
    sub = s.declare_subscriber("grc/**", lambda smp: counts.update((str(smp.key_expr),)))
    d = s.declare_subscriber("bench/done", lambda smp: done.append(json.loads(smp.payload.to_bytes())))
    print("ready", flush=True)
    end = time.monotonic() + timeout
    while not done and time.monotonic() < end:
        time.sleep(0.1)
    expected = done[0]["published"] if done else None
    last, stable = -1, 0
    while time.monotonic() < end and stable < 20:  # wait for the tail: 2 s without change
        n = sum(counts.values())
        if expected is not None and n >= expected:
            break
        stable = stable + 1 if n == last else 0
        last = n
        time.sleep(0.1)
    sub.undeclare()
    d.undeclare()
    s.close()
    print(json.dumps({"received": sum(counts.values()), "per_key": dict(counts)}), flush=True)
    return 0


def pct(a, q):
    a = sorted(a)
    return a[min(len(a) - 1, int(q / 100 * len(a)))] if a else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of sustained run (default 60)")
    ap.add_argument("--axes", type=int, default=8)
    ap.add_argument("--rate", type=float, default=1000.0, help="cycles per second (default 1000)")
    ap.add_argument("--out", help="directory for the MCAP file (default: a temporary one)")
    ap.add_argument("--subscriber", metavar="ENDPOINT", help=argparse.SUPPRESS)
    ap.add_argument("--timeout", type=float, default=600.0, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.subscriber:
        return subscriber(a.subscriber, a.timeout)

    from mcap.reader import make_reader

    from grc_hil.runtime.handoff import Fanout
    from grc_hil.telemetry.mcap import McapLogger
    from grc_hil.telemetry.zenoh import ZenohTelemetry, zenoh_config_text

    sys.setswitchinterval(0.0005)  # as the loop daemon should: consumer threads yield the GIL often
    out = Path(a.out or tempfile.mkdtemp(prefix="bench_telemetry_"))
    out.mkdir(parents=True, exist_ok=True)
    ep = f"tcp/127.0.0.1:{free_port()}"
    tel = ZenohTelemetry("bench", zenoh_config_text("peer", listen=[ep]), ring_size=1 << 18).start()
    sub = subprocess.Popen(
        [sys.executable, __file__, "--subscriber", ep, "--timeout", str(a.duration * 3 + 120)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert sub.stdout.readline().strip() == "ready"
        time.sleep(1.0)  # subscription propagates
        log = McapLogger(out / "bench.mcap", node="bench", profile_text="bench: true\n", ring_size=1 << 18)
        fan = Fanout([log, tel])
        offer = fan.offer
        axes = [f"ax{i}" for i in range(a.axes)]
        names = ["position", "velocity", "current", "i_d"]
        units = ["m", "m/s", "A", "A"]
        limits = {"u_q": [-48.0, 48.0], "u_d": [-48.0, 48.0]}
        period = 1.0 / a.rate
        cycles = int(a.duration * a.rate)
        offer_ns: list[int] = []
        build_ns: list[int] = []
        late = 0
        pc = time.perf_counter
        ns = time.perf_counter_ns
        t_start = pc()
        nxt = t_start
        for cyc in range(cycles):
            nxt += period
            dt = nxt - pc()
            if dt > 0:
                time.sleep(dt)
            else:
                late += 1
            t = pc() - t_start
            wall = time.time()
            for axis in axes:
                b0 = ns()
                x = [0.001 * cyc, 0.1, 0.2, 0.0]
                rs = {
                    "kind": "state",
                    "axis": axis,
                    "t": t,
                    "wall": wall,
                    "cycle": cyc,
                    "mode": "RUNNING",
                    "x": x,
                    "x_d": [0.0, 0.1, 0.2, 0.0],
                    "e": [0.001, 0.0, 0.0, 0.0],
                    "z": [0.001, 0.0, 0.0, 0.0],
                    "chi_hat": [0.1, 0.2, 0.3, 0.4],
                    "u": [0.0, 0.1, 1.0, 0.0],
                    "u_sat": [0.0, 0.1, 1.0, 0.0],
                    "saturated": [False, False, False, False],
                    "state_names": names,
                    "units": units,
                }
                rc = {
                    "kind": "command",
                    "axis": axis,
                    "t": t,
                    "wall": wall,
                    "cycle": cyc,
                    "commands": {"u_q": 1.0, "u_d": 0.0},
                    "limits": limits,
                    "saturated": {"u_q": False, "u_d": False},
                }
                b1 = ns()
                offer(rs)
                offer(rc)
                b2 = ns()
                build_ns.append(b1 - b0)
                offer_ns.append(b2 - b1)
            offer(
                {
                    "kind": "loop",
                    "t": t,
                    "wall": wall,
                    "cycle": cyc,
                    "read_us": 1.0,
                    "update_us": 1.0,
                    "write_us": 1.0,
                    "publish_us": 1.0,
                    "total_us": 4.0,
                    "wake_us": 0.0,
                    "overruns": 0,
                    "missed": late,
                    "drops": fan.drops,
                }
            )
        run_s = pc() - t_start
        offered = cycles * (2 * a.axes + 1)
        log.close()
        tel._join(timeout=None)  # publish everything queued, then tell the subscriber
        published = tel.published
        # on the publisher's own session: the subscriber is connected to it directly
        tel._session.put("bench/done", json.dumps({"published": published}))
        line = sub.stdout.readline()
        got = json.loads(line) if line else {"received": -1}
        tel.close()
        per_topic: Counter = Counter()
        contiguous = True
        for p in log.paths:
            with open(p, "rb") as f:
                last: dict[int, int] = {}
                for _, ch, m in make_reader(f).iter_messages(log_time_order=False):
                    per_topic[ch.topic] += 1
                    if last.get(ch.id, -1) + 1 != m.sequence:
                        contiguous = False
                    last[ch.id] = m.sequence
        c = log.counters
        print(
            f"telemetry benchmark: {a.axes} axes at {a.rate:g} Hz for {run_s:.1f} s "
            f"({cycles} cycles, {late} late wake-ups), python {sys.version.split()[0]}, {os.cpu_count()} cpus"
        )
        print(
            f"loop-side offer (state+command record, 2 sinks) per axis: p50 {pct(offer_ns, 50) / 1e3:.2f} µs, "
            f"p99 {pct(offer_ns, 99) / 1e3:.2f} µs, max {max(offer_ns) / 1e3:.1f} µs"
        )
        print(
            f"building the two records per axis (loop's own cost): p50 {pct(build_ns, 50) / 1e3:.2f} µs, "
            f"p99 {pct(build_ns, 99) / 1e3:.2f} µs"
        )
        print(
            f"records offered {offered}; hand-off drops mcap {c['dropped']} zenoh {tel.counters['dropped']}"
        )
        print(
            f"MCAP: {sum(per_topic.values())} messages in {len(log.paths)} file(s) "
            f"({c['bytes'] / 1e6:.1f} MB, {c['chunks']} chunks, {c['fsyncs']} fsyncs), lost {c['lost']}, "
            f"per-channel sequences contiguous: {contiguous}; "
            f"{'no sample lost' if sum(per_topic.values()) == offered and contiguous else 'SAMPLES LOST'}"
        )
        print(
            f"Zenoh: published {published}, subscriber received {got['received']}; "
            f"{'none lost' if got['received'] == offered else 'LOST ' + str(offered - got['received'])}"
        )
        print(f"MCAP file: {log.paths[0]}")
        return 0
    finally:
        if sub.poll() is None:
            sub.kill()
        sub.wait()


if __name__ == "__main__":
    sys.exit(main())
