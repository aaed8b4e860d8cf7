"""The loop with the real pieces: a shipped profile, GRC, the state mapping and python-can's
virtual bus through the CAN driver, the plant emulated between cycles (fake clock)."""

from __future__ import annotations

import pytest

from grc_hil.bus import open_lockstep_pair
from grc_hil.config.profile import load_profile
from grc_hil.emulation.plants import build_plant
from grc_hil.runtime.axis import axis_from_profile
from grc_hil.runtime.clock import FakeClock
from grc_hil.runtime.handoff import ListSink
from grc_hil.runtime.loop import Loop, LoopConfig


@pytest.mark.parametrize("bus_spec", ["virtual", "inproc"])
def test_profile_axis_closed_loop(bus_spec):
    p = load_profile("universal_motor_eda")
    bus, dev, service = open_lockstep_pair(p, bus_spec)
    plant = build_plant(dict(p.plant), p.source, seed=0)
    clock = FakeClock(0.0)
    dt = 1.0 / p.control.rate_hz
    safe = p.control.safe_command

    def device(next_deadline):
        # the far side: apply what arrived, step the plant one period, send the sensors
        if service:
            service()
        applied = {k: s.value for k, s in dev.read_commands(clock.now()).items()}
        for k, v in safe.items():
            applied.setdefault(k, v)
        plant.step(applied, dt)
        dev.write_sensors(plant.measure(), clock.now())
        if service:
            service()

    dev.write_sensors(plant.measure(), clock.now())
    ax = axis_from_profile(p, bus, name="m")
    sink = ListSink()
    loop = Loop(
        [ax],
        LoopConfig(rate_hz=p.control.rate_hz, spin_s=0.0),
        clock=clock,
        sinks=[sink],
        idle_hooks=[device],
        close_buses=True,
    )
    try:
        loop.run(max_cycles=1500)
    finally:
        dev.close()
    cyc = sink.of("cycle")
    states = [r["axes"]["m"]["state"] for r in cyc]
    assert states[0] == "READY" and set(states[1:]) == {"RUNNING"}, sink.of("event")[:3]
    ((lo, hi),) = p.control.command_limits
    u = [r["axes"]["m"]["u"]["voltage"] for r in cyc]
    assert all(lo <= v <= hi for v in u) and len(set(u)) > 10
    # the controller tracks: the position error late in the run is small against the
    # reference travel so far
    x = [r["axes"]["m"]["x"][0] for r in cyc[1:]]
    ref = [r["axes"]["m"]["ref"][0] for r in cyc[1:]]
    assert max(abs(a) for a in ref) > 0  # the reference moved
    assert {"z", "chi_hat"} <= set(cyc[-1]["axes"]["m"]["diagnostics"])
    assert abs(x[-1] - ref[-1]) <= 0.2 * max(abs(a) for a in ref) + 1e-3
