"""Every shipped profile closes the loop the same way over real frames as over the
in-process seam: the DBC and process-image layouts carry what the profile needs (ranges,
resolution, a valve's neutral), so only quantisation separates the results."""

import functools

import pytest

from grc_hil.analysis import sim
from grc_hil.config.profile import load_profile, shipped_profiles
from grc_hil.runtime.axis import limit

# simulated seconds of each run: every shipped reference is moving by then, and the frames'
# quantisation moves the RMS error by about 0.01 % at most, at 1.5 s as at 3 s (the bound is 5 %)
DURATION_S = 1.5


@functools.cache
def _in_process(path: str) -> dict:
    """The in-process run's metrics, once per profile for both buses (deterministic)."""
    return sim.run(load_profile(path), duration=DURATION_S, bus="inproc").metrics()


def _profiles():
    """Every shipped profile; those above 1 kHz (several times the cycles per simulated
    second) are `slow`."""
    for path in shipped_profiles():
        slow = load_profile(path).control.rate_hz > 1000
        yield pytest.param(path, id=path.rsplit("/", 1)[-1][:-5], marks=[pytest.mark.slow] if slow else [])


@pytest.mark.parametrize("path", list(_profiles()))
@pytest.mark.parametrize("bus", ["virtual", "ecat-udp"])
def test_same_tracking_over_frames_as_in_process(path, bus):
    p = load_profile(path)
    ref = _in_process(path)
    got = sim.run(p, duration=DURATION_S, bus=bus).metrics()
    assert got["rms_error"] == pytest.approx(ref["rms_error"], rel=0.05), (ref, got)
    assert got["saturated_fraction"] <= ref["saturated_fraction"] + 0.01


def test_a_valve_neutral_centres_the_command():
    spec = load_profile("pda_cylinder").control
    ((lo, hi),) = spec.command_limits
    assert (lo, hi) == (0.0, 10.0) and spec.command_neutral == (5.0,)
    # the one limiter (the loop's, before every write) works on physical commands: the
    # controller's centred u plus the neutral
    safe = [spec.safe_command["valve"]]
    assert limit([5.0 + 0.0], [lo], [hi], safe) == ([5.0], 0, 0)
    assert limit([5.0 - 1e9], [lo], [hi], safe) == ([0.0], 1, 0)
    assert limit([5.0 + 1e9], [lo], [hi], safe) == ([10.0], 1, 0)
    assert limit([float("nan")], [lo], [hi], safe) == ([5.0], 0, 1)  # the safe command


def test_the_loop_writes_the_neutral_centred_command():
    from grc_hil.bus.inproc import pair
    from grc_hil.runtime.axis import axis_from_profile

    p = load_profile("pda_cylinder")
    bus, _dev = pair()
    ports = axis_from_profile(p, bus)
    assert (list(ports.u_min), list(ports.u_max)) == ([0.0], [10.0])
    # at rest on the reference the controller's centred u is ~0: the valve sits at 5 V
    out = ports.controller.update([0.0, 0.0, 0.0], (0.0, 0.0, 0.0))
    assert out == pytest.approx([5.0])
