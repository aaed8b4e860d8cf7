#!/usr/bin/env python3
"""Telemetry benchmark: what full telemetry costs the loop, measured against the same loop
without it, in one run.

    python tools/bench_telemetry.py [--json] [--axes 8] [--rate 1000] [--seconds 2] [--rounds 4]
                                    [--modes gated,process,thread,inline]

The loop is the daemon's (`grc_hil.runtime.loop.Loop`) with `--axes` axes of a shipped
profile on python-can's virtual bus, the CAN driver and DBC, GRC, the emulated device side
stepped in the loop's idle time (tools/bench_loop.py's rig). Each round runs the loop once
without sinks and once per telemetry mode, `--seconds` each, in alternation, so every
configuration sees the same machine. Full telemetry is MCAP (the daemon's settings: LZ4
chunks, fsync per chunk) plus Zenoh publications to a subscriber in another process.

Modes (how the records become messages off the loop's time; grc_hil.runtime.handoff):

* gated: the daemon's. One ring, one consumer thread that decodes and writes only in the
  idle window the loop grants after each cycle, stopping `SINK_MARGIN_S` before the next
  wake-up.
* process: the loop packs each record (`struct`) into a shared-memory ring; a separate
  process decodes, encodes, writes the MCAP file and publishes on Zenoh (own GIL).
* thread: a free-running consumer thread (batches of 256, `sleep(0)` between them), as
  before the idle windows.
* inline: the loop's own thread decodes and writes in its idle window.

Printed per mode: the publish stage per axis (p50, from the loop's own stage timing), cycle
p50/p99, the overrun fraction (overruns / deadlines) with and without telemetry and the
difference in percentage points, records dropped, and for gated the consumer steps that ran
past their window (how long the consumer could hold the GIL into the loop's margin). Lost
messages are counted from the MCAP files and the subscriber's receipts. Nothing is asserted.

`loop_telemetry(...)` returns the dict `grc-hil bench --json` prints under "loop_telemetry".
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import socket
import struct
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

TOOLS = Path(__file__).resolve().parent
sys.path.insert(0, str(TOOLS.parent))
sys.path.insert(0, str(TOOLS))

PROFILE = "universal_motor_eda"


def free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


# -- the subscriber (its own process) -----------------------------------------------------------
def subscriber(ep: str, timeout: float) -> int:
    """Listen on `ep`, count grc/** samples per key, print the counts when told `bench/done`."""
    import zenoh

    from grc_hil.telemetry.zenoh import zenoh_config_text

    counts: Counter = Counter()
    done: list = []
    s = zenoh.open(zenoh.Config.from_json5(zenoh_config_text("peer", listen=[ep], connect=[])))
    sub = s.declare_subscriber("grc/**", lambda smp: counts.update((str(smp.key_expr).split("/")[1],)))
    d = s.declare_subscriber("bench/done", lambda smp: done.append(json.loads(smp.payload.to_bytes())))
    print("ready", flush=True)
    end = time.monotonic() + timeout
    while not done and time.monotonic() < end:
        time.sleep(0.05)
    expected = done[0] if done else {}
    last, stable = None, 0
    while time.monotonic() < end and stable < 20:  # the tail: until the counts match or 1 s still
        if all(counts[n] >= v for n, v in expected.items()):
            break
        stable = stable + 1 if counts == last else 0
        last = Counter(counts)
        time.sleep(0.05)
    sub.undeclare()
    d.undeclare()
    s.close()
    print(json.dumps(dict(counts)), flush=True)
    return 0


# -- process mode: a shared-memory ring and the process that drains it ------------------------------
_HDR = 64  # head (int64) at 0, tail (int64) at 8
_SLOT = 64 * 8  # 64 float64 per record; START/EVENT/TIMING as pickled bytes
_STATES: list = []


def _state_codes():
    from grc_hil.runtime.safety import AxisState

    states = list(AxisState)
    return states, {s: float(i) for i, s in enumerate(states)}


class ShmSink:
    """Loop side of the process mode: `offer` packs a record into a slot of a shared-memory
    ring (one `struct.pack_into`, no pickling for AXIS and LOOP records) and never blocks."""

    sink_name = "shm"

    def __init__(self, slots: int = 1 << 14):
        from multiprocessing import shared_memory

        from grc_hil.runtime.records import AXIS, LOOP

        self.shm = shared_memory.SharedMemory(create=True, size=_HDR + slots * _SLOT)
        self.buf = self.shm.buf
        struct.pack_into("qq", self.buf, 0, 0, 0)
        self.slots = slots
        self.head = 0
        self.tail = 0
        self.drops = 0
        self._axis, self._loop = AXIS, LOOP
        _, self._code = _state_codes()
        self._packers: dict[int, struct.Struct] = {}
        self.pipe = None  # the child's stdin (binary), set by the bench

    def _pack(self, n: int) -> struct.Struct:
        p = self._packers.get(n)
        if p is None:
            p = self._packers[n] = struct.Struct(f"d{n}d")
        return p

    def offer(self, r: tuple) -> bool:
        h = self.head
        if h - self.tail >= self.slots:
            self.tail = struct.unpack_from("q", self.buf, 8)[0]
            if h - self.tail >= self.slots:
                self.drops += 1
                return False
        off = _HDR + (h % self.slots) * _SLOT
        tag = r[0]
        if tag == self._axis:
            _, k, wake, i, k_run, st, _fault, clipped, x, ref, ur, u, diag = r
            x = x or ()
            ref = ref or ()
            ur = ur or ()
            z, chi, uv, us = diag or ((), (), (), ())
            vals = (
                1.0,
                k,
                wake,
                i,
                k_run,
                self._code[st],
                clipped,
                len(x),
                len(ref),
                len(ur),
                len(u),
                len(z),
                len(chi),
                len(uv),
                len(us),
                *x,
                *ref,
                *ur,
                *u,
                *z,
                *chi,
                *uv,
                *us,
            )
            self._pack(len(vals)).pack_into(self.buf, off, float(len(vals)), *vals)
        elif tag == self._loop:
            self._pack(13).pack_into(self.buf, off, 13.0, 2.0, *r[1:])
        else:  # START, EVENT, TIMING: rare; pickled through the child's stdin, the slot marks the place
            data = pickle.dumps(r)
            assert self.pipe is not None
            self.pipe.write(struct.pack("q", len(data)) + data)
            self.pipe.flush()
            struct.pack_into("d", self.buf, off, -1.0)
        struct.pack_into("q", self.buf, 0, h + 1)
        self.head = h + 1
        return True

    def idle(self, until, now) -> None:
        pass

    @property
    def counters(self) -> dict:
        return {"dropped": self.drops}

    def close(self) -> None:
        pass  # the bench stops the child, then unlinks


def shm_child(name: str, slots: int, ep: str, mcap: str) -> int:
    """The far side of the process mode: drain the ring, decode, write MCAP, publish on Zenoh."""
    from multiprocessing import shared_memory

    from grc_hil.runtime.records import AXIS, LOOP
    from grc_hil.telemetry.mcap import McapLogger
    from grc_hil.telemetry.records import Tee
    from grc_hil.telemetry.zenoh import ZenohTelemetry, zenoh_config_text

    states, _ = _state_codes()
    shm = shared_memory.SharedMemory(name=name)
    try:  # the creator unlinks it; this process's tracker must not (Python < 3.13)
        from multiprocessing import resource_tracker

        resource_tracker.unregister(shm._name, "shared_memory")  # type: ignore[attr-defined]
    except Exception:
        pass
    buf = shm.buf
    node = Path(mcap).stem
    zen = ZenohTelemetry(node, zenoh_config_text("peer", listen=[], connect=[ep])).start(thread=False)
    tee = Tee([McapLogger(mcap, node=node, start=False), zen], node=node, mode="inline", start=False)
    print("ready", flush=True)
    tail = 0
    stop = False
    while True:
        head = struct.unpack_from("q", buf, 0)[0]
        if head == tail:
            if stop or os.path.exists(mcap + ".stop"):
                if stop:
                    break
                stop = True  # one more pass after the producer said stop
                continue
            time.sleep(0.0005)
            tee._safe(tee._idle)
            continue
        batch = []
        while tail < head and len(batch) < 256:
            off = _HDR + (tail % slots) * _SLOT
            n = struct.unpack_from("d", buf, off)[0]
            if n < 0:  # the next pickled record on stdin (written before the slot was published)
                ln = struct.unpack("q", sys.stdin.buffer.read(8))[0]
                batch.append(pickle.loads(sys.stdin.buffer.read(ln)))
            else:
                v = struct.unpack_from(f"{int(n)}d", buf, off + 8)
                if v[0] == 1.0:
                    nx, nr, nur, nu, nz, nc, nuv, nus = (int(a) for a in v[7:15])
                    p = 15
                    parts = []
                    for m in (nx, nr, nur, nu, nz, nc, nuv, nus):
                        parts.append(v[p : p + m])
                        p += m
                    x, ref, ur, u, z, chi, uv, us = parts
                    batch.append(
                        (
                            AXIS,
                            int(v[1]),
                            v[2],
                            int(v[3]),
                            int(v[4]),
                            states[int(v[5])],
                            None,
                            int(v[6]),
                            x or None,
                            ref or None,
                            ur or None,
                            u,
                            (z, chi, uv, us) if (nz or nc or nuv or nus) else (),
                        )
                    )
                else:
                    r = [
                        LOOP,
                        *v[1:],
                    ]  # (LOOP, k, stamp, wake, read, update, write, publish, total, counts...)
                    for j in (1, 9, 10, 11, 12):
                        r[j] = int(r[j])
                    batch.append(tuple(r))
            tail += 1
        struct.pack_into("q", buf, 8, tail)
        tee._handle(batch)
    tee.close()
    print(json.dumps({"published": zen.published, "mcap": tee.outputs[0].counters["written"]}), flush=True)
    buf.release()
    shm.close()
    return 0


# -- the measurement ----------------------------------------------------------------------------------
def _loop(rig, rate: float, seconds: float, sinks):
    from grc_hil.runtime.loop import Loop, LoopConfig
    from grc_hil.runtime.rt import GCControl

    n = max(1, int(seconds * rate))
    rig.device_step()
    loop = Loop(
        rig.axes,
        LoopConfig(
            rate_hz=rate,
            spin_s=min(200e-6, 0.25 / rate),
            stats_window=n + 16,
            status_interval_s=3600.0,
            start_delay_s=0.001,
        ),
        sinks=sinks,
        gc=GCControl("idle"),
        idle_hooks=[rig.device_step],
    )
    loop.run(max_cycles=n)
    return loop


def _pct(a, q):
    return float(np.percentile(np.asarray(a, dtype=float), q)) if len(a) else float("nan")


def loop_telemetry(
    axes: int = 8,
    rate: float = 1000.0,
    seconds: float = 2.0,
    rounds: int = 4,
    modes=("gated", "process"),
    profile: str = PROFILE,
    out_dir: str | None = None,
    switch_interval: float = 0.0005,
) -> dict:
    """Overruns of the loop with `axes` axes at `rate` with full telemetry (each mode) and
    without, in alternating rounds; the publish stage per axis. See the module docstring."""
    import logging

    import bench_loop
    from mcap.reader import make_reader

    from grc_hil.telemetry.mcap import McapLogger
    from grc_hil.telemetry.records import Tee
    from grc_hil.telemetry.zenoh import ZenohTelemetry, zenoh_config_text

    logging.getLogger("grc_hil.runtime.loop").setLevel(logging.ERROR)
    prev_si = sys.getswitchinterval()
    sys.setswitchinterval(switch_interval)  # `grc-hil run` sets 0.5 ms (realtime.switch_interval_s)
    out = Path(out_dir or tempfile.mkdtemp(prefix="bench_telemetry_"))
    out.mkdir(parents=True, exist_ok=True)
    ep = f"tcp/127.0.0.1:{free_port()}"
    sub = subprocess.Popen(
        [sys.executable, __file__, "--subscriber", ep, "--timeout", str(rounds * seconds * 6 + 300)],
        stdout=subprocess.PIPE,
        text=True,
    )
    rig = bench_loop._Rig(axes, profile)
    res: dict = {m: {"publish": [], "total": [], "over": 0, "deadlines": 0, "drops": 0} for m in modes}
    res["none"] = {"publish": [], "total": [], "over": 0, "deadlines": 0, "drops": 0}
    expected: Counter = Counter()
    mcaps: dict[str, list] = {m: [] for m in modes}
    gated = {"steps_past": 0, "steps_into_cycle": 0, "max_past_us": 0.0, "windows": 0}
    try:
        assert sub.stdout is not None and sub.stdout.readline().strip() == "ready"
        _loop(rig, rate, 0.3, [])  # warm-up
        for rnd in range(rounds):
            order = ["none", *modes] if rnd % 2 == 0 else [*modes, "none"]
            for mode in order:
                r = res[mode]
                child = shm = None
                sinks: list = []
                node = f"b{mode}{rnd}"
                if mode in ("gated", "thread", "inline"):
                    path = out / f"{node}.mcap"
                    zen = ZenohTelemetry(node, zenoh_config_text("peer", listen=[], connect=[ep])).start(
                        thread=False
                    )
                    tee = Tee([McapLogger(path, node=node, start=False), zen], node=node, mode=mode)
                    sinks = [tee]
                    mcaps[mode].append(path)
                    time.sleep(0.5)  # the publisher meets the subscriber
                elif mode == "process":
                    path = out / f"{node}.mcap"
                    shm = ShmSink()
                    child = subprocess.Popen(
                        [
                            sys.executable,
                            __file__,
                            "--shm-child",
                            shm.shm.name,
                            str(shm.slots),
                            ep,
                            str(path),
                        ],
                        stdout=subprocess.PIPE,
                        stdin=subprocess.PIPE,
                        text=True,
                    )
                    assert child.stdout is not None and child.stdout.readline().strip() == "ready"
                    assert child.stdin is not None
                    shm.pipe = child.stdin.buffer
                    sinks = [shm]
                    mcaps[mode].append(path)
                    time.sleep(0.5)
                loop = _loop(rig, rate, seconds, sinks)
                t = loop.timing
                r["publish"].append(t.publish.window_values() / axes)
                r["total"].append(t.total.window_values())
                r.setdefault("wake", []).append(t.wake.window_values())
                r["over"] += t.overruns
                r["deadlines"] += t.cycles + t.missed
                r.setdefault("per_round", []).append(round(t.overruns / max(1, t.cycles + t.missed), 4))
                r["drops"] += loop.sink_drops
                # messages the subscriber should see: state + command per axis and cycle, loop, events
                if mode in ("gated", "thread", "inline"):
                    c = tee.counters
                    if mode == "gated":
                        gated["steps_past"] += tee.steps_past
                        gated["steps_into_cycle"] += tee.steps_into_cycle
                        gated["max_past_us"] = max(gated["max_past_us"], tee.max_past_s * 1e6)
                        gated["windows"] += tee.windows
                    expected[node] = zen.published
                    r.setdefault("zenoh_published", 0)
                    r["zenoh_published"] += zen.published
                    r.setdefault("mcap_written", 0)
                    r["mcap_written"] += c["mcap"]["written"]
                elif child is not None and shm is not None:
                    Path(str(path) + ".stop").write_text("")
                    line = child.stdout.readline() if child.stdout else ""
                    child.wait(timeout=120)
                    got = json.loads(line) if line else {"published": 0, "mcap": 0}
                    expected[node] = got["published"]
                    r.setdefault("zenoh_published", 0)
                    r["zenoh_published"] += got["published"]
                    r.setdefault("mcap_written", 0)
                    r["mcap_written"] += got["mcap"]
                    r["drops"] += shm.drops
                    shm.shm.close()
                    try:
                        shm.shm.unlink()
                    except FileNotFoundError:
                        pass
        # tell the subscriber what was published, read what it got
        import zenoh

        s = zenoh.open(zenoh.Config.from_json5(zenoh_config_text("peer", listen=[], connect=[ep])))
        time.sleep(0.5)
        s.put("bench/done", json.dumps(dict(expected)))
        line = sub.stdout.readline()
        received = Counter(json.loads(line)) if line else Counter()
        s.close()
    finally:
        rig.close()
        if sub.poll() is None:
            sub.kill()
        sub.wait()
        sys.setswitchinterval(prev_si)

    def frac(r):
        return r["over"] / max(1, r["deadlines"])

    base = res["none"]
    none_frac = frac(base)
    out_modes = {}
    for m in modes:
        r = res[m]
        in_files = 0
        for p in mcaps[m]:
            with open(p, "rb") as f:
                in_files += make_reader(f).get_summary().statistics.message_count
        pub = np.concatenate(r["publish"]) if r["publish"] else np.array([])
        tot = np.concatenate(r["total"])
        nodes = [n for n in expected if n.startswith(f"b{m}")]
        out_modes[m] = {
            "publish_p50_us_per_axis": round(_pct(pub, 50) * 1e6, 3),
            "publish_p99_us_per_axis": round(_pct(pub, 99) * 1e6, 3),
            "cycle_p50_us": round(_pct(tot, 50) * 1e6, 1),
            "cycle_p99_us": round(_pct(tot, 99) * 1e6, 1),
            "wake_p99_us": round(_pct(np.concatenate(r["wake"]), 99) * 1e6, 1),
            "overrun_fraction": round(frac(r), 5),
            "overrun_points_above_without": round(100 * (frac(r) - none_frac), 3),
            "overrun_fraction_per_round": r.get("per_round", []),
            "records_dropped": r["drops"],
            "mcap_messages": in_files,
            "zenoh_published": r.get("zenoh_published", 0),
            "zenoh_received": sum(received[n] for n in nodes),
        }
    tot0 = np.concatenate(base["total"])
    first = modes[0]
    return {
        "axes": axes,
        "rate_hz": rate,
        "mode": first,
        "publish_p50_us_per_axis": out_modes[first]["publish_p50_us_per_axis"],
        "overrun_fraction_with": out_modes[first]["overrun_fraction"],
        "overrun_fraction_without": round(none_frac, 5),
        "overrun_fraction_without_per_round": base.get("per_round", []),
        "cycle_p50_us_without": round(_pct(tot0, 50) * 1e6, 1),
        "cycle_p99_us_without": round(_pct(tot0, 99) * 1e6, 1),
        "wake_p99_us_without": round(_pct(np.concatenate(base["wake"]), 99) * 1e6, 1),
        "seconds_per_run": seconds,
        "rounds": rounds,
        "switch_interval_s": switch_interval,
        "load_avg_1min": os.getloadavg()[0],
        "modes": out_modes,
        "gated_consumer": {
            "windows": gated["windows"],
            "steps_past_window": gated["steps_past"],
            "steps_past_next_deadline": gated["steps_into_cycle"],
            "max_past_window_us": round(gated["max_past_us"], 1),
        },
    }


def table(r: dict) -> str:
    lines = [
        f"loop telemetry: {r['axes']} axes at {r['rate_hz']:g} Hz, {r['rounds']} rounds of "
        f"{r['seconds_per_run']:g} s per configuration (load {r['load_avg_1min']:.1f}); without telemetry: "
        f"cycle p50 {r['cycle_p50_us_without']:.0f} µs, p99 {r['cycle_p99_us_without']:.0f} µs, "
        f"wake p99 {r['wake_p99_us_without']:.0f} µs, overruns {100 * r['overrun_fraction_without']:.2f} % of deadlines",
        f"{'mode':>8} {'publish/axis p50':>17} {'cycle p50':>10} {'cycle p99':>10} {'wake p99':>9} {'overruns':>9} "
        f"{'Δ points':>9} {'dropped':>8} {'MCAP msgs':>10} {'Zenoh pub/recv':>16}",
    ]
    for m, x in r["modes"].items():
        lines.append(
            f"{m:>8} {x['publish_p50_us_per_axis']:>14.2f} µs {x['cycle_p50_us']:>7.0f} µs "
            f"{x['cycle_p99_us']:>7.0f} µs {x['wake_p99_us']:>6.0f} µs {100 * x['overrun_fraction']:>7.2f} % "
            f"{x['overrun_points_above_without']:>+9.2f} {x['records_dropped']:>8} {x['mcap_messages']:>10} "
            f"{x['zenoh_published']:>7}/{x['zenoh_received']:<8}"
        )
    lines.append(
        "overruns per round: without "
        + " ".join(f"{100 * v:.1f}" for v in r["overrun_fraction_without_per_round"])
        + "; "
        + "; ".join(
            f"{m} " + " ".join(f"{100 * v:.1f}" for v in x["overrun_fraction_per_round"])
            for m, x in r["modes"].items()
        )
        + " (%)"
    )
    g = r["gated_consumer"]
    lines.append(
        f"gated consumer: {g['windows']} windows; {g['steps_past_window']} steps ended past their window, "
        f"{g['steps_past_next_deadline']} past the loop's next deadline (300 µs after the window), at most "
        f"{g['max_past_window_us']:.0f} µs past (OS preemption of the consumer included); switch interval "
        f"{1e6 * r['switch_interval_s']:.0f} µs"
    )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--axes", type=int, default=8)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--seconds", type=float, default=2.0, help="per configuration and round")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument(
        "--modes", default="gated,process", help="comma-separated: gated, process, thread, inline"
    )
    ap.add_argument("--out", help="directory for the MCAP files (default: a temporary one)")
    ap.add_argument(
        "--switch-interval",
        type=float,
        default=0.0005,
        help="sys.setswitchinterval for the run, s (default 0.0005, as `grc-hil run`; CPython's own is 0.005)",
    )
    ap.add_argument("--subscriber", metavar="ENDPOINT", help=argparse.SUPPRESS)
    ap.add_argument("--timeout", type=float, default=600.0, help=argparse.SUPPRESS)
    ap.add_argument("--shm-child", nargs=4, metavar=("NAME", "SLOTS", "EP", "MCAP"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.subscriber:
        return subscriber(a.subscriber, a.timeout)
    if a.shm_child:
        name, slots, ep, mcap = a.shm_child
        return shm_child(name, int(slots), ep, mcap)
    modes = tuple(m for m in a.modes.split(",") if m)
    bad = [m for m in modes if m not in ("gated", "process", "thread", "inline")]
    if bad or not modes:
        print(f"bench_telemetry: error: unknown mode(s) {bad or a.modes!r}", file=sys.stderr)
        return 2
    r = loop_telemetry(
        a.axes, a.rate, a.seconds, a.rounds, modes, out_dir=a.out, switch_interval=a.switch_interval
    )
    print(json.dumps(r) if a.json else table(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
