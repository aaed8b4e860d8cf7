"""Cyclic executive: deadlines, overrun policies, limits, publish, timing statistics.

The fakes (FakeBus, FakeController, make_axis, make_loop) are in fakes.py."""

from __future__ import annotations

import math
import random
import subprocess
import sys

import pytest
from fakes import Driver, FakeBus, FakeController, make_axis, make_loop

from grc_hil.bus.inproc import pair
from grc_hil.errors import ConfigError
from grc_hil.runtime.axis import AxisPorts, limit
from grc_hil.runtime.clock import FakeClock
from grc_hil.runtime.handoff import ListSink, RingSink, Sink
from grc_hil.runtime.loop import Loop, LoopConfig
from grc_hil.runtime.records import AXIS, LOOP, START
from grc_hil.runtime.safety import AxisState
from grc_hil.runtime.timing import Stat

# ---------------------------------------------------------------------------------------


# ---------------------------------------------------------------------------------------
# deadlines
@pytest.mark.slow
def test_deadlines_are_absolute_over_hours_with_jitter():
    """12 h at 2 Hz with random late wake-ups of up to half a period: the cycle count is
    exact and cycle k is scheduled at start + k·period (no accumulated drift; a loop
    scheduling `now + period` would lose about a fifth of its cycles here)."""
    rng = random.Random(1)
    clock = FakeClock(start=5000.0, jitter=lambda: rng.uniform(0.0, 0.25))
    deadlines = []

    class Rec(Sink):
        def offer(self, r):
            if r[0] == LOOP:  # (LOOP, k, stamp, wake_latency, ...)
                deadlines.append((r[1], r[2] - r[3], r[3]))
            return True

    loop, _ = make_loop(
        [make_axis(max_age=1.0)], rate=2.0, clock=clock, sinks=[Rec()], spin_s=0.0, status_interval_s=600.0
    )
    hours = 12
    loop.run(duration_s=hours * 3600.0)
    n = hours * 3600 * 2
    assert loop.timing.cycles == n
    assert loop.timing.missed == 0 and loop.timing.overruns == 0
    assert [k for k, _, _ in deadlines] == list(range(n))
    start = loop._start
    assert max(abs(d - (start + k * 0.5)) for k, d, _ in deadlines) < 1e-9
    assert min(lat for _, _, lat in deadlines) >= 0.0
    # the last cycle starts within one period of its nominal time, not hours late
    assert clock.now() - (start + (n - 1) * 0.5) < 0.5


@pytest.mark.slow
def test_wake_is_exactly_on_deadline_when_jitter_within_spin_window():
    rng = random.Random(2)
    clock = FakeClock(start=0.0, jitter=lambda: rng.uniform(0.0, 40e-6))
    sink = ListSink()
    loop, _ = make_loop([make_axis()], rate=1000.0, clock=clock, sinks=[sink], spin_s=50e-6)
    loop.run(max_cycles=20000)
    cyc = sink.of("cycle")
    assert len(cyc) == 20000
    start = loop._start
    assert all(r["stamp"] == start + r["k"] * 1e-3 for r in cyc)
    assert all(r["wake_latency"] == 0.0 for r in cyc)
    assert all(r["t"] == r["k"] * 1e-3 for r in cyc)


def _overrun_loop(policy, **kw):
    clock = FakeClock(start=0.0)
    ctl = FakeController(clock=clock)
    loop, _ = make_loop(
        [make_axis(controller=ctl)], rate=1000.0, clock=clock, spin_s=0.0, overrun=policy, **kw
    )
    # axis is RUNNING from cycle 1 (INIT→READY at 0, READY→RUNNING at 1); the 10th update
    # takes 5.5 periods
    ctl.cost_at[10] = 5.5e-3
    loop.run(duration_s=0.1)
    return loop


def test_overrun_skip_counts_missed_deadlines():
    loop = _overrun_loop("skip")
    t = loop.timing
    assert (t.overruns, t.missed, t.cycles, t.late) == (1, 5, 95, 0)


def test_overrun_catch_up_runs_late_cycles_at_once():
    loop = _overrun_loop("catch_up")
    t = loop.timing
    # cycles 12..15 run back to back at 16.5 ms: four of them end after their next deadline
    assert (t.overruns, t.missed, t.cycles) == (5, 0, 100)
    assert t.late == 4


def test_overrun_catch_up_bounded_by_catch_up_max():
    loop = _overrun_loop("catch_up", catch_up_max=2)
    t = loop.timing
    assert t.missed == 3 and t.cycles == 97


