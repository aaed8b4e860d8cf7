"""Several axes on one EtherCAT segment: `grc-hil run` with two axes over `soem:` buses that
name one interface (slave=1, slave=2) against `grc-hil emulate --slaves 2` over ecat-eth on a
veth pair. One master, one process-data frame per cycle for both slaves (counted on the
master's end with a packet socket), both axes track as a single axis does, and killing the
emulator faults both."""

import json
import select
import signal
import socket
import struct
import subprocess
import sys
import threading
import time

import pytest
import yaml
from rig import (
    MAX_AGE_PERIODS,
    SAFETY,
    SLAVE_WATCHDOG_MS,
    check_tracking,
    errors,
    mcap_messages,
    mcap_states,
    slow_profile,
    wait_announced,
    wait_ready,
)
from vethrig import ROOT, needs_veth, veth_pair

from grc_hil.bus.esc.device import description_for

pytest.importorskip("pysoem")

CLI = [sys.executable, "-m", "grc_hil.cli"]
RATE, SECONDS = 200, 4.0
ETH_P_ALL, ETH_P_ECAT, PACKET_OUTGOING, LRW = 0x0003, 0x88A4, 4, 12


class FrameCounter:
    """Every EtherCAT frame the master sends on IF (a packet socket on the master's end):
    the number of frames and, for each, its datagrams' (command, data length)."""

    def __init__(self, ifname):
        self.sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
        self.sock.bind((ifname, 0))
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.frames: list[list[tuple[int, int]]] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        while not self._stop.is_set():
            if not select.select([self.sock], [], [], 0.05)[0]:
                continue
            buf, addr = self.sock.recvfrom(2048)
            if addr[2] != PACKET_OUTGOING or struct.unpack_from(">H", buf, 12)[0] != ETH_P_ECAT:
                continue  # the slaves' replies (outgoing frames reach only an ETH_P_ALL socket)
            dgs, pos = [], 16
            while pos + 12 <= len(buf):
                cmd, ln = buf[pos], struct.unpack_from("<H", buf, pos + 6)[0]
                dgs.append((cmd, ln & 0x7FF))
                pos += 12 + (ln & 0x7FF)
                if not ln & 0x8000:
                    break
            self.frames.append(dgs)

    def stop(self):
        time.sleep(0.2)
        self._stop.set()
        self._t.join(timeout=5)
        self.sock.close()
        return self.frames


def two_axis_config(tmp_path, master, prof, axes=("left", "right"), timeout_ms=20, lost_streak=None):
    cfg = tmp_path / "run.yaml"
    cfg.write_text(
        yaml.safe_dump(
            {
                "node": "t",
                "loop": {"rate_hz": RATE, "spin_s": 0.0},
                "realtime": {"gc": "idle"},
                "axes": [
                    {
                        "name": name,
                        "profile": prof,
                        # bring-up timeouts (SDOs, states) for a loaded machine
                        "bus": f"soem:ifname={master},slave={k + 1},timeout_ms={timeout_ms},"
                        "state_timeout_ms=5000",
                        "safety": {"lost_streak": lost_streak or SAFETY["lost_streak"]},
                    }
                    for k, name in enumerate(axes)
                ],
            }
        )
    )
    return cfg


