"""Safety: every fault trigger enters FAULT within one cycle, the safe command is written while
latched, and a reset is accepted only when healthy. Groups and multi-axis isolation."""

from __future__ import annotations

import math
import os
import signal

import pytest
from fakes import Driver, FakeBus, FakeController, make_axis

from grc_hil.runtime.loop import install_signal_handlers
from grc_hil.runtime.safety import AxisState, SafetyConfig

SAFE = 0.5


def _first(seq, value):
    return seq.index(value)


def _inject(name, bus, ctl):
    """Turn on trigger `name` on this bus/controller; return the function that heals it."""
    if name == "stale":

        def on():
            bus.stale.add("position")

        def off():
            bus.stale.discard("position")
    elif name == "no_data":

        def on():
            bus.missing.add("velocity")

        def off():
            bus.missing.discard("velocity")
    elif name == "nonfinite_sensor":

        def on():
            bus.values.__setitem__("position", math.nan)

        def off():
            bus.values.__setitem__("position", 0.0)
    elif name == "bus_errors":

        def on():
            bus.__setattr__("errors_per_read", 11)  # > error_burst=10 in one cycle

        def off():
            bus.__setattr__("errors_per_read", 0)  # then the window decays
    elif name == "lost_cycles":

        def on():
            bus.__setattr__("lost_per_read", 1)

        def off():
            bus.__setattr__("lost_per_read", 0)
    elif name == "device_fault":

        def on():
            bus.health.extra["drive_fault"] = "overcurrent"

        def off():
            bus.health.extra["drive_fault"] = 0
    elif name == "bus_read":

        def on():
            bus.read_raises = OSError("network down")

        def off():
            bus.read_raises = None
    elif name == "bus_write":

        def on():
            bus.write_raises = OSError("no buffer space")

        def off():
            bus.write_raises = None
    elif name == "controller_error":

        def on():
            ctl.__setattr__("raises", ZeroDivisionError("boom"))

        def off():
            ctl.__setattr__("raises", None)
    elif name == "nonfinite_command":

        def on():
            ctl.__setattr__("output", [math.inf])

        def off():
            ctl.__setattr__("output", None)
    elif name == "state_error":

        def on():
            bus.values.__setitem__("position", "garbage")

        def off():
            bus.values.__setitem__("position", 0.0)
    else:
        raise AssertionError(name)
    return on, off


TRIGGERS = [
    "stale",
    "no_data",
    "nonfinite_sensor",
    "bus_errors",
    "lost_cycles",
    "device_fault",
    "bus_read",
    "bus_write",
    "controller_error",
    "nonfinite_command",
]