def test_overrun_log_is_rate_limited(caplog):
    clock = FakeClock(start=0.0)
    ctl = FakeController(clock=clock, cost=1.5e-3)  # every cycle overruns
    loop, _ = make_loop([make_axis(controller=ctl)], rate=1000.0, clock=clock, spin_s=0.0)
    with caplog.at_level("WARNING", logger="grc_hil.runtime.loop"):
        loop.run(duration_s=5.0)
    msgs = [r.getMessage() for r in caplog.records if "overrun" in r.getMessage()]
    assert loop.timing.overruns > 1000
    assert 3 <= len(msgs) <= 6  # about one per second of (fake) time
    assert "suppressed" in msgs[1]


# ---------------------------------------------------------------------------------------
# limits, safe command, records
def test_limit_clips_and_replaces_nonfinite():
    out, nclip, nbad = limit(
        [20.0, -20.0, math.nan, math.inf, 1.0], [-10] * 5, [10] * 5, [0.5, 0.5, 0.25, 0.75, 0.5]
    )
    assert out == [10.0, -10.0, 0.25, 0.75, 1.0]
    assert (nclip, nbad) == (2, 2)


def test_limit_of_any_command_values_is_the_clip_rule():
    """Random commands (inside, on and beyond the limits, NaN, ±inf, ints, numpy floats,
    text, None, -0.0): every value written is a float, clipped or the safe one as the rule
    says, with the counts."""
    import numpy as np

    rng = random.Random(1)
    odd = [0.0, -0.0, 5.0, -5.0, 5.000001, math.nan, math.inf, -math.inf, 3, np.float64(2.0), "x", None]
    for _ in range(5000):
        n = rng.choice([1, 2, 3])
        u = [rng.choice(odd) if rng.random() < 0.4 else rng.uniform(-7, 7) for _ in range(n)]
        want, clipped, bad = [], 0, 0
        for v in u:
            try:
                v = float(v)  # type: ignore[arg-type]
            except (TypeError, ValueError):
                v = math.nan
            if not math.isfinite(v):
                bad, v = bad + 1, 0.5
            elif not -5.0 <= v <= 5.0:
                clipped, v = clipped + 1, min(max(v, -5.0), 5.0)
            want.append(v)
        out, nclip, nbad = limit(u, [-5.0] * n, [5.0] * n, [0.5] * n)
        assert [type(v) for v in out] == [float] * n
        assert [v.hex() for v in out] == [v.hex() for v in want] and (nclip, nbad) == (clipped, bad), u


def test_commands_clipped_before_write_regardless_of_controller():
    bus = FakeBus()
    ctl = FakeController()
    ctl.output = [1e6]
    loop, _ = make_loop([make_axis(bus=bus, controller=ctl, limits=(-12.0, 12.0))])
    loop.run(max_cycles=50)
    vals = [c["voltage"] for _, c in bus.writes]
    assert max(vals) == 12.0 and all(-12.0 <= v <= 12.0 for v in vals)
    # before RUNNING and after stop: the safe command
    assert vals[0] == 0.5 and vals[-1] == 0.5


def test_state_sequence_and_controller_reset_on_running():
    sink = ListSink()
    ctl = FakeController()
    loop, _ = make_loop([make_axis(controller=ctl)], sinks=[sink])
    loop.run(max_cycles=10)
    states = [r["axes"]["a"]["state"] for r in sink.of("cycle")]
    assert states[:3] == ["READY", "RUNNING", "RUNNING"]
    assert ctl.resets == 1
    # reference time starts at 0 on entry to RUNNING
    t_ctrl = [r["axes"]["a"]["t_ctrl"] for r in sink.of("cycle")]
    assert t_ctrl[0] is None and t_ctrl[1] == 0.0 and t_ctrl[2] == pytest.approx(1e-3)
    assert sink.closed
    assert loop.axis_state("a") is AxisState.STOPPING
    ev = [(e["axis"], e["code"]) for e in sink.of("event")]
    assert ev[:2] == [("a", "ready"), ("a", "running")] and ev[-1] == ("a", "stopping")