def start_emulator(prof, slave_if, slaves, watchdog_ms=SLAVE_WATCHDOG_MS, seconds=SECONDS + 30):
    emu = subprocess.Popen(
        CLI
        + ["emulate", prof, "--bus", f"ecat-eth:ifname={slave_if},watchdog_ms={watchdog_ms}"]
        + ["--slaves", str(slaves), "--duration", str(seconds), "--json"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    wait_announced(emu)
    return emu


def run_daemon(cfg, log, seconds=SECONDS):
    return subprocess.Popen(
        CLI + ["run", str(cfg), "--duration", str(seconds), "--mcap", str(log), "--json"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def finish(run, emu, seconds=SECONDS):
    out, err = run.communicate(timeout=seconds + 60)
    if emu.poll() is None:
        emu.send_signal(signal.SIGTERM)
    emu.communicate(timeout=20)
    assert run.returncode == 0, err
    summary = json.loads(out)
    summary["stderr"] = err
    return summary


def events(log):
    return [
        e.get("message", "")
        for e in mcap_messages(log, "/grc/events")
        if e.get("level", 0) >= 3 and "overrun" not in e.get("message", "")
    ]


@needs_veth
@pytest.mark.slow
def test_two_axes_share_one_segment_one_frame_per_cycle_and_track_like_one(tmp_path, capsys):
    prof = slow_profile(tmp_path, RATE, MAX_AGE_PERIODS)
    img = description_for("hda_motor_valve").image
    log = tmp_path / "two.mcap"
    with veth_pair() as (master, slave, _):
        emu = start_emulator(prof, slave, 2)
        counter = FrameCounter(master)
        try:
            summary = finish(run_daemon(two_axis_config(tmp_path, master, prof), log), emu)
        finally:
            frames = counter.stop()
    summary["events"] = events(log)
    medians = []
    for axis in ("left", "right"):
        check_tracking(
            {**summary, "faults": {"wheel": summary["faults"][axis]}},
            mcap_states(log, axis),
            RATE,
            SECONDS,
            statistic="median",  # two plants in one emulator: host stalls make RMS excursions
        )
        medians.append(errors(capsys.readouterr().out)[1])
    cycles = summary["timing"]["cycles"]
    pd = [f for f in frames if any(cmd == LRW for cmd, _ in f)]
    # every process-data frame is one LRW carrying both slaves' images
    assert all(f == [(LRW, 2 * img.size)] for f in pd), {tuple(f) for f in pd}
    # one frame per loop cycle for both axes (the bring-up's few exchanges and the frame of
    # the stop besides); a master per axis would send two
    assert cycles >= RATE and cycles <= len(pd) <= cycles + 25, (cycles, len(pd))

    # the same profile as the only axis on its segment, in the same test
    log1 = tmp_path / "one.mcap"
    with veth_pair() as (master, slave, _):
        emu = start_emulator(prof, slave, 1)
        cfg = two_axis_config(tmp_path, master, prof, axes=("wheel",))
        one = finish(run_daemon(cfg, log1), emu)
    one["events"] = events(log1)
    check_tracking(one, mcap_states(log1, "wheel"), RATE, SECONDS)
    single = errors(capsys.readouterr().out)[1]
    print(f"ground-speed error, median: two axes on one segment {medians}, one axis {single:.2f} cm/s")
    print(f"{cycles} loop cycles, {len(pd)} process-data frames, {len(frames)} frames sent in all")
    for m in medians:
        assert m <= 1.5 * single + 0.3, (medians, single)


@needs_veth
@pytest.mark.slow
def test_killing_the_emulator_faults_both_axes_of_the_segment(tmp_path):
    # sensors stale only after 2 s: five lost cycles (20 ms receive timeout each) name the
    # fault first by design, however the machine's load delays the loop
    prof = slow_profile(tmp_path, RATE, 400)
    log = tmp_path / "run.mcap"
    seconds = 8.0
    with veth_pair() as (master, slave, _):
        emu = start_emulator(prof, slave, 2, watchdog_ms=1000, seconds=seconds + 30)
        run = run_daemon(two_axis_config(tmp_path, master, prof, lost_streak=5), log, seconds)
        started = wait_ready(run)
        time.sleep(0.5)
        emu.kill()
        summary = finish(run, emu, seconds)
        summary["stderr"] = "".join(started) + summary["stderr"]
    text = " | ".join(events(log))
    print(text)
    assert summary["faults"]["left"] >= 1 and summary["faults"]["right"] >= 1, (summary, text)
    for axis in ("left", "right"):
        first = [
            e["file"]
            for e in mcap_messages(log, "/grc/events")
            if e.get("name") == f"t/{axis}" and e.get("level", 0) >= 4
        ]
        assert first and first[0] == "lost_cycles", (axis, first, text)
    # the silence went on: the AL state check (ecatcheck) found both slaves gone
    for k in (1, 2):
        assert f"slave {k} lost (no answer to the AL status read)" in summary["stderr"], summary["stderr"][
            -2000:
        ]


@needs_veth
@pytest.mark.slow
def test_daemon_master_with_dc_brings_two_axes_to_op_with_the_right_wkc(tmp_path):
    from grc_hil.bus import cia402
    from grc_hil.bus.soem import SoemBus

    img = description_for("hda_motor_valve").image
    identity = (description_for("hda_motor_valve").vendor_id, description_for("hda_motor_valve").product_code)
    prof = slow_profile(tmp_path, RATE, MAX_AGE_PERIODS)
    with veth_pair() as (master, slave, _):
        emu = start_emulator(prof, slave, 2, watchdog_ms=3000)
        try:
            axes = [
                SoemBus(
                    img, master, slave=k, timeout_ms=100, dc=True, identity=identity, state_timeout_ms=5000
                )
                for k in (0, 1)
            ]
            try:
                for a in axes:
                    a.start()
                seg = axes[0].segment
                assert seg is axes[1].segment and seg.dc_slaves
                assert seg.expected_wkc == 6
                times = []
                for k in range(400):
                    now = time.monotonic()
                    for a in axes:
                        a.read(now)
                    for a in axes:
                        a.write({}, now)
                    if k % 50 == 0:
                        times.append(seg.master.dc_time)
                    time.sleep(0.002)
                for a in axes:
                    h = a.health
                    # the working counter right in every frame that came back: the DC
                    # datagram of each frame (the reference clock's time to the others)
                    # changes nothing of that; a frame later than 100 ms (a stall of this
                    # loaded machine) is a lost cycle, not a wrong count, and rare
                    assert h.wkc_errors == 0 and h.decode_errors == 0, h.as_dict()
                    assert h.frames_in + h.lost_cycles == 400 and h.lost_cycles <= 20, h.as_dict()
                    assert a.seq.state == cia402.OPERATION_ENABLED
                assert all(b > a for a, b in zip(times, times[1:])), times
                # one frame per cycle for both axes: the first read's, then each cycle's writes
                # (the last one still in flight)
                assert seg.exchanges == 400 and seg.frames_sent == 401
            finally:
                for a in axes:
                    a.close()
        finally:
            emu.send_signal(signal.SIGTERM)
            emu.communicate(timeout=20)


def slow_pmsm(tmp_path, rate=RATE, max_age_periods=MAX_AGE_PERIODS):
    """The rotary PMSM profile at the wheel's rate (its own is 1 kHz), max ages as the wheel's."""
    return slow_profile(tmp_path, rate, max_age_periods, name="pmsm_rotary_eda", out="pmsm.yaml")


@needs_veth
@pytest.mark.slow
def test_a_wheel_and_a_pmsm_share_one_segment_each_with_its_own_image(tmp_path):
    wheel, pmsm = slow_profile(tmp_path, RATE, MAX_AGE_PERIODS), slow_pmsm(tmp_path)
    w_img, p_img = description_for("hda_motor_valve").image, description_for("pmsm_rotary").image
    assert w_img.size != p_img.size  # a hydraulic valve and a servo drive: two layouts
    log = tmp_path / "mixed.mcap"
    cfg = tmp_path / "run.yaml"
    with veth_pair() as (master, slave, _):
        emu = subprocess.Popen(
            CLI
            + ["emulate", wheel, pmsm, "--bus", f"ecat-eth:ifname={slave},watchdog_ms={SLAVE_WATCHDOG_MS}"]
            + ["--duration", str(SECONDS + 30), "--json"],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        wait_announced(emu)
        axes = []
        for k, (name, prof) in enumerate((("wheel", wheel), ("rotor", pmsm))):
            bus = f"soem:ifname={master},slave={k + 1},timeout_ms=20,state_timeout_ms=5000"
            axes.append({"name": name, "profile": prof, "bus": bus, "safety": SAFETY})
        cfg.write_text(
            yaml.safe_dump(
                {
                    "node": "t",
                    "loop": {"rate_hz": RATE, "spin_s": 0.0},
                    "realtime": {"gc": "idle"},
                    "axes": axes,
                }
            )
        )
        counter = FrameCounter(master)
        try:
            summary = finish(run_daemon(cfg, log), emu)
        finally:
            frames = counter.stop()
    summary["events"] = events(log)
    assert summary["faults"] == {"wheel": 0, "rotor": 0}, summary["events"]
    # the wheel tracks as it does alone; the PMSM ran its trajectory for the same cycles
    check_tracking(
        {**summary, "faults": {"wheel": 0}}, mcap_states(log, "wheel"), RATE, SECONDS, statistic="median"
    )
    rotor = [s for s in mcap_states(log, "rotor") if s["mode"] == "RUNNING"]
    assert len(rotor) >= RATE, len(rotor)
    # one LRW per cycle carries both slaves' images, each mapped by its own axis' PDOs
    pd = [f for f in frames if any(cmd == LRW for cmd, _ in f)]
    assert pd and all(f == [(LRW, w_img.size + p_img.size)] for f in pd), {tuple(f) for f in pd}
    cycles = summary["timing"]["cycles"]
    assert cycles <= len(pd) <= cycles + 25, (cycles, len(pd))


@pytest.mark.parametrize(
    "extra, msg",
    [
        (["--bus", "ecat-udp:port=0"], "2 profiles: only an ecat-eth segment has several slaves"),
        (
            ["--bus", "ecat-eth:ifname=lo", "--slaves", "2"],
            "--slaves 2 with 2 profiles: each profile is one slave",
        ),
    ],
)
def test_emulate_several_profiles_only_on_an_ecat_eth_segment(capsys, extra, msg):
    from grc_hil.cli import main

    assert main(["emulate", "hda_wheel_motor", "pmsm_rotary_eda", *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == f"grc-hil emulate: error: {msg}"
