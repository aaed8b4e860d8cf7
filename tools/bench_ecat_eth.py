#!/usr/bin/env python3
"""Exchange cost per cycle on a veth pair, as ratios to a bare raw-socket echo, in one run.

    sudo python tools/bench_ecat_eth.py [--cycles 5000] [--json]

Three round trips of the same EtherCAT frame (one LRW over the drive's process image), the
far end in its own process each time:

* echo: a raw-socket process that sends every EtherCAT frame back unchanged (the floor:
  two packet-socket hops and a Python process wake-up);
* esc: the emulated slave (`grc-hil emulate pmsm_linear_eda --bus ecat-eth:...`), brought to
  OP by SOEM first, answering the same frame from a Python raw-socket master;
* soem: pysoem's send_processdata + receive_processdata against that slave.

Prints p50 and p99 per cycle and the ratios to the echo's p50 measured in this run.
"""

from __future__ import annotations

import json
import os
import socket
import struct
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RIG = os.path.join(ROOT, "tools", "veth-rig")
ETH_P_ECAT = 0x88A4

ECHO = r"""
import socket, sys
s = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(0x88A4))
s.bind((sys.argv[1], 0))
print("ready", flush=True)
buf = bytearray(2048)
while True:
    n, addr = s.recvfrom_into(buf)
    if addr[2] != 4:
        s.send(buf[:n])
"""


def lrw_frame(size: int, idx: int = 0) -> bytes:
    eth = b"\xff" * 6 + b"\x01" * 6 + struct.pack(">H", ETH_P_ECAT)
    dg = struct.pack("<BBIHH", 12, idx, 0, size, 0) + bytes(size) + b"\x00\x00"
    return (eth + struct.pack("<H", len(dg) | 0x1000) + dg).ljust(60, b"\x00")


def raw_round_trips(ifname: str, frame: bytes, cycles: int) -> list[float]:
    s = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ECAT))
    s.bind((ifname, 0))
    s.settimeout(1.0)
    out = []
    buf = bytearray(2048)
    for _ in range(cycles):
        t0 = time.perf_counter()
        s.send(frame)
        while True:
            _, addr = s.recvfrom_into(buf)
            if addr[2] != 4:
                break
        out.append(time.perf_counter() - t0)
    s.close()
    return out


def stats(xs: list[float]) -> dict:
    xs = sorted(xs)
    return {"p50_us": xs[len(xs) // 2] * 1e6, "p99_us": xs[int(len(xs) * 0.99)] * 1e6}


def main(argv: list[str]) -> int:
    cycles = int(argv[argv.index("--cycles") + 1]) if "--cycles" in argv else 5000
    import pysoem

    from grc_hil.bus.esc.device import load_descriptions

    img = load_descriptions()["electric_drive"].image
    frame = lrw_frame(img.size)
    master, slave = subprocess.run(
        [sys.executable, RIG, "up"], capture_output=True, text=True, check=True
    ).stdout.split()[:2]
    res: dict = {"cycles": cycles, "frame_bytes": len(frame)}
    try:
        echo = subprocess.Popen([sys.executable, "-c", ECHO, slave], stdout=subprocess.PIPE, text=True)
        echo.stdout.readline()
        res["echo"] = stats(raw_round_trips(master, frame, cycles))
        echo.kill()
        echo.wait()
        emu = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "grc_hil.cli",
                "emulate",
                "pmsm_linear_eda",
                "--quiet",
                "--bus",
                f"ecat-eth:ifname={slave},watchdog_ms=5000",
                "--duration",
                "600",
            ],
            cwd=ROOT,
        )
        try:
            time.sleep(2.0)
            t = pysoem.settings.timeouts
            t.ret, t.state, t.rx_mailbox = 50_000, 5_000_000, 500_000
            m = pysoem.Master()
            m.open(master)
            m.config_init()
            m.config_map()
            m.state_check(pysoem.SAFEOP_STATE, 5_000_000)
            m.state = pysoem.OP_STATE
            m.write_state()
            for _ in range(100):
                m.send_processdata()
                m.receive_processdata(50_000)
                if m.state_check(pysoem.OP_STATE, 20_000) == pysoem.OP_STATE:
                    break
            soem = []
            bad = 0
            for _ in range(cycles):
                t0 = time.perf_counter()
                m.send_processdata()
                if m.receive_processdata(50_000) != m.expected_wkc:
                    bad += 1
                soem.append(time.perf_counter() - t0)
            res["soem"] = stats(soem)
            res["soem_wkc_errors"] = bad
            res["esc"] = stats(raw_round_trips(master, frame, cycles))
            m.close()
        finally:
            emu.terminate()
            emu.wait()
    finally:
        subprocess.run([sys.executable, RIG, "down", master], capture_output=True)
    floor = res["echo"]["p50_us"]
    res["ratio_esc_to_echo"] = res["esc"]["p50_us"] / floor
    res["ratio_soem_to_echo"] = res["soem"]["p50_us"] / floor
    if "--json" in argv:
        print(json.dumps(res))
        return 0
    print(f"{cycles} cycles, {len(frame)}-byte frame (one LRW of {img.size} bytes), veth pair")
    for k, what in (
        ("echo", "raw-socket echo process"),
        ("esc", "emulated ESC, raw-socket master"),
        ("soem", "emulated ESC, pysoem send+receive_processdata"),
    ):
        r = res[k]
        print(
            f"  {what:48s} p50 {r['p50_us']:7.1f} us  p99 {r['p99_us']:8.1f} us  x{r['p50_us'] / floor:.2f}"
        )
    print(f"  wrong working counters under pysoem: {res['soem_wkc_errors']}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