def _one_axis_through_every_failure():
    """One axis driven through a fault of every stage (read, health, samples, state mapping,
    state, controller, command, write), each healed and reset, plus clipping and a reset
    request with nothing to reset."""
    bus, ctl = FakeBus(), FakeController()
    flags = {"state": None}

    def state(s):
        if flags["state"] == "raise":
            raise RuntimeError("no state")
        x = [s["position"].value, s["velocity"].value]
        return [math.inf, x[1]] if flags["state"] == "inf" else x

    port = make_axis(bus=bus, controller=ctl)
    port.state = state
    d = Driver([port])

    def reset():
        d.loop.request_reset("a")

    script = {
        5: lambda: setattr(ctl, "output", [math.nan]),
        7: lambda: setattr(ctl, "output", None),
        9: reset,
        13: lambda: setattr(ctl, "raises", RuntimeError("boom")),
        14: lambda: setattr(ctl, "raises", None),
        16: reset,
        19: lambda: setattr(ctl, "output", [1.0, 2.0]),
        20: lambda: setattr(ctl, "output", [100.0]),  # clipped to u_max
        21: reset,
        24: lambda: setattr(ctl, "output", None),
        25: lambda: setattr(bus, "write_raises", OSError("tx")),
        26: lambda: setattr(bus, "write_raises", None),
        27: reset,
        30: lambda: setattr(bus, "read_raises", OSError("rx")),
        31: lambda: setattr(bus, "read_raises", None),
        33: reset,
        36: lambda: bus.values.__setitem__("position", math.nan),
        37: lambda: bus.values.__setitem__("position", 0.25),
        39: reset,
        42: lambda: bus.stale.add("velocity"),
        43: lambda: bus.stale.discard("velocity"),
        45: reset,
        48: lambda: flags.__setitem__("state", "raise"),
        49: lambda: flags.__setitem__("state", None),
        50: reset,
        53: lambda: flags.__setitem__("state", "inf"),
        54: lambda: flags.__setitem__("state", None),
        56: reset,
        58: d.loop.signal_reset,  # nothing to reset
        60: lambda: setattr(bus, "errors_per_read", 11),
        61: lambda: setattr(bus, "errors_per_read", 0),
        65: d.loop.signal_reset,  # refused: the burst is still in the window
    }
    d.hooks.update(script)
    d.run(90)
    return d.sink.records, bus.writes, ctl.calls, ctl.resets, d.loop.summary()


def test_one_axis_through_a_fault_of_every_stage_writes_only_limited_or_safe_commands():
    """Every stage's fault faults the axis in the cycle it happens; from then until a reset
    brings it back to RUNNING every write is the safe command, the controller is not called,
    and a RUNNING cycle writes the controller's output clipped to the limits."""
    records, writes, calls, resets, summary = _one_axis_through_every_failure()
    axis = [r for r in records if r[0] == AXIS]
    faults = {r[6].code for r in axis if r[6] is not None}
    assert faults >= {
        "nonfinite_command",
        "controller_error",
        "bus_write",
        "bus_read",
        "nonfinite_sensor",
        "stale",
        "state_error",
        "nonfinite_state",
        "bus_errors",
    }
    written = dict(writes[:-1])  # wake time → the command written in that cycle
    assert writes[-1][1] == {"voltage": 0.5}  # the safe command on stop
    assert len(written) == len(axis) - 1  # every cycle but the one whose write raised
    lo, hi = -10.0, 10.0
    for r in axis:
        wake, state, fault, u_raw, u = r[2], r[5], r[6], r[10], r[11]
        cmd = written.get(wake)
        if cmd is None:
            assert fault is not None and fault.code == "bus_write", r
            continue
        if state is not AxisState.RUNNING or u_raw is None or fault is not None:
            assert cmd == {"voltage": 0.5}, r  # the safe command
        else:
            assert cmd == {"voltage": min(hi, max(lo, u_raw[0]))}, r
        assert list(cmd.values()) == list(u)
    # the controller is called only in RUNNING: the cycles with an output (u_raw), and
    # the two whose call raised or returned 2 values
    assert len(calls) == sum(r[10] is not None for r in axis) + 2
    assert resets >= 6 and summary["faults"]["a"] >= 9


def test_record_contents():
    sink = ListSink()
    loop, _ = make_loop([make_axis()], sinks=[sink])
    loop.run(max_cycles=5)
    r = sink.of("cycle")[-1]
    a = r["axes"]["a"]
    assert a["x"] == [0.0, 0.0] and a["ref"] == [1.0, 0.0, 0.0]
    assert set(a["u"]) == {"voltage"} and a["u_raw"] is not None
    assert a["diagnostics"]["u"] == [pytest.approx(0.1 * 4)]  # the integral after 4 RUNNING updates
    assert set(r["timing"]) == {"read", "update", "write", "publish", "total"}
    assert (r["overruns"], r["missed"], r["late"]) == (0, 0, 0)
    timing = sink.of("timing")
    assert timing and "total" in timing[-1]["summary"]


