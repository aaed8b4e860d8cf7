"""`grc-hil run` against `grc-hil emulate` as two processes, and config validation."""

import json
import math
import os
import socket
import subprocess
import sys

import pytest
import yaml
from test_run_joystick_daemon import MAX_AGE_PERIODS, SAFETY, SLAVE_WATCHDOG_MS

from grc_hil.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def slow_profile(tmp_path, rate, max_age_periods=20):
    """The wheel profile at a rate a loaded 2-core machine (or the vcan rig) sustains, with
    sensor max ages of several periods."""
    raw = yaml.safe_load(open(os.path.join(ROOT, "profiles", "hda_wheel_motor.yaml")))
    raw["rate_hz"] = rate
    for s in raw["signals"].values():
        s["max_age_ms"] = max_age_periods * 1000.0 / rate
    path = tmp_path / "wheel.yaml"
    path.write_text(yaml.safe_dump(raw))
    return str(path)


def mcap_messages(path, topic):
    from mcap.reader import make_reader

    out = []
    with open(path, "rb") as f:
        for _schema, _channel, msg in make_reader(f).iter_messages(topics=[topic]):
            out.append(positional(json.loads(msg.data)))
    return out


def positional(m):
    """A state message (grc_hil.state/2: vectors keyed by name) with its vectors as lists in
    the order of state_names / u_names, as these tests index them."""
    if isinstance(m.get("x"), dict):
        for k, names in (
            ("x", "state_names"),
            ("x_d", "state_names"),
            ("e", "state_names"),
            ("z", "state_names"),
            ("chi_hat", "u_names"),
            ("u", "u_names"),
            ("u_sat", "u_names"),
            ("saturated", "u_names"),
        ):
            if isinstance(m.get(k), dict):
                m[k] = [m[k].get(n) for n in m.get(names, [])]
    return m


def mcap_states(path, axis):
    return mcap_messages(path, f"/grc/{axis}/state")