@pytest.mark.parametrize("trigger", TRIGGERS)
def test_trigger_faults_within_one_cycle_and_reset_when_healthy(trigger):
    bus, ctl = FakeBus(), FakeController()
    d = Driver(
        [
            make_axis(
                bus=bus, controller=ctl, safety=SafetyConfig(error_burst=10, error_window=20, lost_streak=3)
            )
        ]
    )
    on, off = _inject(trigger, bus, ctl)
    futures = {}
    d.hooks[10] = on  # takes effect in cycle index 10
    d.hooks[30] = lambda: futures.__setitem__("early", d.loop.request_reset("a"))
    d.hooks[40] = off
    d.hooks[70] = lambda: futures.__setitem__("late", d.loop.request_reset("a"))
    d.run(100)
    st = d.states("a")
    assert st[9] == "RUNNING"
    first_fault = _first(st, "FAULT")
    # lost cycles need their streak of 3 cycles; everything else faults in the cycle it appears
    assert first_fault == (12 if trigger == "lost_cycles" else 10), st[8:16]
    assert all(s == "RUNNING" for s in st[1:first_fault])
    fault = d.faults("a")[first_fault]
    expect = {"nonfinite_sensor": "nonfinite_sensor"}.get(trigger, trigger)
    assert fault["code"] == expect and fault["text"]
    # latched, and the safe command written every cycle while latched (write failures aside)
    assert all(s == "FAULT" for s in st[first_fault:30])
    rec = d.sink.of("cycle")
    # (a failed write shows the value it tried to write; safe from the next cycle on)
    latched = first_fault + 1 if trigger == "bus_write" else first_fault
    assert all(r["axes"]["a"]["u"]["voltage"] == SAFE for r in rec[latched:30])
    assert all(r["axes"]["a"]["u"]["voltage"] == SAFE for r in rec[40:70])
    if trigger != "bus_write":
        written = [c["voltage"] for _, c in bus.writes]
        assert all(v == SAFE for v in written[first_fault:30])
    early_ok, early_text = futures["early"].result(timeout=0)
    if trigger in ACTION_SIDE:
        # sensors are healthy, so the reset is accepted; the fault returns as soon as the
        # axis runs again (READY at 30, faulted again in 31)
        assert early_ok, early_text
        # a failing write faults even the READY axis in the cycle of the reset
        refault = 30 if trigger == "bus_write" else 31
        assert st[30] == ("FAULT" if trigger == "bus_write" else "READY")
        assert st[refault] == "FAULT" and d.faults("a")[refault]["code"] == trigger
    else:
        assert not early_ok and "refused" in early_text and trigger in early_text
        assert all(s == "FAULT" for s in st[first_fault:70])
    late_ok, late_text = futures["late"].result(timeout=0)
    assert late_ok, late_text
    assert st[70] == "READY" and st[71:] == ["RUNNING"] * (len(st) - 71)
    assert d.loop.axis_fault("a") is None
    # the controller is reset on every entry to RUNNING
    assert d.loop.supervisor.axes[0].entered_running == (
        3 if trigger in ("controller_error", "nonfinite_command") else 2
    )
    assert ctl.resets == d.loop.supervisor.axes[0].entered_running


ACTION_SIDE = ("bus_write", "controller_error", "nonfinite_command")


def test_nonfinite_state_and_state_error():
    bus = FakeBus()
    mode = {"v": "ok"}

    def state(s):
        if mode["v"] == "nan":
            return [math.nan, 0.0]
        if mode["v"] == "raise":
            raise KeyError("spool")
        return [s["position"].value, s["velocity"].value]

    ax = make_axis(bus=bus)
    ax.state = state
    d = Driver([ax])
    d.hooks[5] = lambda: mode.__setitem__("v", "nan")
    d.hooks[10] = lambda: mode.__setitem__("v", "ok")
    d.hooks[11] = lambda: d.loop.request_reset("a")
    d.hooks[20] = lambda: mode.__setitem__("v", "raise")
    d.run(30)
    st, f = d.states("a"), d.faults("a")
    assert st[5] == "FAULT" and f[5]["code"] == "nonfinite_state"
    assert st[11] == "READY" and st[12] == "RUNNING"
    assert st[20] == "FAULT" and f[20]["code"] == "state_error" and "spool" in f[20]["text"]


def test_waiting_in_init_until_sensors_arrive_then_ready():
    bus = FakeBus()
    bus.missing = {"position", "velocity"}
    d = Driver([make_axis(bus=bus)])
    d.hooks[20] = lambda: bus.missing.clear()
    d.run(30)
    st = d.states("a")
    assert st[:20] == ["INIT"] * 20
    assert st[20:22] == ["READY", "RUNNING"]
    assert d.loop.ready_at_cycle == 21
    assert all(c["voltage"] == SAFE for _, c in bus.writes[:21])


def test_stale_at_start_is_waiting_not_fault():
    bus = FakeBus()
    bus.stale = {"position"}
    d = Driver([make_axis(bus=bus)])
    d.run(5)
    assert set(d.states("a")) == {"INIT"}
    assert "waiting for sensors" in d.loop.status_line() or "stopping" in d.loop.status_line()


def test_device_fault_at_start_latches():
    bus = FakeBus()
    bus.health.extra["drive_fault"] = 7
    d = Driver([make_axis(bus=bus)])
    d.run(5)
    assert d.states("a") == ["FAULT"] * 5
    assert d.faults("a")[0]["code"] == "device_fault"


