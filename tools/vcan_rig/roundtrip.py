"""Cross-process CAN round trip on a SocketCAN channel (default vcan0).

A child process echoes every frame with ID 0x100 back as ID 0x101; this
process sends N frames one at a time and times each reply.  Prints one JSON
object with the percentiles in microseconds.  Run it where vcan0 exists:

    tools/vcan-rig -- python tools/vcan_rig/roundtrip.py --count 2000
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import can

ECHO = """
import sys, can
with can.Bus(interface="socketcan", channel=sys.argv[1],
             can_filters=[{"can_id": 0x100, "can_mask": 0x7FF, "extended": False}]) as bus:
    print("ready", flush=True)
    while True:
        m = bus.recv(timeout=30)
        if m is None or m.dlc == 0:
            break
        bus.send(can.Message(arbitration_id=0x101, data=m.data, is_extended_id=False))
"""


def percentile(sorted_values: list[float], q: float) -> float:
    i = min(len(sorted_values) - 1, max(0, round(q * (len(sorted_values) - 1))))
    return sorted_values[i]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--channel", default="vcan0")
    ap.add_argument("--count", type=int, default=2000)
    ap.add_argument("--warmup", type=int, default=50)
    a = ap.parse_args()
    child = subprocess.Popen([sys.executable, "-c", ECHO, a.channel], stdout=subprocess.PIPE, text=True)
    rtts = []
    lost = 0
    try:
        with can.Bus(
            interface="socketcan",
            channel=a.channel,
            can_filters=[{"can_id": 0x101, "can_mask": 0x7FF, "extended": False}],
        ) as bus:
            if child.stdout.readline().strip() != "ready":
                print("echo process failed to start", file=sys.stderr)
                return 1
            for i in range(a.warmup + a.count):
                payload = i.to_bytes(4, "little") + b"\x00" * 4
                t0 = time.perf_counter_ns()
                bus.send(can.Message(arbitration_id=0x100, data=payload, is_extended_id=False))
                r = bus.recv(timeout=2.0)
                t1 = time.perf_counter_ns()
                if r is None or bytes(r.data) != payload:
                    lost += 1
                    continue
                if i >= a.warmup:
                    rtts.append((t1 - t0) / 1000.0)
            bus.send(can.Message(arbitration_id=0x100, data=b"", is_extended_id=False))
        child.wait(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    rtts.sort()
    print(
        json.dumps(
            {
                "channel": a.channel,
                "count": len(rtts),
                "lost": lost,
                "rtt_us": {
                    k: round(percentile(rtts, q), 1) for k, q in (("p50", 0.5), ("p90", 0.9), ("p99", 0.99))
                }
                | {"max": round(rtts[-1], 1)},
            }
        )
    )
    return 0 if rtts and lost == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
