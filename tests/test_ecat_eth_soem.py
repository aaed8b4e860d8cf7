"""An unmodified SOEM master (pysoem, in its own process) against `grc-hil emulate` over
ecat-eth on a veth pair: scan, identity from the SII and over CoE, SDO information,
segmented transfers, PDO remapping through SDOs, OP, and the working counter of every cycle."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
from vethrig import ROOT, in_netns, needs_veth, veth_pair

from grc_hil.bus.esc.device import load_descriptions
from grc_hil.bus.esc.segment import HOP_NS

pytest.importorskip("pysoem")

SCAN = os.path.join(ROOT, "tests", "soem_scan.py")
CLI = [sys.executable, "-m", "grc_hil.cli"]


def start_emulator(slave_if, ns, profile="pmsm_linear_eda", slaves=1, extra="", args=()):
    cmd = CLI + [
        "emulate",
        profile,
        "--bus",
        f"ecat-eth:ifname={slave_if}{extra}",
        "--slaves",
        str(slaves),
        "--duration",
        "120",
        *args,
    ]
    emu = subprocess.Popen(in_netns(ns, cmd), cwd=ROOT, stdout=subprocess.PIPE, text=True)
    line = emu.stdout.readline()
    if not line.startswith("emulating"):
        emu.kill()
        raise AssertionError(f"emulator did not start: {line!r}")
    return emu


def stop(proc):
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def scan(master_if, *args, timeout=180):
    r = subprocess.run(
        [sys.executable, SCAN, master_if, *args], capture_output=True, text=True, timeout=timeout, cwd="/"
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@needs_veth
@pytest.mark.slow
def test_soem_scans_maps_and_runs_two_emulated_drives_in_op():
    desc = load_descriptions()["electric_drive"]
    with veth_pair(netns=True) as (master, slave, ns):
        # the slaves' watchdog above this machine's stalls: every cycle must count
        emu = start_emulator(slave, ns, slaves=2, extra=",watchdog_ms=3000")
        try:
            out = scan(master, "--cycles", "2000")
        finally:
            stop(emu)
    assert out["found"] == 2
    img = desc.image
    for s in out["slaves"]:
        assert s["name"] == desc.name == s["coe_name"]
        assert (s["man"], s["id"], s["rev"]) == (desc.vendor_id, desc.product_code, desc.revision)
        assert s["coe_identity"] == [desc.vendor_id, desc.product_code, desc.revision]
        # SDO information: the CiA 402 objects the issue lists, with their names
        for index in (
            0x1000,
            0x1018,
            0x1C12,
            0x1C13,
            0x1600,
            0x1A00,
            0x6040,
            0x6041,
            0x6060,
            0x6061,
            0x6064,
            0x606C,
            0x6077,
            0x6071,
            0x607A,
            0x60FF,
        ):
            assert index in s["objects"], hex(index)
        assert s["object_names"]["0x6041"] == "statusword"
        assert s["entries_1018"][1:5] == ["Vendor ID", "Product code", "Revision", "Serial number"]
        assert s["long_string"] > 128  # longer than the mailbox: segmented upload
        assert s["abort"] == 0x06020000  # object does not exist
    assert out["sizes"] == [[img.out_size, img.in_size]] * 2
    assert out["iomap"] == 2 * img.size
    assert out["safeop"] == 4 and out["op"] == 8 and out["states"] == [8, 8]
    assert out["expected_wkc"] == 6  # per slave: +1 inputs read, +2 outputs written
    assert out["good_cycles"] == 2000
    # the CiA 402 drives behind the slaves walked to Operation enabled through the PDOs
    assert [sw & 0x6F for sw in out["statuswords"]] == [0x27, 0x27]
    assert out["after"] == [[8, 0], [8, 0]]


@needs_veth
@pytest.mark.slow
def test_soem_remaps_the_txpdo_through_sdos():
    desc = load_descriptions()["hydraulic_valve"]
    with veth_pair() as (master, slave, ns):
        emu = start_emulator(slave, ns, profile="hda_cylinder", extra=",watchdog_ms=3000")
        try:
            out = scan(master, "--cycles", "300", "--remap")
        finally:
            stop(emu)
    # statusword (16 bits) and position (32 bits) only, read back by SOEM over CoE
    assert out["sizes"] == [[desc.image.out_size, 6]]
    assert out["good_cycles"] == 300 and out["states"] == [8]
    assert out["statuswords"][0] & 0x6F == 0x27


@needs_veth
@pytest.mark.slow
@pytest.mark.skipif(shutil.which("tshark") is None, reason="no tshark (Debian package tshark)")
def test_tshark_dissects_every_frame_on_the_master_interface(tmp_path):
    pcap = tmp_path / "ecat.pcapng"
    with veth_pair() as (master, slave, ns):
        emu = start_emulator(slave, ns, extra=",watchdog_ms=3000")
        cap = subprocess.Popen(
            ["tshark", "-i", master, "-w", str(pcap), "-q"], stderr=subprocess.PIPE, text=True
        )
        try:
            while "Capturing on" not in (line := cap.stderr.readline()):
                assert line, "tshark did not start capturing"
            out = scan(master, "--cycles", "200")
            time.sleep(0.5)
        finally:
            cap.send_signal(signal.SIGINT)
            cap.wait(timeout=20)
            stop(emu)
    assert out["good_cycles"] == 200

    def count(display_filter):
        r = subprocess.run(["tshark", "-r", str(pcap), "-Y", display_filter], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        return len(r.stdout.splitlines())

    total = count("frame")
    assert total > 400  # the scan, the mailboxes, 200 cycles, both ways
    assert count("ecat") == total  # every frame is EtherCAT ...
    assert count("_ws.malformed") == 0  # ... and none is malformed
    assert count("ecat_mailbox.coe") > 0  # the CoE mailboxes dissect as CoE
    r = subprocess.run(
        ["tshark", "-r", str(pcap), "-T", "fields", "-e", "ecat.cmd"], capture_output=True, text=True
    )
    cmds = {int(c, 0) for line in r.stdout.split() for c in line.split(",") if c}
    assert {1, 2, 4, 5, 7, 8, 12} <= cmds, cmds  # APRD APWR FPRD FPWR BRD BWR LRW


@needs_veth
@pytest.mark.slow
def test_soem_configures_distributed_clocks_and_runs_in_op():
    with veth_pair() as (master, slave, ns):
        emu = start_emulator(slave, ns, slaves=2, extra=",watchdog_ms=3000")
        try:
            out = scan(master, "--cycles", "500", "--dc")
        finally:
            stop(emu)
    assert out["dc"] is True  # config_dc found DC slaves (ESC feature bit 2)
    regs = out["dc_registers"]
    # the receive times SOEM latched give the propagation delay of one hop to the second
    # slave; the first is the reference clock
    assert [r["delay"] for r in regs] == [0, HOP_NS]
    assert regs[0]["receive"][1] - regs[0]["receive"][0] == 2 * HOP_NS  # out and back
    # offsets put every slave's system time on the master's clock at the latch
    assert len({r["unit"] + r["offset"] for r in regs}) == 1
    assert out["safeop"] == 4 and out["op"] == 8 and out["states"] == [8, 8]
    assert out["good_cycles"] == 500  # the FRMW of the reference clock's time does not count
    times = out["dc_times"]
    assert all(b > a for a, b in zip(times, times[1:])), times  # read from the reference each frame
    # the second slave's system time against the reference clock's distributed time
    assert abs(out["dc_diffs"][1]) <= 10, out["dc_diffs"]
    assert out["after"] == [[8, 0], [8, 0]]
