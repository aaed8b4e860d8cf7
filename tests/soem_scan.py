"""An SOEM master (pysoem) that knows nothing of grc-hil: scan, configure, run, report.

Usage: python soem_scan.py IFNAME [--cycles N] [--remap] [--dc]

Scans the segment on IFNAME, reads each slave's identity from its SII (config_init) and
over CoE (0x1018), lists its object dictionary through SDO information, uploads a string
longer than a mailbox (segmented), provokes an SDO abort, optionally remaps the first
slave's TxPDO through SDOs (ETG.1020 order) before config_map, optionally configures
distributed clocks (config_dc: receive times, offsets and delays; then the reference
clock's system time in every frame) and reads back each slave's DC registers, brings the
segment to OP,
walks every CiA 402 drive to Operation enabled through the process data and counts the
cycles whose working counter is the expected one. Prints one JSON object.

Imports pysoem only: this is the "unmodified master" of the tests.
"""

import json
import struct
import sys
import time

import pysoem


def text(b):
    return b.decode() if isinstance(b, bytes) else b


def main(argv):
    ifname = argv[0]
    cycles = int(argv[argv.index("--cycles") + 1]) if "--cycles" in argv else 2000
    remap = "--remap" in argv
    dc = "--dc" in argv
    t = pysoem.settings.timeouts
    # a loaded 2-core machine: generous frame, mailbox and state timeouts (µs)
    t.ret, t.safe, t.eeprom = 50_000, 100_000, 100_000
    t.tx_mailbox, t.rx_mailbox, t.state = 200_000, 500_000, 5_000_000
    m = pysoem.Master()
    m.open(ifname)
    out = {"found": m.config_init(), "slaves": []}
    for s in m.slaves:
        ident = [struct.unpack("<I", s.sdo_read(0x1018, k))[0] for k in (1, 2, 3)]
        od = s.od
        try:
            s.sdo_read(0x5FFE, 0)
            abort = None
        except pysoem.SdoError as exc:
            abort = exc.abort_code
        out["slaves"].append(
            {
                "name": text(s.name),
                "man": s.man,
                "id": s.id,
                "rev": s.rev,
                "coe_identity": ident,
                "coe_name": s.sdo_read(0x1008, 0).decode(),
                "objects": [o.index for o in od],
                "object_names": {hex(o.index): text(o.name) for o in od},
                "entries_1018": [text(e.name) for e in next(o for o in od if o.index == 0x1018).entries],
                "long_string": len(s.sdo_read(0x2FFF, 0, 2048)),
                "abort": abort,
            }
        )
    if remap:
        first = m.slaves[0]

        def setup(_pos):
            # TxPDO 0x1A00: statusword and position only
            first.sdo_write(0x1C13, 0, b"\x00")
            first.sdo_write(0x1A00, 0, b"\x00")
            first.sdo_write(0x1A00, 1, struct.pack("<I", 0x60410010))
            first.sdo_write(0x1A00, 2, struct.pack("<I", 0x60640020))
            first.sdo_write(0x1A00, 0, b"\x02")
            first.sdo_write(0x1C13, 1, struct.pack("<H", 0x1A00))
            first.sdo_write(0x1C13, 0, b"\x01")

        first.config_func = setup
    out["iomap"] = m.config_map()
    if dc:
        out["dc"] = bool(m.config_dc())
        regs = []
        for s in m.slaves:
            # 0x0900 receive times ports 0/1, 0x0918 processing unit, 0x0920 offset, 0x0928 delay
            rt = struct.unpack("<II", s._fprd(0x0900, 8, 50_000))
            unit, offset = struct.unpack("<QQ", s._fprd(0x0918, 16, 50_000))
            (delay,) = struct.unpack("<I", s._fprd(0x0928, 4, 50_000))
            regs.append({"receive": list(rt), "unit": unit, "offset": offset, "delay": delay})
        out["dc_registers"] = regs
        out["dc_times"] = []
    out["sizes"] = [(len(s.output), len(s.input)) for s in m.slaves]
    out["safeop"] = m.state_check(pysoem.SAFEOP_STATE, 5_000_000)
    m.state = pysoem.OP_STATE
    m.send_processdata()
    m.receive_processdata(50_000)
    m.write_state()
    for _ in range(200):
        m.send_processdata()
        m.receive_processdata(50_000)
        if m.state_check(pysoem.OP_STATE, 50_000) == pysoem.OP_STATE:
            break
    out["op"] = m.read_state()
    out["states"] = [s.state for s in m.slaves]
    out["expected_wkc"] = m.expected_wkc
    good, statuswords = 0, []
    for k in range(cycles):
        for s in m.slaves:
            sw = struct.unpack_from("<H", bytes(s.input), 0)[0]
            # CiA 402: shutdown, switch on, enable operation, from the statusword
            cw = 0x06 if sw & 0x4F == 0x40 else 0x07 if sw & 0x6F == 0x21 else 0x0F
            o = bytearray(s.output)
            struct.pack_into("<H", o, 0, cw)
            s.output = bytes(o)
        m.send_processdata()
        if m.receive_processdata(50_000) == m.expected_wkc:
            good += 1
        if dc and k % (cycles // 10 or 1) == 0:
            out["dc_times"].append(m.dc_time)
        if k % 100 == 0:
            time.sleep(0.0005)
    statuswords = [struct.unpack_from("<H", bytes(s.input), 0)[0] for s in m.slaves]
    out["good_cycles"] = good
    out["statuswords"] = statuswords
    out["after"] = [(s.state, s.al_status) for s in m.slaves]
    if dc:
        # 0x092C system time difference: each slave's system time against the reference
        # clock's, which every process-data frame distributed (bit 31: the sign)
        diffs = []
        for s in m.slaves:
            (d,) = struct.unpack("<I", s._fprd(0x092C, 4, 50_000))
            diffs.append(-(d & 0x7FFFFFFF) if d & 0x80000000 else d)
        out["dc_diffs"] = diffs
    m.state = pysoem.INIT_STATE
    m.write_state()
    m.close()
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
