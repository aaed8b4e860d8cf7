#!/usr/bin/env python3
"""Fieldbus benchmark: codec cost per cycle and loopback exchange latency.

Rows (all from one run, so ratios are meaningful on a noisy shared machine):

* can codec, one cycle: the PMSM axis' frames of one cycle through both drivers in memory
  (controller encodes CMD_DQ, device decodes it; device encodes the sensor and heartbeat
  frames, controller decodes them). No transport: this is the cost the drivers add.
* DBC codec alone: the drivers' compiled signal codecs on the same frames (no python-can).
* cantools only: the same frames through cantools encode/decode, for comparison.
* python-can virtual: raw send + recv of the same frames on a virtual channel, as the
  drivers send them (``bytes`` payloads).
* ecat-udp exchange: master write() + read() against the emulated slave in another process.
* udp echo, same size: a bare UDP echo of a datagram of the same size, same process layout.
* ecat-udp lockstep: master and slave polled in one thread (what `grc-hil sim` does).

    python tools/bench_bus.py [--cycles N] [--json] [--dma-latency US]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import socket
import statistics
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import can

from grc_hil.bus import drivers_dir
from grc_hil.bus.can import CanBus, CanDevice, load_dbc
from grc_hil.bus.ecat import EcatUdpBus, EcatUdpSlave
from grc_hil.bus.image import load_image

SENSORS = {
    "position": 0.1234567,
    "velocity": -1.234567,
    "torque": 12.345,
    "i_a": 31.25,
    "i_b": -15.125,
    "i_c": -16.125,
    "theta_e": 1.2345,
    "i_d": -0.5,
    "i_q": 41.0,
}
COMMANDS = {"u_d": -1.25, "u_q": 48.5}


class _Pipe(can.BusABC):
    """In-memory python-can bus: what one side sends, the peer receives."""

    def __init__(self):
        super().__init__(channel="bench")
        self.peer = None
        self.q = []

    def send(self, msg, timeout=None):
        self.peer.q.append(msg)

    def _recv_internal(self, timeout):
        return (self.q.pop(0) if self.q else None), False


def _stats(ns: list[int]) -> dict:
    us = sorted(x / 1000.0 for x in ns)
    n = len(us)
    return {
        "p50_us": round(us[n // 2], 2),
        "p99_us": round(us[min(n - 1, int(n * 0.99))], 2),
        "mean_us": round(statistics.fmean(us), 2),
        "n": n,
    }


def bench_codec(cycles: int) -> tuple[dict, dict, int]:
    db = load_dbc(os.path.join(drivers_dir(), "electric_drive.dbc"))
    a, b = _Pipe(), _Pipe()
    a.peer, b.peer = b, a
    bus, dev = CanBus(a, db), CanDevice(b, db)
    clock = time.perf_counter_ns
    out = []
    for k in range(cycles + 200):
        t0 = clock()
        bus.write(COMMANDS, 0.0)
        dev.read_commands(0.0)
        dev.write_sensors(SENSORS, 0.0)
        bus.read(0.0)
        if k >= 200:
            out.append(clock() - t0)
    nframes = bus.health.frames_out // (cycles + 200) + dev.health.frames_out // (cycles + 200)
    bus.close()
    dev.close()
    # cantools alone on the same frames
    msgs = [
        db.get_message_by_name(n)
        for n in (
            "CMD_DQ",
            "DRIVE_POSITION",
            "DRIVE_VELOCITY",
            "DRIVE_PHASE_CURRENTS",
            "DRIVE_DQ_CURRENTS",
            "DRIVE_STATUS",
        )
    ]
    vals = {**SENSORS, **COMMANDS, "current": 0.0, "drive_state": 2, "fault_code": 0}
    payload = [{s.name: vals.get(s.name, 0) for s in m.signals} for m in msgs]
    ref = []
    for k in range(cycles + 200):
        t0 = clock()
        for m, p in zip(msgs, payload):
            m.decode(m.encode(p, strict=False), decode_choices=False)
        if k >= 200:
            ref.append(clock() - t0)
    # the drivers' compiled codecs alone (what the DBC costs, without python-can objects)
    from grc_hil.bus.can import _Msg

    mm = [_Msg(m, 0, False) for m in msgs]
    fast = []
    for k in range(cycles + 200):
        t0 = clock()
        for m, p in zip(mm, payload):
            m.decode(m.encode(p))
        if k >= 200:
            fast.append(clock() - t0)
    return _stats(out), _stats(ref), _stats(fast), nframes


def bench_virtual(cycles: int) -> dict:
    db = load_dbc(os.path.join(drivers_dir(), "electric_drive.dbc"))
    frames = []
    vals = {**SENSORS, **COMMANDS, "current": 0.0, "drive_state": 2, "fault_code": 0}
    for n in (
        "CMD_DQ",
        "DRIVE_POSITION",
        "DRIVE_VELOCITY",
        "DRIVE_PHASE_CURRENTS",
        "DRIVE_DQ_CURRENTS",
        "DRIVE_STATUS",
    ):
        m = db.get_message_by_name(n)
        f = can.Message(arbitration_id=m.frame_id, is_extended_id=False, check=False)
        # immutable bytes, as the drivers send them (the constructor would make a bytearray,
        # which the virtual bus deep-copies at two to three times the cost)
        f.data = m.encode({s.name: vals.get(s.name, 0) for s in m.signals}, strict=False)
        f.dlc = len(f.data)
        frames.append(f)
    ch = f"bench-{os.getpid()}"
    tx = can.Bus(interface="virtual", channel=ch)
    rx = can.Bus(interface="virtual", channel=ch)
    clock = time.perf_counter_ns
    out = []
    try:
        for k in range(cycles + 200):
            t0 = clock()
            for f in frames:
                tx.send(f)
            for _ in frames:
                rx.recv(timeout=0)
            if k >= 200:
                out.append(clock() - t0)
    finally:
        tx.shutdown()
        rx.shutdown()
    return _stats(out)


def _slave_proc(port_q, stop):
    img = load_image(os.path.join(drivers_dir(), "cia402_drive.yaml"))
    dev = EcatUdpSlave(img, port=0, watchdog_ms=60_000)
    dev.write_sensors(SENSORS, 0.0)
    port_q.put(dev.address[1])
    while not stop.is_set():
        dev.serve_once(0.05)
    dev.close()


def _echo_proc(port_q, stop):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.05)
    port_q.put(s.getsockname()[1])
    while not stop.is_set():
        try:
            buf, addr = s.recvfrom(2048)
        except TimeoutError:
            continue
        s.sendto(buf, addr)
    s.close()


def bench_ecat(cycles: int) -> tuple[dict, dict, dict, int]:
    img = load_image(os.path.join(drivers_dir(), "cia402_drive.yaml"))
    size = 2 + 10 + img.size + 2
    ctx = mp.get_context("fork")
    clock = time.perf_counter_ns
    q = ctx.Queue()
    stop = ctx.Event()
    ps = [
        ctx.Process(target=_slave_proc, args=(q, stop), daemon=True),
        ctx.Process(target=_echo_proc, args=(q, stop), daemon=True),
    ]
    ps[0].start()
    slave_port = q.get(timeout=30)
    ps[1].start()
    echo_port = q.get(timeout=30)
    ecat, echo = [], []
    try:
        bus = EcatUdpBus(img, port=slave_port, timeout_ms=200)
        bus.enable(timeout_s=10)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.settimeout(0.2)
        payload = bytes(size)
        # interleave the two so both see the same machine load
        for k in range(cycles + 200):
            t0 = clock()
            bus.write(COMMANDS, 0.0)
            bus.read(0.0)
            t1 = clock()
            s.sendto(payload, ("127.0.0.1", echo_port))
            try:
                s.recvfrom(2048)
            except TimeoutError:
                pass
            t2 = clock()
            if k >= 200:
                ecat.append(t1 - t0)
                echo.append(t2 - t1)
        lost = bus.health.lost_cycles
        bus.close()
        s.close()
    finally:
        stop.set()
        for p in ps:
            p.join(timeout=5)
    # lockstep: master and slave in one thread
    dev = EcatUdpSlave(img, port=0)
    bus = EcatUdpBus(img, port=dev.address[1], timeout_ms=200, service=dev.serve_pending)
    bus.enable(timeout_s=10)
    dev.write_sensors(SENSORS, 0.0)
    lock = []
    for k in range(cycles + 200):
        t0 = clock()
        bus.write(COMMANDS, 0.0)
        dev.serve_pending()
        dev.read_commands(0.0)
        dev.write_sensors(SENSORS, 0.0)
        bus.read(0.0)
        if k >= 200:
            lock.append(clock() - t0)
    lost += bus.health.lost_cycles
    bus.close()
    dev.close()
    return _stats(ecat), _stats(echo), _stats(lock), lost, size


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=5000)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument(
        "--dma-latency",
        type=int,
        metavar="US",
        default=None,
        help="hold /dev/cpu_dma_latency at US µs during the run (the exchange waits on other "
        "processes' wake-ups, which an idle CPU in a deep C-state slows down)",
    )
    a = ap.parse_args(argv)
    held = None
    if a.dma_latency is not None:
        from grc_hil.runtime.rt import RTConfig, RTError, apply

        try:
            held = apply(RTConfig(cpu_dma_latency_us=a.dma_latency, required=True))
        except RTError as exc:
            print(f"bench_bus: error: {exc}", file=sys.stderr)
            return 2
    try:
        return _run(a)
    finally:
        if held is not None:
            held.release()


def _run(a) -> int:
    codec, ref, fast, nframes = bench_codec(a.cycles)
    virt = bench_virtual(a.cycles)
    ecat, echo, lock, lost, size = bench_ecat(a.cycles)
    res = {
        "schema": "grc-hil/bench-bus/1",
        "cycles": a.cycles,
        "can_codec_cycle": {
            **codec,
            "frames": nframes,
            "target_us": 30.0,
            "meets_target": codec["p50_us"] <= 30.0,
        },
        "codec_only_cycle": {**fast, "frames": 6},
        "cantools_only_cycle": {**ref, "frames": 6},
        "python_can_virtual_cycle": {**virt, "frames": 6},
        "ecat_udp_exchange": {**ecat, "bytes": size, "lost_cycles": lost},
        "udp_echo_same_size": {**echo, "bytes": size},
        "ecat_over_echo_p50": round(ecat["p50_us"] / echo["p50_us"], 2) if echo["p50_us"] else None,
        "ecat_over_echo_p99": round(ecat["p99_us"] / echo["p99_us"], 2) if echo["p99_us"] else None,
        "ecat_udp_lockstep_cycle": lock,
        "cpu_dma_latency_us": a.dma_latency,
        "load_avg_1min": os.getloadavg()[0],
    }
    if a.json:
        print(json.dumps(res))
        return 0
    rows = [
        ("CAN codec, one PMSM cycle (both drivers)", codec, f"{nframes} frames"),
        ("  of which DBC codec alone (encode+decode)", fast, "6 frames"),
        ("cantools encode+decode, same frames", ref, "6 frames"),
        ("python-can virtual send+recv, same frames", virt, "6 frames"),
        ("ecat-udp exchange (slave in another process)", ecat, f"{size} B"),
        ("bare UDP echo, same size, same layout", echo, f"{size} B"),
        ("ecat-udp lockstep cycle (one thread)", lock, f"{size} B"),
    ]
    print(f"{'what':<48} {'p50 µs':>9} {'p99 µs':>9}  note")
    for name, s, note in rows:
        print(f"{name:<48} {s['p50_us']:>9.1f} {s['p99_us']:>9.1f}  {note}")
    print(
        f"ecat-udp / UDP echo: p50 x{res['ecat_over_echo_p50']}, p99 x{res['ecat_over_echo_p99']}; "
        f"lost cycles {lost}; codec target 30 µs: {'met' if codec['p50_us'] <= 30 else 'NOT met'}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
