"""CAN traces of a sim (`--can-log`), read back with python-can and decoded with the DBCs;
a sim that would put emulated drive frames on a real bus is refused."""

from __future__ import annotations

import collections
import os

import can
import cantools
import pytest

from grc_hil.bus.spec import real_bus_reason
from grc_hil.cli import main
from grc_hil.data import data_dir

DBC = os.path.join(data_dir("drivers"), "electric_drive.dbc")


def _sim(tmp_path, capsys, *extra):
    code = main(["sim", "pmsm_linear_eda", "--duration", "0.2", *extra])
    return code, capsys.readouterr()


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log", ".csv", ".mf4"])
def test_sim_trace_reads_back_and_decodes_with_the_dbc(tmp_path, capsys, suffix):
    path = tmp_path / f"t{suffix}"
    code, out = _sim(tmp_path, capsys, "--can-log", str(path))
    assert code == 0, out.err
    import re

    bus = re.search(r"bus: (\d+) out, (\d+) in", out.out)
    sent, received = int(bus[1]), int(bus[2])
    assert f"can-log: {path} ({sent + received} frames)" in out.out
    db = cantools.database.load_file(DBC)
    by_name = collections.Counter()
    for msg in can.LogReader(str(path)):
        if msg.is_error_frame:
            continue
        m = db.get_message_by_frame_id(msg.arbitration_id)
        decoded = m.decode(bytes(msg.data))
        by_name[m.name] += 1
        if m.name == "CMD_DQ":
            assert -170.0 <= decoded["u_q"] <= 170.0  # the profile's limits, clipped before write
    # 200 cycles (and the loop's start-up ones): one command frame out, five sensor frames in
    assert by_name["CMD_DQ"] == sent >= 200
    for name in ("DRIVE_POSITION", "DRIVE_VELOCITY", "DRIVE_PHASE_CURRENTS", "DRIVE_STATUS"):
        assert sent - 2 <= by_name[name] <= sent, by_name
    assert sum(by_name.values()) == sent + received


@pytest.mark.parametrize("suffix", [".mf4", ".blf", ".asc"])
def test_a_trace_after_hundreds_of_sims_in_one_process(tmp_path, capsys, monkeypatch, suffix):
    """Each lockstep pair gets a private virtual channel; its name must not read as a
    channel number (MF4 keeps it in a byte), however many pairs the process opened."""
    import itertools

    import grc_hil.bus

    monkeypatch.setattr(grc_hil.bus, "_SEQ", itertools.count(300))
    path = tmp_path / f"t{suffix}"
    code, out = _sim(tmp_path, capsys, "--can-log", str(path))
    assert code == 0, out.err
    assert "ended in" not in out.out
    channels = {msg.channel for msg in can.LogReader(str(path)) if not msg.is_error_frame}
    assert len(channels) == 1 and channels != {300}, channels


def test_blf_trace_keeps_directions(tmp_path, capsys):
    path = tmp_path / "t.blf"
    assert _sim(tmp_path, capsys, "--can-log", str(path))[0] == 0
    db = cantools.database.load_file(DBC)
    sent = {m.frame_id for m in db.messages if "CONTROLLER" in m.senders}
    for msg in can.BLFReader(str(path)):
        assert msg.is_rx == (msg.arbitration_id not in sent), hex(msg.arbitration_id)


def test_trace_with_json_keeps_stdout_one_object(tmp_path, capsys):
    import json

    code, out = _sim(tmp_path, capsys, "--can-log", str(tmp_path / "t.log"), "--json")
    assert code == 0
    json.loads(out.out)
    assert "can-log:" in out.err


@pytest.mark.parametrize(
    "name,msg",
    [
        ("t.xyz", "unknown trace format '.xyz'"),
        ("missing/t.blf", "does not exist"),
    ],
)
def test_bad_trace_file_is_one_line(tmp_path, capsys, name, msg):
    code, out = _sim(tmp_path, capsys, "--can-log", str(tmp_path / name))
    assert code == 2
    assert msg in out.err and len(out.err.strip().splitlines()) == 1 and "Traceback" not in out.err


def test_trace_needs_a_can_bus(tmp_path, capsys):
    code, out = _sim(tmp_path, capsys, "--can-log", str(tmp_path / "t.blf"), "--bus", "inproc")
    assert code == 2 and "needs a CAN bus" in out.err