def test_autostart_off_waits_for_start_request():
    ctl = FakeController()
    d = Driver([make_axis(controller=ctl, autostart=False)])
    fut = {}
    d.hooks[10] = lambda: fut.__setitem__("f", d.loop.request_start("a"))
    d.run(20)
    st = d.states("a")
    assert st[1:10] == ["READY"] * 9 and st[10] == "RUNNING"
    assert fut["f"].result(timeout=0) == (True, "a: started")
    assert ctl.resets == 1 and len(ctl.calls) == 10


def test_unknown_axis_request_rejected_at_once():
    d = Driver([make_axis()])
    with pytest.raises(KeyError, match="unknown axis 'zz'"):
        d.loop.request_reset("zz")


def test_reset_of_healthy_axis_is_answered():
    d = Driver([make_axis()])
    fut = {}
    d.hooks[5] = lambda: fut.__setitem__("f", d.loop.request_reset("a"))
    d.run(10)
    ok, text = fut["f"].result(timeout=0)
    assert not ok and "not in FAULT" in text


def test_multi_axis_isolation():
    buses = [FakeBus() for _ in range(3)]
    d = Driver([make_axis(n, bus=b) for n, b in zip("abc", buses)])
    d.hooks[10] = lambda: buses[1].stale.add("position")
    seen = {}
    d.hooks[30] = lambda: seen.__setitem__("status", d.loop.status_line())
    d.run(50)
    assert seen["status"].startswith("3 axes: 2 running, 1 faulted at 1000 Hz, p99 wake ")
    assert seen["status"].endswith("1 faults [FAULT b: stale]")
    assert d.states("b")[10:] == ["FAULT"] * 40
    assert d.states("a")[10:] == ["RUNNING"] * 40
    assert d.states("c")[10:] == ["RUNNING"] * 40
    vb = [c["voltage"] for _, c in buses[1].writes[10:]]
    va = [c["voltage"] for _, c in buses[0].writes[10:-1]]
    assert set(vb) == {SAFE} and len(set(va)) > 1
    assert "[FAULT b: stale]" in d.loop.status_line()


def test_group_faults_together_and_resets_together():
    buses = [FakeBus() for _ in range(3)]
    d = Driver(
        [
            make_axis("x", bus=buses[0], group="gantry"),
            make_axis("y", bus=buses[1], group="gantry"),
            make_axis("z", bus=buses[2]),
        ]
    )
    fut = {}
    d.hooks[10] = lambda: buses[0].health.extra.__setitem__("drive_fault", "overtemp")
    d.hooks[20] = lambda: fut.__setitem__("y_early", d.loop.request_reset("y"))
    d.hooks[30] = lambda: buses[0].health.extra.__setitem__("drive_fault", 0)
    d.hooks[40] = lambda: fut.__setitem__("y", d.loop.request_reset("y"))
    d.run(60)
    assert d.states("x")[10] == "FAULT" and d.states("y")[10] == "FAULT"
    assert d.faults("y")[10]["code"] == "group" and "axis x" in d.faults("y")[10]["text"]
    assert set(d.states("z")[2:]) == {"RUNNING"}
    ok, text = fut["y_early"].result(timeout=0)
    assert not ok and "x: device_fault" in text  # refused: a member is still unhealthy
    assert fut["y"].result(timeout=0)[0]
    assert d.states("x")[40:42] == ["READY", "RUNNING"]
    assert d.states("y")[40:42] == ["READY", "RUNNING"]


def test_reset_all_from_sigusr1():
    buses = [FakeBus(), FakeBus()]
    d = Driver([make_axis("a", bus=buses[0]), make_axis("b", bus=buses[1])])
    prev = install_signal_handlers(d.loop)
    try:
        d.hooks[5] = lambda: [b.health.extra.__setitem__("drive_fault", 1) for b in buses]
        d.hooks[10] = lambda: [b.health.extra.__setitem__("drive_fault", 0) for b in buses]
        d.hooks[20] = lambda: os.kill(os.getpid(), signal.SIGUSR1)
        d.run(30)
    finally:
        for s, h in prev.items():
            signal.signal(s, h)
    for ax in "ab":
        st = d.states(ax)
        assert st[5:20] == ["FAULT"] * 15 and st[20] == "READY" and st[21] == "RUNNING"


