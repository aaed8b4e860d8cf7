"""Logs as the tools read them: every message validates against its channel's schema, a sim
log has the daemon's channel kinds on simulated time, and the loop's overrun, missed and late
counts reach `/grc/loop` (MCAP and Zenoh) equal to the run's summary."""

from __future__ import annotations

import json
import math
import time

import pytest
from mcap.reader import make_reader
from rig import free_port, zenoh_matched

from grc_hil.bus.base import Health, Sample
from grc_hil.cli import main
from grc_hil.runtime.axis import AxisPorts
from grc_hil.runtime.clock import FakeClock
from grc_hil.runtime.loop import Loop, LoopConfig
from grc_hil.telemetry.mcap import McapLogger
from grc_hil.telemetry.records import open_telemetry

KINDS = {"state", "command", "loop", "events"}


def kinds(counts):
    return {t.rsplit("/", 1)[-1] for t in counts}


def messages(path, topic):
    with open(path, "rb") as f:
        return [(m.log_time, json.loads(m.data)) for _, _, m in make_reader(f).iter_messages(topics=[topic])]


@pytest.mark.slow
def test_sim_log_has_the_daemons_channels_on_simulated_time(tmp_path, capsys, check_mcap_schemas):
    p = tmp_path / "sim.mcap"
    assert (
        main(["sim", "pmsm_linear_eda", "--duration", "1", "--bus", "inproc", "--mcap", str(p), "--json"])
        == 0
    )
    s = json.loads(capsys.readouterr().out)
    counts = check_mcap_schemas(p)
    assert kinds(counts) == KINDS
    states = messages(p, "/grc/pmsm_linear_eda/state")
    loops = messages(p, "/grc/loop")
    assert len(loops) == counts["/grc/loop"] >= s["cycles"]
    # log time is simulated time: the log spans the simulated duration, one period per cycle
    period_ns = 1e9 * s["duration_s"] / s["cycles"]
    span = (states[-1][0] - states[0][0]) * 1e-9
    assert span == pytest.approx(s["duration_s"], abs=2 * period_ns * 1e-9)
    assert all(b[0] - a[0] == pytest.approx(period_ns, abs=10) for a, b in zip(states, states[1:]))
    assert states[-1][1]["wall"] == pytest.approx(states[-1][0] * 1e-9, abs=1e-9)
    # the state vectors carry their names
    st = states[-1][1]
    assert set(st["x"]) == {"x_L", "xdot_L", "i_q", "i_d"} == set(st["state_names"])
    ev = messages(p, "/grc/events")
    assert [e["file"] for _, e in ev][:2] == ["ready", "running"]


class _Bus:
    health = Health()

    def __init__(self):
        self.values = {"position": 0.0}

    def read(self, now):
        return {k: Sample(v, now) for k, v in self.values.items()}

    def write(self, commands, now):
        pass

    def fault_reset(self):
        return False

    def close(self):
        pass


class _Ctl:
    """u = -x; `cost_at` advances the fake clock inside chosen updates (an overrun)."""

    def __init__(self, clock, cost_at):
        self.clock, self.cost_at, self.n = clock, cost_at, 0

    def update(self, x, ref):
        self.clock.advance(self.cost_at.get(self.n, 0.0))
        self.n += 1
        return [-x[0]]

    def reset(self):
        pass

    def snapshot(self):
        return ((0.0,), (1.0,), (0.0,), (0.0,))


def _axis(bus, ctl, state=None):
    return AxisPorts(
        name="a",
        bus=bus,
        state=state or (lambda s: [s["position"].value]),
        controller=ctl,
        reference=lambda t: (0.0, 0.0, 0.0),
        commands=["voltage"],
        u_min=[-10.0],
        u_max=[10.0],
        safe={"voltage": 0.0},
        max_age={"position": 1.0},
    )


@pytest.mark.parametrize("policy", ["skip", "catch_up"])
def test_overruns_missed_and_late_reach_the_loop_channel(tmp_path, policy, check_mcap_schemas):
    import zenoh

    from grc_hil.telemetry.zenoh import ZenohTelemetry, zenoh_config_text

    ep = f"tcp/127.0.0.1:{free_port()}"
    got = []
    zen = ZenohTelemetry("ov", zenoh_config_text("peer", listen=[ep])).start(thread=False)
    sub = zenoh.open(zenoh.Config.from_json5(zenoh_config_text("peer", listen=[], connect=[ep])))
    s = sub.declare_subscriber("grc/ov/loop", lambda smp: got.append(json.loads(smp.payload.to_bytes())))
    assert zenoh_matched(zen._session, "grc/ov/loop")  # the subscription reaches the publisher
    try:
        clock = FakeClock(0.0)
        # three slow updates: 3.5, 1.2 and 7.3 periods
        ctl = _Ctl(clock, {20: 3.5e-3, 40: 1.2e-3, 60: 7.3e-3})
        p = tmp_path / "ov.mcap"
        tee = open_telemetry([McapLogger(p, node="ov", start=False), zen], "ov", mode="inline")
        loop = Loop(
            [_axis(_Bus(), ctl)],
            LoopConfig(rate_hz=1000.0, spin_s=0.0, overrun=policy, node="ov"),
            clock=clock,
            sinks=[tee],
        )
        loop.run(duration_s=0.2)
        t = loop.summary()["timing"]
        assert t["overruns"] >= 3 and (t["missed"] > 0 if policy == "skip" else t["late"] > 0)
        # (an axis without a ControlSpec names its controls u0.. only from its first RUNNING
        # cycle's diagnostics, after its channel was declared: the names check needs a spec)
        check_mcap_schemas(p, names=False)
        last = messages(p, "/grc/loop")[-1][1]
        assert (last["overruns"], last["missed"], last["late"]) == (t["overruns"], t["missed"], t["late"])
        end = time.monotonic() + 10
        while len(got) < t["cycles"] and time.monotonic() < end:
            time.sleep(0.05)
        assert len(got) == t["cycles"]
        z = got[-1]
        assert (z["overruns"], z["missed"], z["late"]) == (t["overruns"], t["missed"], t["late"])
        # the count grows at the cycle that overran, not later
        first = next(m for _, m in messages(p, "/grc/loop") if m["overruns"] >= 1)
        assert first["cycle"] == 21 and first["total_us"] == pytest.approx(3500.0)  # RUNNING from cycle 1
    finally:
        s.undeclare()
        sub.close()


def test_nonfinite_values_are_logged_as_null_and_validate(tmp_path, check_mcap_schemas):
    clock = FakeClock(0.0)
    bus = _Bus()
    ctl = _Ctl(clock, {})
    n = [0]

    def state(samples):
        n[0] += 1
        return [math.nan if n[0] == 30 else samples["position"].value]  # one bad sample

    p = tmp_path / "nan.mcap"
    tee = open_telemetry([McapLogger(p, node="n", start=False)], "n", mode="inline")
    loop = Loop([_axis(bus, ctl, state)], LoopConfig(rate_hz=1000.0, spin_s=0.0), clock=clock, sinks=[tee])
    loop.run(max_cycles=50)
    counts = check_mcap_schemas(p, names=False)  # an axis without a ControlSpec, as above
    assert kinds(counts) == KINDS
    st = [m for _, m in messages(p, "/grc/a/state")]
    assert any(m["x"]["x1"] is None for m in st)  # the NaN sample, as JSON null
    assert any(m["mode"] == "FAULT" and m["fault"] for m in st)  # and the fault it caused
