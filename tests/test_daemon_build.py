"""The daemon's composition root: what a config asks for reaches the loop it builds."""

import pytest
import yaml

from grc_hil.commands import run as run_cmd
from grc_hil.config.daemon import load_config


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
        ({"gc": "idle"}, 1e-3),
    ],
)
def test_gc_min_slack_reaches_the_loop(tmp_path, realtime, slack):
    loop, rt = run_cmd.build(_config(tmp_path, realtime=realtime))
    try:
        assert loop.gc.mode == "idle" and rt.gc == "idle"
        assert loop.gc.min_slack_s == pytest.approx(slack)  # unset: half the 2 ms period
    finally:
        run_cmd.close_inputs(loop)
        for a in loop.axes:
            a.p.bus.close()