def test_sigterm_in_process_stops_with_safe_command():
    bus = FakeBus()
    d = Driver([make_axis(bus=bus)])
    prev = install_signal_handlers(d.loop)
    try:
        d.hooks[25] = lambda: os.kill(os.getpid(), signal.SIGTERM)
        rc = d.loop.run(max_cycles=10_000)
    finally:
        for s, h in prev.items():
            signal.signal(s, h)
    assert rc == 0
    assert d.loop.timing.cycles == 25
    assert bus.writes[-1][1] == {"voltage": SAFE}
    assert d.loop.axis_state("a") is AxisState.STOPPING
    assert d.sink.closed
    assert any("SIGTERM" in e["text"] for e in d.sink.of("event"))


def _verdict_signal_by_signal(samples, max_age, now):
    """check_samples' rule for the signals' presence, age and finiteness, written out."""
    for sig, age_max in max_age.items():
        s = samples.get(sig)
        if s is None:
            return ("no_data", f"{sig} never received")
        age = now - s.stamp
        if age > age_max:
            return ("stale", f"{sig} is {age * 1e3:.1f} ms old (max {age_max * 1e3:.1f} ms)")
        v = s.value
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            return ("nonfinite_sensor", f"{sig} = {v!r}")
    return None


@pytest.mark.parametrize("ages", [(0.005, 0.005, 0.005), (0.005, 0.002, 0.01)])
def test_check_samples_names_the_first_bad_signal_of_any_sample_set(ages):
    """Random sample sets (missing, None, stale, NaN, ±inf, int, bool, numpy, text values):
    the verdict is the signal-by-signal rule's, whether the max ages are equal or not."""
    import random

    import numpy as np

    from grc_hil.bus.base import Sample
    from grc_hil.runtime.safety import AxisSafety

    names = ("position", "velocity", "i_a")
    max_age = dict(zip(names, ages))
    safety = AxisSafety("a", max_age)
    rng = random.Random(5)
    odd = [math.nan, math.inf, -math.inf, 3, True, np.float64(1.5), np.float64(math.nan), "x"]
    now = 10.0
    seen = set()
    for _ in range(4000):
        samples = {}
        for n in names:
            r = rng.random()
            if r < 0.04:
                continue  # missing
            if r < 0.06:
                samples[n] = None
                continue
            v = rng.choice(odd) if rng.random() < 0.15 else rng.uniform(-1, 1)
            stamp = now - rng.choice([0.0, 0.001, 0.0049, 0.005, 0.0051, 0.02, math.inf])
            samples[n] = Sample(v, stamp)
        got = safety.check_samples(samples, now)
        want = _verdict_signal_by_signal(samples, max_age, now)
        assert (None if got is None else (got.code, got.text)) == want, samples
        seen.add(None if want is None else want[0])
    assert seen == {None, "no_data", "stale", "nonfinite_sensor"}


@pytest.mark.parametrize(
    "x, culprit",
    [
        ([0.1, -2.0, 3.5], None),
        ([1, 2.0], None),  # any finite number
        ([1e308, 1e308, -5.0], None),  # finite, though their sum overflows
        ([0.0, math.nan, 1.0], "x2 = nan"),
        ([math.inf, 0.0], "x1 = inf"),
        ([1.0, math.inf, -math.inf], "x2 = inf"),  # whose sum is NaN
        ([2.0, 3.0, -math.inf], "x3 = -inf"),
    ],
)
def test_a_state_faults_exactly_when_some_x_j_is_not_finite_and_names_the_first(x, culprit):
    from grc_hil.runtime.safety import AxisSafety

    f = AxisSafety("a", {}).check_state(x, 7.0)
    if culprit is None:
        assert f is None
    else:
        assert f is not None and f.code == "nonfinite_state" and f.text == culprit and f.t == 7.0
