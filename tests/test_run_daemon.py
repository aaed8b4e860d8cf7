"""`grc-hil run` against `grc-hil emulate` as two processes, and config validation."""

import os
import subprocess

import pytest
import yaml
from rig import MAX_AGE_PERIODS, SAFETY, SLAVE_WATCHDOG_MS, check_tracking, closed_loop, free_udp_port

from grc_hil.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.slow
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


@pytest.mark.slow
@pytest.mark.vcan
def test_daemon_and_emulator_close_the_loop_over_vcan0(tmp_path):
    """Two processes over a real SocketCAN vcan0 at 125 Hz (what the rig sustains), traffic recorded by candump
    and decoded with the shipped DBC."""
    import cantools

    db = cantools.database.load_file(os.path.join(ROOT, "drivers", "hydraulic_valve.dbc"))
    dumps = [tmp_path / "commands.log", tmp_path / "sensors.log"]
    cd = []

    def record():
        # a bounded number of frames per direction, each recorder woken only by its own
        # frames (kernel filters on the DBC's IDs): on the guest's one CPU a recorder running
        # throughout would take the cycles the loop is judged on. The emulator sends from
        # its start; the daemon's commands begin seconds later (a Python start that imports
        # python-can is slow in the guest), so one count over all frames could be used up
        # by sensor frames alone before the first command
        for path, sender_is_controller, n in ((dumps[0], True, 250), (dumps[1], False, 2000)):
            ids = [m.frame_id for m in db.messages if ("CONTROLLER" in m.senders) == sender_is_controller]
            spec = "vcan0," + ",".join(f"{i:03X}:7FF" for i in ids)
            cd.append(subprocess.Popen(["candump", "-L", "-n", str(n), spec], stdout=open(path, "w")))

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
    names = set()
    for line in "".join(d.read_text() for d in dumps).splitlines():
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
