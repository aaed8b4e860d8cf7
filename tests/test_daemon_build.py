"""The daemon's composition root (grc_hil.runtime.daemon): what a config asks for reaches
the loop it builds, and the status reply says what each axis does."""

import pytest
import yaml

from grc_hil.commands import run as run_cmd
from grc_hil.config.daemon import load_config
from grc_hil.runtime.daemon import build


def _config(tmp_path, **extra):
    body = {
        "node": "t",
        "loop": {"rate_hz": 500, "spin_s": 0.0},
        "axes": [{"name": "a", "profile": "pmsm_linear_eda", "bus": f"inproc:name=build-{tmp_path.name}"}],
        **extra,
    }
    path = tmp_path / "run.yaml"
    path.write_text(yaml.safe_dump(body))
    return load_config(str(path))


@pytest.mark.parametrize(
    ("realtime", "slack"),
    [
        ({"gc": "idle", "gc_min_slack_s": 2e-4}, 2e-4),
        ({"gc": "idle", "gc_min_slack_s": 0}, 0.0),
        ({"gc": "idle"}, 1e-3),  # unset: half the 2 ms period
    ],
)
def test_gc_min_slack_reaches_the_loop(tmp_path, realtime, slack):
    d = build(_config(tmp_path, realtime=realtime))
    try:
        assert d.loop.gc.mode == "idle" and d.rt.gc == "idle"
        assert d.loop.gc.min_slack_s == pytest.approx(slack)
    finally:
        d.close()
        for a in d.loop.axes:
            a.p.bus.close()


def test_status_reply_names_each_axis_reference(tmp_path):
    """A profile trajectory: its kind, and the value the controller got in the last cycle
    (None until the axis runs). The status is read between cycles, as Zenoh's thread does."""
    from grc_hil.bus import open_bus
    from grc_hil.emulation.emulator import Emulator
    from grc_hil.emulation.plants import build_plant
    from grc_hil.runtime.clock import FakeClock

    cfg = _config(tmp_path)
    profile = cfg.axes[0].profile
    d = run_cmd.build(cfg)
    d.loop.clock = clock = FakeClock(0.0)  # simulated time: no overruns on a busy machine
    dev = open_bus(cfg.axes[0].bus, None, "device")
    emu = Emulator(build_plant(dict(profile.plant), profile.source), dev, profile.control.safe_command, 0.002)
    seen = []

    def between_cycles(_deadline):
        emu.cycle(clock.now())
        seen.append((d.status()["axes"]["a"]["reference"], d.loop.axes[0].ref))

    try:
        assert d.status()["axes"]["a"]["reference"] == {"kind": "trajectory", "value": None}
        emu.publish(clock.now())
        d.loop.idle_hooks.append(between_cycles)
        d.loop.run(max_cycles=50)
    finally:
        d.close()
        dev.close()
    assert seen[0][0] == {"kind": "trajectory", "value": None}  # INIT -> READY: no control yet
    for status, ref in seen[1:]:
        assert status["kind"] == "trajectory" and status["value"] == tuple(ref)
    # RUNNING from cycle 1: the reference time restarts there
    assert seen[-1][0]["value"] == pytest.approx(profile.reference.sample(48 * 0.002))