def test_sink_drops_counted_and_never_block():
    full = ListSink(capacity=3)
    loop, _ = make_loop([make_axis()], sinks=[full])
    loop.run(max_cycles=100)
    assert len(full.records) == 3
    assert loop.sink_drops == full.dropped > 90


class Collect(RingSink):
    """A ring sink whose consumer keeps every record (and can be held up by `gate`)."""

    def __init__(self, mode, ring_size=100000, gate=None):
        super().__init__(ring_size, name="collect", mode=mode)
        self.got, self.gate = [], gate
        self._start_thread()

    def _handle(self, batch):
        if self.gate is not None:
            self.gate.wait()
        self.got.extend(batch)

    def close(self):
        self._join(timeout=None)


@pytest.mark.parametrize("mode", ["thread", "gated", "inline"])
def test_ring_sink_flushes_everything_accepted_on_close(mode):
    s = Collect(mode)
    loop, _ = make_loop([make_axis()], sinks=[s])
    loop.run(max_cycles=2000)
    # close() ran in the loop's shutdown: every accepted record was consumed, in order
    assert s.got[0][0] == START
    assert [r[1] for r in s.got if r[0] == LOOP] == list(range(2000))
    assert [r[1] for r in s.got if r[0] == AXIS] == list(range(2000))
    assert s.dropped == 0 and loop.sink_drops == 0
    if mode == "inline":  # under the FakeClock the idle window drains everything each cycle
        assert s.windows == 2000 and s.queued == 0


def test_ring_sink_refuses_when_full():
    import threading

    gate = threading.Event()
    s = Collect("thread", ring_size=4, gate=gate)
    acc = sum(s.offer((LOOP,)) for _ in range(100))
    assert acc <= 5 and s.dropped == 100 - acc
    gate.set()
    s.close()


def test_gated_sink_works_only_inside_the_window():
    import time

    s = Collect("gated")
    for i in range(10):
        assert s.offer((LOOP, i))
    time.sleep(0.05)
    assert s.got == []  # no window granted yet
    until = time.monotonic() + 0.3
    s.idle(until, time.monotonic)
    while len(s.got) < 10 and time.monotonic() < until:
        time.sleep(0.01)
    assert [r[1] for r in s.got] == list(range(10))
    time.sleep(max(0.0, until - time.monotonic()) + 0.05)
    s.offer((LOOP, 10))
    time.sleep(0.3)  # the window is over: the record waits for the next one, or close
    assert len(s.got) == 10
    s.close()
    assert len(s.got) == 11


def test_inproc_bus_closed_loop():
    bus, dev = pair()
    clock = FakeClock(start=0.0)
    ctl = FakeController(gain=1.0)
    axis = AxisPorts(
        name="m",
        bus=bus,
        state=lambda s: [s["position"].value],
        controller=ctl,
        reference=lambda t: (0.3, 0.0, 0.0),
        commands=["voltage"],
        u_min=[-5],
        u_max=[5],
        safe={"voltage": 0.0},
        max_age={"position": 0.01},
    )
    pos = [0.0]

    def device(next_deadline):
        # first-order plant on the device side, between cycles
        cmd = dev.read_commands(clock.now()).get("voltage")
        if cmd is not None:
            pos[0] += 0.05 * cmd.value
        dev.write_sensors({"position": pos[0]}, clock.now())

    loop = Loop([axis], LoopConfig(rate_hz=1000, spin_s=0.0), clock=clock, idle_hooks=[device])
    loop.run(max_cycles=3)
    assert loop.axis_state("m") is AxisState.STOPPING
    loop2 = Loop(
        [AxisPorts(**{**axis.__dict__})],
        LoopConfig(rate_hz=1000, spin_s=0.0),
        clock=clock,
        idle_hooks=[device],
    )
    sink = ListSink()
    loop2.sinks.append(sink)
    loop2.run(max_cycles=200)
    xs = [r["axes"]["m"]["x"] for r in sink.of("cycle") if r["axes"]["m"]["x"]]
    assert xs and xs[-1][0] > 0.1  # the plant moved toward the reference
    assert dev.read_commands(clock.now())["voltage"].value == 0.0  # safe command last