def test_sim_refuses_a_bus_that_is_not_virtual(tmp_path, capsys):
    code, out = _sim(tmp_path, capsys, "--bus", "pcan:channel=PCAN_USBBUS1")
    assert code == 2 and "--allow-real-bus" in out.err and len(out.err.strip().splitlines()) == 1


class FakeIp:
    def __init__(self, kind):
        self.kind = kind

    def __call__(self, channel):
        return self.kind


@pytest.mark.parametrize(
    "spec,kind,real",
    [
        ("virtual", None, False),
        ("inproc", None, False),
        ("ecat-udp", None, False),
        ("socketcan:channel=vcan0", "vcan", False),
        ("socketcan:channel=vxcan1", "vxcan", False),
        ("socketcan:channel=can0", "can", True),
        ("socketcan:channel=can0", None, True),  # cannot tell: refuse
        ("kvaser:channel=0", None, True),
        ("pysoem:ifname=eth0", None, True),
        ("ecat-eth:ifname=eth0", None, True),
    ],
)
def test_real_bus_reason(spec, kind, real):
    why = real_bus_reason(spec, link_kind=FakeIp(kind))
    assert (why is not None) == real, why


def test_sim_on_a_socketcan_link_that_is_not_vcan_is_refused(monkeypatch, capsys):
    # loopback exists on every Linux host and is not a CAN link at all
    code = main(["sim", "pmsm_linear_eda", "--duration", "0.1", "--bus", "socketcan:channel=lo"])
    err = capsys.readouterr().err
    assert code == 2 and "lo" in err and "--allow-real-bus" in err


@pytest.mark.vcan
def test_sim_on_vcan0_traces_what_candump_sees(tmp_path):
    """Over a real SocketCAN vcan0 (the vcan rig), the trace of a sim holds the frames
    candump records on the interface."""
    import shutil
    import signal
    import subprocess
    import time

    assert shutil.which("candump"), "can-utils missing in the rig"
    dump_path = tmp_path / "candump.log"
    trace = tmp_path / "trace.log"
    with open(dump_path, "w") as out:
        # a large receive buffer: the lockstep sim sends faster than real time, and on the
        # rig's one CPU candump may not run until the sim is done: all of its frames (10⁴,
        # each skb about 1 KiB of buffer) must fit (8 MiB lost some on a loaded host)
        dump = subprocess.Popen(["stdbuf", "-oL", "candump", "-L", "-r", "67108864", "vcan0"], stdout=out)
        try:
            # candump is listening once it records a marker frame (0x7FF, not in the DBC)
            with can.Bus(interface="socketcan", channel="vcan0") as marker:
                deadline = time.monotonic() + 20
                while "7FF#" not in dump_path.read_text():
                    assert time.monotonic() < deadline, "candump never started"
                    marker.send(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"\x01"))
                    time.sleep(0.2)
            code = main(
                [
                    "sim",
                    "pmsm_linear_eda",
                    "--duration",
                    "0.3",
                    "--bus",
                    "socketcan:channel=vcan0",
                    "--can-log",
                    str(trace),
                ]
            )
            time.sleep(0.5)
        finally:
            dump.send_signal(signal.SIGINT)  # candump flushes and exits
            dump.wait(timeout=10)
    assert code == 0

    def frames(path):
        return collections.Counter(
            (m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(path)) if m.arbitration_id != 0x7FF
        )

    traced, dumped = frames(trace), frames(dump_path)
    assert sum(traced.values()) > 1000
    assert not traced - dumped  # nothing in the trace that was not on the bus
    # the trace is the controller's view: the one sensor update the emulator sends after the
    # last cycle, which nobody reads, is on the bus only
    untraced = dumped - traced
    assert sum(untraced.values()) <= 5 and all(0x180 <= fid <= 0x18F for fid, _ in untraced), untraced


def test_mf4_trace_without_asammdf_says_what_to_install(tmp_path, capsys, monkeypatch):
    """python-can writes .mf4 through asammdf (the `trace` extra; the test extra has it, so
    the .mf4 trace above is read back in CI). Where it is missing, `sim` says what to install,
    in one line, before the run."""
    import can.io.mf4

    monkeypatch.setattr(can.io.mf4, "asammdf", None)  # what python-can sees without asammdf
    path = tmp_path / "t.mf4"
    code, out = _sim(tmp_path, capsys, "--can-log", str(path))
    assert code == 2 and "grc-hil[trace]" in out.err and len(out.err.strip().splitlines()) == 1
    assert "Traceback" not in out.err and not path.exists()
