"""`sim` runs the daemon's loop: the same supervisor, limiter, state mapping and reference
handling as `grc-hil run`, with the emulator stepped between the write and the next read."""

import json
import math

import numpy as np
import pytest

import grc_hil.emulation.plants as plants
from grc_hil.analysis import sim
from grc_hil.cli import main
from grc_hil.config.profile import load_profile
from grc_hil.runtime.handoff import ListSink
from grc_hil.runtime.loop import Loop

#: every field `sim --json` had before it ran through the loop
SIM_JSON_FIELDS = {
    "profile",
    "controller",
    "duration_s",
    "cycles",
    "rms_error",
    "max_error",
    "steady_state_error",
    "error_unit",
    "error_state",
    "saturated_fraction",
    "control_effort",
    "command_rate_rms",
    "wall_s",
    "realtime_factor",
}
ARRAYS = ("t", "x", "ref", "desired", "u", "u_raw", "chi_hat")


@pytest.fixture
def pmsm():
    return load_profile("pmsm_linear_eda")


def _broken_sensor(monkeypatch, signal, after_s, value):
    """The plant's `signal` reads `value` (None: is no longer published) from `after_s` on."""
    real = plants.build_plant

    def build(*a, **kw):
        plant = real(*a, **kw)
        measure, step = plant.measure, plant.step
        clock = {"t": 0.0}

        def stepped(cmd, dt):
            clock["t"] += dt
            step(cmd, dt)

        def measured():
            m = measure()
            if clock["t"] >= after_s:
                if value is None:
                    del m[signal]
                else:
                    m[signal] = value
            return m

        plant.step, plant.measure = stepped, measured
        return plant

    monkeypatch.setattr(plants, "build_plant", build)


def test_sim_drives_the_daemons_loop(pmsm, monkeypatch):
    loops = []
    real_run = Loop.run

    def spy(self, **kw):
        loops.append(self)
        return real_run(self, **kw)

    monkeypatch.setattr(Loop, "run", spy)
    res = sim.run(pmsm, duration=0.5, bus="inproc")
    assert len(loops) == 1 and loops[0].lockstep is not None
    # INIT -> READY in cycle 0, RUNNING from cycle 1: 0.5 s of rows after one start-up cycle
    n = round(0.5 * pmsm.control.rate_hz)
    assert res.cycles == n and res.loop["timing"]["cycles"] == n + 1
    assert res.final_state == "RUNNING" and res.faults == () and res.running.all()
    assert res.loop["states"] == {"pmsm_linear_eda": "STOPPING"}  # the loop's own shutdown


def test_same_seed_same_arrays_other_seed_other_noise(pmsm):
    a = sim.run(pmsm, duration=1.0, seed=3, bus="inproc")
    b = sim.run(pmsm, duration=1.0, seed=3, bus="inproc")
    c = sim.run(pmsm, duration=1.0, seed=4, bus="inproc")
    for name in ARRAYS:
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert a.metrics() == b.metrics()
    assert not np.array_equal(a.x, c.x)


def test_same_seed_same_arrays_over_virtual_can(pmsm):
    a = sim.run(pmsm, duration=0.5, seed=1, bus="virtual")
    b = sim.run(pmsm, duration=0.5, seed=1, bus="virtual")
    for name in ARRAYS:
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name


def test_a_non_finite_sensor_faults_the_axis_as_in_the_daemon(pmsm, monkeypatch):
    _broken_sensor(monkeypatch, "i_a", 0.3, math.nan)
    res = sim.run(pmsm, duration=1.0, bus="inproc")
    assert res.final_state == "FAULT"
    assert [f["code"] for f in res.faults] == ["nonfinite_sensor"]
    assert "i_a" in res.faults[0]["text"]
    # running until the sensor broke, then the safe command every cycle
    k = int(np.argmin(res.running))
    assert res.running[:k].all() and not res.running[k:].any()
    assert k * res.dt == pytest.approx(0.3, abs=2 * res.dt)
    safe = [pmsm.control.safe_command[c] for c in res.command_names]
    assert np.all(res.u[k:] == safe)
    assert np.all(np.isnan(res.ref[k:]))
    # the metrics cover the RUNNING rows only, and stay finite
    m = res.metrics()
    assert math.isfinite(m["rms_error"]) and math.isfinite(m["command_rate_rms"])
    s = res.summary()
    assert s["final_state"] == "FAULT" and s["faults"][0]["code"] == "nonfinite_sensor"
    assert s["running_fraction"] == pytest.approx(k / res.cycles)


def test_a_dead_sensor_goes_stale_and_faults(pmsm, monkeypatch):
    _broken_sensor(monkeypatch, "position", 0.2, None)
    res = sim.run(pmsm, duration=1.0, bus="inproc")
    assert res.final_state == "FAULT"
    assert res.faults[0]["code"] == "stale"
    max_age = pmsm.signals["position"].max_age_s
    k = int(np.argmin(res.running))
    # the last value stays until it is older than its max age
    assert k * res.dt == pytest.approx(0.2 + max_age, abs=3 * res.dt)