def test_inproc_passes_only_the_selected_signals():
    """After `select_signals` (the union over calls) the device side's other sensor values
    no longer reach the controller side, as a frame driver decodes only what is selected;
    the values passed are the ones written, stamped with the write's time."""
    bus, dev = pair()
    dev.write_sensors({"position": 1.0, "velocity": 2.0, "torque": 3.0}, 0.5)
    assert set(bus.read(0.5)) == {"position", "velocity", "torque"}
    bus.select_signals(["velocity"])
    assert set(bus.read(0.5)) == {"velocity"}  # the others dropped at once
    bus.select_signals(["position", "absent"])
    dev.write_sensors({"position": 4.0, "velocity": 5, "torque": 6.0, "i_a": 7.0}, 0.75)
    got = bus.read(0.75)
    assert set(got) == {"position", "velocity"}
    assert (got["position"].value, got["position"].stamp) == (4.0, 0.75)
    assert got["velocity"].value == 5.0 and got["velocity"].value.__class__ is float
    # every selected signal present: the writes after the first reuse its Samples
    bus, dev = pair()
    bus.select_signals(["position", "velocity"])
    for t, values in enumerate(
        [{"position": 1.0, "velocity": 2.0}, {"position": 3.0, "velocity": 4.0, "x": 0.0}, {"position": 5}]
    ):
        samples = dict(bus.read(t))
        dev.write_sensors(values, float(t))
        got = bus.read(t)
        assert set(got) == {"position", "velocity"}
        for name in got:
            want = (
                (float(values[name]), float(t))
                if name in values
                else (samples[name].value, samples[name].stamp)
            )
            assert (got[name].value, got[name].stamp) == want and got[name].value.__class__ is float
            assert t == 0 or got[name] is samples[name]  # updated in place


def test_axis_ports_validation_errors_name_the_key():
    with pytest.raises(ConfigError, match=r"safe\.voltage.*not within"):
        make_axis(safe=99.0)
    with pytest.raises(ConfigError, match=r"limits\.voltage"):
        make_axis(limits=(5.0, -5.0))
    with pytest.raises(ConfigError, match=r"max_age"):
        make_axis(max_age=0.0)
    with pytest.raises(ConfigError, match="overrun"):
        LoopConfig(overrun="later")
    with pytest.raises(ConfigError, match="spin_s"):
        LoopConfig(rate_hz=1000, spin_s=0.01)


# ---------------------------------------------------------------------------------------
# statistics
def test_stat_window_and_since_start():
    st = Stat(window=100)
    for i in range(1, 1001):
        st.add(i * 1e-6)
    s = st.summary()
    assert s["window"]["n"] == 100
    assert s["window"]["min"] == pytest.approx(901e-6)
    assert s["window"]["max"] == pytest.approx(1000e-6)
    assert s["since_start"]["n"] == 1000
    assert s["since_start"]["min"] == pytest.approx(1e-6)
    assert s["since_start"]["mean"] == pytest.approx(500.5e-6)
    assert s["since_start"]["p99"] == pytest.approx(990e-6, rel=0.015)
    assert s["since_start"]["p50"] == pytest.approx(500e-6, rel=0.015)


def test_loop_timing_summary_counts_every_cycle():
    loop, _ = make_loop([make_axis(), make_axis("b")], stats_window=64)
    loop.run(max_cycles=500)
    s = loop.timing.summary()
    for stage in ("read", "update", "write", "publish", "total", "wake"):
        assert s[stage]["since_start"]["n"] == 500
        assert s[stage]["window"]["n"] == 64
    assert "running 2 axes at 1000 Hz" in loop.status_line() or "stopping" in loop.status_line()


# ---------------------------------------------------------------------------------------
# the interpreter specializes the loop
_SPECIALIZED = """
import dis
from grc_hil.analysis import sim
from grc_hil.config.profile import load_profile
from grc_hil.runtime.loop import Loop
sim.run(load_profile("pmsm_linear_eda"), duration=0.1, bus="inproc")  # one call of Loop.run
loads = [i.opname for i in dis.get_instructions(Loop.run, adaptive=True) if i.argval == "_stop"]
print(" ".join(loads))
"""


@pytest.mark.skipif(
    sys.implementation.name != "cpython" or sys.version_info < (3, 11),
    reason="bytecode specialization is CPython 3.11+",
)
def test_the_loop_runs_specialized_bytecode_in_a_process_that_runs_it_once():
    # CPython 3.11 specializes a function's code on a call (after several) or on an
    # unconditional backward jump; Loop.run runs once per process, so a `while cond:` loop
    # (a conditional backward jump) would run generic bytecode for the whole run
    out = subprocess.run(
        [sys.executable, "-c", _SPECIALIZED], capture_output=True, text=True, timeout=120, check=True
    ).stdout.split()
    assert out, "Loop.run no longer reads self._stop"
    assert all(op != "LOAD_ATTR" for op in out), f"the loop's stop check stayed generic: {out}"