def closed_loop(
    tmp_path,
    emu_bus,
    run_bus,
    rate=200,
    seconds=4.0,
    max_age_periods=20,
    before_run=None,
    emu_args=(),
    lost_streak=3,
):
    prof = slow_profile(tmp_path, rate, max_age_periods)
    cfg = tmp_path / "run.yaml"
    cfg.write_text(
        yaml.safe_dump(
            {
                "node": "t",
                "loop": {"rate_hz": rate, "spin_s": 0.0},
                "realtime": {"gc": "idle"},
                "axes": [
                    {"name": "wheel", "profile": prof, "bus": run_bus, "safety": {"lost_streak": lost_streak}}
                ],
            }
        )
    )
    log = tmp_path / "run.mcap"
    cmd = [sys.executable, "-m", "grc_hil.cli"]
    emu = subprocess.Popen(
        cmd + ["emulate", prof, "--bus", emu_bus, "--duration", str(seconds + 8), *emu_args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        # the emulator announces itself once its bus is open
        assert emu.stdout.readline().startswith("emulating"), "emulator did not start"
        if before_run:
            before_run()
        run = subprocess.run(
            cmd + ["run", str(cfg), "--duration", str(seconds), "--mcap", str(log), "--json"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=seconds + 60,
        )
    finally:
        emu.terminate()
        emu.wait(timeout=10)
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    states = mcap_states(log, "wheel")
    summary["events"] = [
        e.get("message")
        for e in mcap_messages(log, "/grc/events")
        if e.get("level", 0) >= 3 and "overrun" not in e.get("message", "")
    ]
    return summary, states


def check_tracking(summary, states, rate, seconds, max_faults=0, statistic="rms", bound=8.0):
    """Ground-speed error (cm/s; the reference reaches 50 cm/s) over the second half of the
    RUNNING cycles: its RMS, or its median magnitude where stalls of the host make a few
    long excursions that say nothing about the controller."""
    running = [s for s in states if s["mode"] == "RUNNING"]
    # the loop closed for at least a second's worth of cycles (a loaded machine skips
    # deadlines; the count, not the timing, is the point)
    assert len(running) >= rate, (len(running), len(states), summary["events"])
    assert summary["faults"]["wheel"] <= max_faults, (summary["faults"], summary["events"])
    tail = running[len(running) // 2 :]
    ev = sorted(abs(s["e"][1]) for s in tail if s["e"][1] is not None)
    rms = math.sqrt(sum(e * e for e in ev) / len(ev))
    median = ev[len(ev) // 2]
    print(f"ground-speed error over {len(ev)} cycles: RMS {rms:.2f}, median {median:.2f} cm/s")
    value = rms if statistic == "rms" else median
    assert value < bound, (statistic, value, rms, median)


def test_daemon_and_emulator_close_the_loop_over_ecat_udp(tmp_path):
    port = free_udp_port()
    bus = f"ecat-udp:host=127.0.0.1,port={port}"
    # limits above this machine's process stalls, as in the joystick daemon tests: any of
    # these faults would end the tracking this test is about
    summary, states = closed_loop(
        tmp_path,
        f"{bus},watchdog_ms={SLAVE_WATCHDOG_MS}",
        bus + ",timeout_ms=20",
        max_age_periods=MAX_AGE_PERIODS,
        lost_streak=SAFETY["lost_streak"],
    )
    check_tracking(summary, states, 200, 4.0)


@pytest.mark.vcan
def test_daemon_and_emulator_close_the_loop_over_vcan0(tmp_path):
    """Two processes over a real SocketCAN vcan0 at 125 Hz (what the rig sustains), traffic recorded by candump
    and decoded with the shipped DBC."""
    import cantools

    dump = tmp_path / "candump.log"
    cd = []

    def record():
        # the first 3000 frames (about 3 s) from the daemon's start: every frame wakes
        # candump, and on the guest's one CPU a recorder running throughout would take the
        # cycles the loop is judged on
        cd.append(subprocess.Popen(["candump", "-L", "-n", "3000", "vcan0"], stdout=open(dump, "w")))

    try:
        # the guest's one CPU runs both processes, candump and the log writer: sensors may
        # be 125 periods (1 s) old before the axis faults, and the valve's command timeout
        # (reported as fault_code 0x8130, which faults the axis) is 1 s too
        summary, states = closed_loop(
            tmp_path,
            "socketcan:channel=vcan0",
            "socketcan:channel=vcan0",
            rate=125,
            seconds=8.0,
            max_age_periods=125,
            before_run=record,
            emu_args=("--watchdog-ms", "1000"),
        )
    finally:
        for p in cd:
            p.terminate()
            p.wait(timeout=5)
    # the guest stalls now and then for 100–300 ms (the loop's read-stage p99 shows it) and
    # each stall leaves a speed excursion: RMS within 12 cm/s of a 50 cm/s reference (seen:
    # 0.7–8.8 over 8 runs); a loop that did not close would sit near 50
    check_tracking(summary, states, 125, 8.0, bound=12.0)
    db = cantools.database.load_file(os.path.join(ROOT, "drivers", "hydraulic_valve.dbc"))
    names = set()
    for line in dump.read_text().splitlines():
        frame = line.split()[2]
        can_id, data = frame.split("#")
        msg = db.get_message_by_frame_id(int(can_id, 16))
        names.update(msg.decode(bytes.fromhex(data)).keys())
    assert {"valve", "position", "velocity", "p_a", "p_b", "spool"} <= names, names


BAD = [
    ({"axes": []}, "node", "missing required key"),
    ({"node": "a b", "axes": []}, "node", "plain name"),
    ({"node": "n", "axes": []}, "axes", "non-empty list"),
    ({"node": "n", "axes": [{"name": "a", "bus": "virtual"}]}, "axes[0].profile", "missing"),
    (
        {
            "node": "n",
            "axes": [{"name": "a", "profile": "hda_cylinder", "bus": "virtual", "controller": "lqr"}],
        },
        "axes[0].controller",
        "unknown controller",
    ),
    (
        {"node": "n", "axes": [{"name": "a", "profile": "hda_cylinder", "bus": "virtual"}], "colour": 1},
        "colour",
        "unknown key",
    ),
    (
        {
            "node": "n",
            "axes": [
                {"name": "a", "profile": "hda_cylinder", "bus": "virtual", "safety": {"lost_streak": 0}}
            ],
        },
        "axes[0].safety.lost_streak",
        "positive",
    ),
    (
        {
            "node": "n",
            "loop": {"rate_hz": -1},
            "axes": [{"name": "a", "profile": "hda_cylinder", "bus": "virtual"}],
        },
        "rate_hz",
        "> 0",
    ),
    (
        {
            "node": "n",
            "loop": {"reset_wait_s": "soon"},
            "axes": [{"name": "a", "profile": "hda_cylinder", "bus": "virtual"}],
        },
        "reset_wait_s",
        "0..60 s",
    ),
    (
        {"node": "n", "axes": [{"name": "a", "profile": "hda_cylinder", "bus": "nonsense:x=1"}]},
        "kind",
        "unknown bus kind",
    ),
]


@pytest.mark.parametrize("raw,path,msg", BAD, ids=[b[1] for b in BAD])
def test_bad_config_one_clear_line(tmp_path, capsys, raw, path, msg):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump(raw))
    assert main(["run", str(cfg), "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert path in err and msg in err, err