def test_sim_json_keeps_its_fields_and_says_how_the_axis_ended(capsys):
    rc = main(["sim", "pmsm_linear_eda", "--duration", "0.3", "--bus", "inproc", "--json"])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert SIM_JSON_FIELDS <= set(s)
    rate = load_profile("pmsm_linear_eda").control.rate_hz
    assert s["cycles"] == round(0.3 * rate) and s["final_state"] == "RUNNING" and s["faults"] == []


def test_a_faulted_sim_json_is_valid_json(monkeypatch, capsys):
    _broken_sensor(monkeypatch, "i_a", 0.0, math.inf)
    rc = main(["sim", "pmsm_linear_eda", "--duration", "0.2", "--bus", "inproc", "--json"])
    assert rc == 0
    out = capsys.readouterr().out
    s = json.loads(out, parse_constant=lambda c: pytest.fail(f"{c} in sim --json"))
    assert s["final_state"] == "FAULT" and s["rms_error"] is None and s["running_fraction"] == 0.0


def test_a_sim_that_faults_before_running_prints_what_it_has(monkeypatch, capsys):
    """No RUNNING cycle, so no error figures: the summary says n/a and why the axis ended."""
    _broken_sensor(monkeypatch, "i_a", 0.0, math.inf)
    rc = main(["sim", "pmsm_linear_eda", "--duration", "0.2", "--bus", "inproc"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "error: RMS n/a" in out and "saturated n/a % of cycles" in out
    assert "the axis ended in FAULT: " in out and "i_a" in out.split("ended in FAULT: ")[1]


def test_loop_sinks_get_the_daemons_records(pmsm):
    sink = ListSink()
    res = sim.run(pmsm, duration=0.2, bus="inproc", sinks=[sink])
    assert len(sink.of("cycle")) == res.loop["timing"]["cycles"]
    codes = [r["code"] for r in sink.of("event")]
    assert codes[:2] == ["ready", "running"]
    # the cycle records carry what the result holds
    cyc = sink.of("cycle")[1:]
    ax = cyc[10]["axes"]["pmsm_linear_eda"]
    assert ax["x"] == pytest.approx(list(res.x[10]), rel=0, abs=0)
    assert list(ax["u"].values()) == list(res.u[10])
    assert sink.closed


def test_an_observer_sees_every_running_cycle_and_may_end_the_run(pmsm):
    seen = []

    class Stop(Exception):
        pass

    def obs(k, t, x, r, u, cmd, diag):
        seen.append((k, t))
        assert set(cmd) == set(pmsm.control.commands) and "chi_hat" in diag
        if k == 99:
            raise Stop

    with pytest.raises(Stop):
        sim.run(pmsm, duration=1.0, bus="inproc", sinks=[obs])
    assert [k for k, _ in seen] == list(range(100))
    assert seen[-1][1] == pytest.approx(99 / pmsm.control.rate_hz)


@pytest.mark.slow  # forks plotting processes
def test_the_plot_is_drawn_by_a_child_and_its_errors_come_back(pmsm, tmp_path):
    from grc_hil.analysis.plotworker import PlotWorker
    from grc_hil.errors import InputError

    res = sim.run(pmsm, duration=0.2, bus="inproc")
    w = PlotWorker()
    w.plot_sim(res, str(tmp_path / "a.png"), pmsm.control)
    assert (tmp_path / "a.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    w = PlotWorker()
    with pytest.raises(InputError, match="gone"):  # the child's error, one line
        w.plot_sim(res, str(tmp_path / "gone" / "b.png"), pmsm.control)
    import multiprocessing

    w = PlotWorker()  # never asked to plot: closing ends the child
    w.close()
    assert not [p for p in multiprocessing.active_children() if p.name == "grc-hil-plot"]


@pytest.mark.slow  # forks plotting processes
def test_a_plot_child_ends_although_the_parent_catches_sigterm_and_a_sibling_holds_its_pipe():
    """In-process daemon runs install a SIGTERM handler; a forked plot child inherits it, and a
    second child inherits the first one's pipe end, so neither EOF nor SIGTERM used to end it:
    the interpreter then hung at exit joining it."""
    import multiprocessing
    import signal

    from grc_hil.analysis.plotworker import PlotWorker

    prev = signal.signal(signal.SIGTERM, lambda *_: None)
    try:
        first = PlotWorker()
        sibling = PlotWorker()  # forked after `first`: holds first's parent end of the pipe
        first.close()
        sibling.close()
    finally:
        signal.signal(signal.SIGTERM, prev)
    assert not [p for p in multiprocessing.active_children() if p.name == "grc-hil-plot"]
