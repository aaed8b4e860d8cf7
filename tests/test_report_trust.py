"""`grc-hil report` an engineer can trust: run metadata, times since the start, statistics over
RUNNING only, FAULT periods shaded in the plots, units on every axis; the sim plot's units."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
from fakes import saved_axes

from grc_hil.analysis.report import periods
from grc_hil.cli import main
from grc_hil.config.profile import load_profile, resolve
from grc_hil.telemetry.mcap import McapLogger
from grc_hil.telemetry.runmeta import run_metadata

T0 = 1.7e9  # wall time of the loop's t = 0
N = 1000  # 1 ms cycles: INIT 0-0.1 s, RUNNING, FAULT 0.4-0.6 s, RUNNING again


def _mode(i: int) -> str:
    if i < 100:
        return "INIT"
    if 400 <= i < 600:
        return "FAULT"
    return "RUNNING"


def write_faulted_run(path, metadata=None):
    from grc_hil.runtime.records import AxisInfo, axis_record, event_record, loop_record, start_record
    from grc_hil.runtime.safety import AxisState, Fault

    prof = load_profile("pmsm_linear_eda")
    spec = prof.control
    info = AxisInfo.of("lift", spec.commands, *zip(*spec.command_limits), spec=spec)
    meta = metadata or run_metadata("run", [("lift", prof, "grc", "virtual:channel=rig")], config="rig.yaml")
    stale = Fault("stale", "position is 6 ms old", 0.4)
    with McapLogger(path, node="rig", profile_text=prof.text, metadata=meta) as log:
        log.offer(start_record([info], node="rig", rate_hz=1000.0, wall_offset=T0))
        for i in range(N):
            mode = _mode(i)
            running = mode == "RUNNING"
            # a huge error outside RUNNING: it must not reach the statistics
            e1 = (0.5 if i % 2 else -0.5) if running else 100.0
            u = 170.0 if mode == "FAULT" else 10.0  # at the limit only in FAULT
            log.offer(
                axis_record(
                    i,
                    i * 1e-3,
                    state=getattr(AxisState, mode),
                    fault=stale if mode == "FAULT" else None,
                    x=[e1, 0.0, 0.0, 0.0],
                    ref=[0.0, 0.0, 0.0],
                    u_raw=[u, 0.0],
                    u=[u, 0.0],
                    diag=[(e1, 0.0, 0.0, 0.0), (0.01, 0.02, 0.0, 0.0), (0.0, 0.0, u, 0.0), (0.0, 0.0, u, 0.0)]
                    if running
                    else (),
                )
            )
            log.offer(loop_record(i, i * 1e-3, total=40e-6))
        log.offer(
            event_record(0.4, "error", "lift", "stale", "RUNNING -> FAULT: stale: position is 6 ms old")
        )
        log.offer(event_record(0.6, "info", "lift", "reset", "FAULT -> READY: reset"))
    return prof, log.paths


@pytest.fixture(scope="module")
def faulted_report(tmp_path_factory):
    """`grc-hil report --json` of the faulted run, once for the tests that read it: its
    summary, its output folder and the (x, y) labels of every axis of every figure drawn."""
    import contextlib
    import io

    tmp = tmp_path_factory.mktemp("faulted")
    _, paths = write_faulted_run(tmp / "run.mcap")
    out = tmp / "rep"
    buf = io.StringIO()
    with saved_axes() as axes, contextlib.redirect_stdout(buf):
        assert main(["report", *map(str, paths), "--out", str(out), "--json"]) == 0
    seen = [(a["xlabel"], a["ylabel"]) for a in axes]
    return json.loads(buf.getvalue()), out, seen


def test_periods():
    t = np.arange(6) * 0.1
    assert periods(t, np.array([0, 1, 1, 0, 0, 1], bool)) == [(0.1, pytest.approx(0.3)), (0.5, 0.5)]
    assert periods(t, np.zeros(6, bool)) == []


def test_statistics_over_running_only_and_fault_periods(faulted_report):
    summ, out, _ = faulted_report
    ax = summ["axes"]["lift"]
    assert ax["samples"] == N and ax["running_samples"] == 700
    assert ax["running_s"] == pytest.approx(0.7)
    # in SI (x_L is 100·position: 0.5 cm = 0.005 m); the 100s were not RUNNING
    x_l = ax["states"]["x_L"]
    assert x_l["unit"] == "m" and x_l["signal"] == "position" and x_l["si"] is True
    assert x_l["rms_error"] == pytest.approx(0.005) and x_l["max_abs_error"] == pytest.approx(0.005)
    assert x_l["controller_unit"] == "cm" and x_l["rms_error_controller_units"] == pytest.approx(0.5)
    assert x_l["max_abs_error_controller_units"] == pytest.approx(0.5)
    assert ax["commands"]["u_q"]["saturated_fraction"] == 0.0 and ax["commands"]["u_q"]["max"] == 10.0
    assert ax["commands"]["u_q"]["unit"] == "V"
    assert ax["fault_periods"] == [{"start_s": 0.4, "end_s": 0.6, "duration_s": pytest.approx(0.2)}]
    assert "RUNNING cycles only" in summ["statistics_over"]
    # events on the run's own clock, not in epoch seconds
    assert [round(e["t_s"], 6) for e in summ["events"]] == [0.4, 0.6]
    md = (out / "summary.md").read_text()
    assert "over RUNNING cycles only" in md
    assert "1000 samples, 700 RUNNING (0.700 s); FAULT 0.200 s in 1 period(s)." in md
    assert "| 0.400 | 0.600 | 0.200 |" in md
    assert "| 0.400 | error | rig/lift | stale |" in md and "1700000000" not in md
    assert "| u_q | V | 10 | 10 | [-170, 170] | 0.00 % |" in md
    assert "| x_L | position | m | 0.005 | 0.005 | cm | 0.5 |" in md and "States in SI" in md
    # the run's metadata
    sha = hashlib.sha256(open(resolve("pmsm_linear_eda")).read().encode()).hexdigest()
    assert f"| lift | pmsm_linear_eda | `{sha}` | grc | `virtual:channel=rig` |" in md
    assert (
        "| command | run |" in md and "| config | rig.yaml |" in md and "| seed | none (a live run) |" in md
    )
    assert "| started | 2023-11-14 22:13:20 UTC |" in md


def _fault_tint(png) -> int:
    """The tallest vertical run of FAULT-shading pixels (tab:red at 15 % over white) in any
    pixel column: a shaded band spans a panel's height, a horizontal line crosses a column
    in a few pixels."""
    import matplotlib.image as mpimg

    img = mpimg.imread(png)[..., :3] * 255
    tint = np.array([249, 223, 222])
    return int((np.abs(img - tint).max(axis=2) <= 6).sum(axis=0).max())


def test_fault_periods_are_shaded_in_every_plot(faulted_report):
    _, out, _ = faulted_report
    for name in (
        "lift_states.png",
        "lift_errors.png",
        "lift_commands.png",
        "lift_chi_hat.png",
        "loop_timing.png",
    ):
        assert _fault_tint(out / name) > 100, name


def test_no_shading_without_faults(tmp_path, capsys):
    """A sim log's report: no FAULT shading, the run as `sim` logged it, and its plots' axes
    in SI (the profile keeps x_L in cm and i_q in units of 33.3 A)."""
    prof = load_profile("pmsm_linear_eda")
    path = tmp_path / "sim.mcap"
    assert main(["sim", "pmsm_linear_eda", "--duration", "0.3", "--seed", "7", "--mcap", str(path)]) == 0
    capsys.readouterr()
    out = tmp_path / "rep"
    with saved_axes() as axes:
        assert main(["report", str(path), "--out", str(out), "--json"]) == 0
    seen = [a["ylabel"] for a in axes]
    summ = json.loads(capsys.readouterr().out)
    for label in (
        "x_L: position [m]",
        "i_q: q of i_a, i_b [A]",
        "e x_L: position [m]",
        "e i_d: d of i_a, i_b [A]",
    ):
        assert label in seen, (label, seen)
    assert not any("cm" in y or "33.3" in y for y in seen), seen
    for name in ("pmsm_linear_eda_states.png", "pmsm_linear_eda_commands.png"):
        assert _fault_tint(out / name) < 20, name
    # what sim wrote into the log, as the report shows it
    run = summ["run"]
    assert run["command"] == "sim" and run["seed"] == "7" and run["bus"] == "inproc"
    assert run["controller"] == "grc" and run["profile"] == "pmsm_linear_eda"
    assert run["profile_sha256"] == hashlib.sha256(prof.text.encode()).hexdigest()
    from grc_hil import __version__

    assert run["version"] == __version__
    md = (out / "summary.md").read_text()
    assert "| seed | 7 |" in md and f"| grc-hil version | {__version__} |" in md
    ax = summ["axes"]["pmsm_linear_eda"]
    assert ax["commands"]["u_q"]["unit"] == "V" and ax["commands"]["u_d"]["unit"] == "V"


def test_every_plot_axis_has_a_unit(faulted_report):
    """The labels matplotlib drew, read back from the report's figures."""
    _, _, seen = faulted_report
    assert seen
    for xl, yl in seen:
        for label in (xl, yl):
            if label:
                assert "[" in label and "]" in label and "unit not logged" not in label, label
    assert ("", "u_q [V]") in seen and ("t [s]", "u_d [V]") in seen and ("t [s]", "cycle time [µs]") in seen


def test_sim_plot_commands_in_volts_with_a_limits_legend(tmp_path):
    from grc_hil.analysis import plots, sim

    prof = load_profile("pmsm_linear_eda")
    res = sim.run(prof, duration=0.1, bus="inproc")
    with saved_axes() as axes:
        plots.plot_sim(res, str(tmp_path / "x.png"), command_units=plots.command_units(prof.control))
    seen = {a["ylabel"]: a["legend"] for a in axes}
    assert seen["u_q [V]"] == ["u_q written", "limits [-170, 170] V"]
    assert seen["u_d [V]"] == ["u_d written", "limits [-170, 170] V"]


@pytest.mark.slow  # `sim --plot` forks the plotting process
def test_sim_plot_in_si(tmp_path, capsys):
    """`sim --plot`: the tracked state and its error in m (the profile's x_L is in cm), the
    plotted numbers the measured positions; commands in V."""
    from grc_hil.analysis import plots, sim
    from grc_hil.units import states_si

    prof = load_profile("pmsm_linear_eda")
    res = sim.run(prof, duration=0.2, bus="inproc", seed=1)
    with saved_axes() as axes:
        plots.plot_sim(
            res,
            str(tmp_path / "x.png"),
            command_units=plots.command_units(prof.control),
            states_si=states_si(prof),
        )
    seen = {a["ylabel"]: a["lines"] for a in axes}
    import matplotlib.pyplot as plt  # Agg, as saved_axes set it

    real_save = plt.Figure.savefig
    assert set(seen) == {"x_L: position [m]", "error x_L: position [m]", "u_q [V]", "u_d [V]"}
    desired, measured = seen["x_L: position [m]"]
    np.testing.assert_allclose(measured, res.x[:, 0] / 100.0)
    np.testing.assert_allclose(desired, res.desired[:, 0] / 100.0)
    np.testing.assert_allclose(seen["error x_L: position [m]"][0], res.error / 100.0)
    # and through the command line: the plotting process (forked, so it has the spy too)
    # writes down the labels it drew
    labels = tmp_path / "labels.txt"

    def spy_to_file(fig, *a, **k):
        with open(labels, "a") as f:
            f.writelines(ax.get_ylabel() + "\n" for ax in fig.axes)
        return real_save(fig, *a, **k)

    png = tmp_path / "cli.png"
    plt.Figure.savefig = spy_to_file
    try:
        assert main(["sim", "pmsm_linear_eda", "--duration", "0.1", "--plot", str(png)]) == 0
    finally:
        plt.Figure.savefig = real_save
    capsys.readouterr()
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert labels.read_text().splitlines() == [
        "x_L: position [m]",
        "error x_L: position [m]",
        "u_q [V]",
        "u_d [V]",
    ]


def test_names_survive_messages_sent_before_the_axis_was_set_up(monkeypatch):
    """A daemon's first INIT messages name no states; the report keeps the names of the
    others, and χ̂ is the last one the controller had (not the empty STOPPING cycles)."""
    from grc_hil.analysis import report

    def msg(i, mode, named):
        names = ["s", "v"] if named else []
        return {
            "t": i * 0.01,
            "mode": mode,
            "state_names": names,
            "units": ["cm", "cm/s"] if named else [],
            "u_names": ["u0", "u1"] if named else [],
            "x": {"s": 1.0, "v": 2.0},
            "x_d": {"s": 0.5, "v": 2.0},
            "e": {"s": 0.5, "v": 0.0},
            "chi_hat": {"u0": 0.25 * i, "u1": 0.5} if mode == "RUNNING" else {},
        }

    msgs = (
        [msg(0, "INIT", False)] + [msg(i, "RUNNING", True) for i in range(1, 5)] + [msg(5, "STOPPING", False)]
    )
    monkeypatch.setattr(report, "read_messages", lambda paths: (("/grc/a/state", 0, m) for m in msgs))
    monkeypatch.setattr(report, "read_metadata", lambda paths: {})
    summ = report.summarise(report.RunData.load(["x"]))
    ax = summ["axes"]["a"]
    assert list(ax["states"]) == ["s", "v"] and ax["states"]["s"]["unit"] == "cm"
    assert ax["states"]["s"]["rms_error"] == pytest.approx(0.5) and ax["running_samples"] == 4
    assert ax["chi_hat_final"] == [1.0, 0.5]


def _sim_log(tmp_path, name="pmsm_linear_eda", duration=1.0, seed=3):
    """A sim's MCAP log as `sim --mcap` writes it, and the SimResult of that run."""
    from grc_hil.analysis import sim
    from grc_hil.telemetry.records import open_telemetry

    prof = load_profile(name)
    log = McapLogger(
        tmp_path / "sim.mcap",
        node="sim",
        profile_text=prof.text,
        metadata=run_metadata("sim", [(prof.name, prof, "grc", "virtual")], seed=seed),
        start=False,
        fsync="none",
    )
    tee = open_telemetry([log], "sim", mode="inline")
    try:
        res = sim.run(prof, duration=duration, seed=seed, bus="virtual", sinks=[tee], progress=False)
    finally:
        tee.close()
    return prof, res, log.paths


def test_report_of_a_sim_log_is_in_si_and_equals_the_signals(tmp_path):
    """The profile keeps x_L in cm and i_q in units of 33.3 A; the report shows metres and
    amperes, and its numbers are the emulator's: position and i_q as the plant has them (the
    plots' axes of a sim log: test_no_shading_without_faults)."""
    from grc_hil.analysis import report

    prof, res, paths = _sim_log(tmp_path)
    d = report.RunData.load(paths)
    axis = prof.name
    x = report._arr(d.state[axis]["x"])
    cols = d.state_columns(axis, x.shape[1])
    assert [c.label for c in cols] == [
        "x_L: position [m]",
        "xdot_L: velocity [m/s]",
        "i_q: q of i_a, i_b [A]",
        "i_d: d of i_a, i_b [A]",
    ]
    # every logged position is the sim's measured one, in m (the profile scales by 100)
    pos = cols[0].value(x[:, 0])
    np.testing.assert_allclose(pos[-len(res.x) :], res.x[:, 0] / 100.0, rtol=0, atol=1e-12)
    # the last sample against the plant's noise-free truth after the run: within a cycle's
    # travel and the encoder's resolution (a cm/m mix-up would be 100 times off)
    assert pos[-1] == pytest.approx(res.truth["position"], abs=1e-5)
    assert cols[2].value(x[-1, 2]) == pytest.approx(res.truth["i_q"], abs=2.0)  # A, not 33.3 A
    assert cols[3].value(x[-1, 3]) == pytest.approx(res.truth["i_d"], abs=2.0)
    # the tables: SI next to the controller units `sim --json` reports
    st = report.summarise(d)["axes"][axis]["states"]["x_L"]
    assert st["unit"] == "m" and st["controller_unit"] == "cm"
    assert st["rms_error_controller_units"] == pytest.approx(res.metrics()["rms_error"], rel=1e-9)
    assert st["rms_error"] == pytest.approx(res.metrics()["rms_error"] / 100.0, rel=1e-9)


def test_states_si_of_every_shipped_profile_and_non_si_signals():
    """Every shipped profile's states reach SI; a signal in bar, mm, rpm or deg is converted
    and says so; a unit grc-hil does not know stays as it is, flagged."""
    import dataclasses

    from grc_hil.config.profile import shipped_profiles
    from grc_hil.units import StateSI, parse_states_si, states_si, states_si_json, to_si

    for name in shipped_profiles():
        prof = load_profile(name)
        for s in states_si(prof):
            assert s.known and s.si_unit in ("m", "m/s", "m/s²", "Pa", "A", "rad", "rad/s"), (name, s)
        back = parse_states_si(states_si_json(prof))  # what the run metadata carries
        assert list(back) == [s.name for s in prof.control.states]
    assert to_si("bar") == ("Pa", 1e5, True) and to_si("mm") == ("m", 1e-3, True)
    assert to_si("rpm")[:2] == ("rad/s", pytest.approx(2 * np.pi / 60))
    assert to_si("deg")[:2] == ("rad", pytest.approx(np.pi / 180)) and to_si("furlong") == (
        "furlong",
        1.0,
        False,
    )
    # P_l = 1e-6 · (p_a − p_b) with the pressures in bar; an offset of 2 bar on a position in mm
    p = StateSI("P_l", "MPa", 10.0, 0.0, "p_a − p_b", "bar", "Pa", 1e5, True)
    assert p.value(25.0) == pytest.approx(2.5e5) and p.error(1.0) == pytest.approx(1e4)
    assert p.converted == "bar → Pa (× 100000)"
    q = dataclasses.replace(p, name="x", scale=0.5, offset=2.0, signal_unit="mm", si_unit="m", si_factor=1e-3)
    assert q.value(1.0) == pytest.approx(4e-3) and q.error(1.0) == pytest.approx(2e-3)
    assert parse_states_si("not json") == {} and parse_states_si('[{"name": "x", "scale": 0}]') == {}


def test_a_signal_in_mm_is_converted_to_m_and_the_summary_says_so(tmp_path, capsys):
    """A drive that reports its position in mm (scale 0.1: x_L still in cm): the report shows
    metres, names the conversion, and keeps the controller-unit figures."""
    text = open(resolve("pmsm_linear_eda")).read()
    text = text.replace("position: {unit: m,", "position: {unit: mm,").replace(
        "x1: {name: x_L, unit: cm, signal: position, scale: 100.0}",
        "x1: {name: x_L, unit: cm, signal: position, scale: 0.1}",
    )
    path = tmp_path / "mm_drive.yaml"
    path.write_text(text)
    prof = load_profile(str(path))
    assert prof.signals["position"].unit == "mm" and prof.control.states[0].scale == 0.1
    meta = run_metadata("run", [("lift", prof, "grc", "virtual")])
    _, paths = write_faulted_run(tmp_path / "run.mcap", metadata=meta)
    out = tmp_path / "rep"
    assert main(["report", *map(str, paths), "--out", str(out), "--json"]) == 0
    st = json.loads(capsys.readouterr().out)["axes"]["lift"]["states"]["x_L"]
    # e = 0.5 cm of x_L is 5 mm of the signal: 0.005 m
    assert st["unit"] == "m" and st["rms_error"] == pytest.approx(0.005)
    assert st["converted"] == "mm → m (× 0.001)" and st["rms_error_controller_units"] == pytest.approx(0.5)
    md = (out / "summary.md").read_text()
    assert "Converted to SI: x_L: mm → m (× 0.001)." in md


def test_the_wheel_report_says_its_states_are_the_motors(tmp_path, capsys):
    """hda_wheel_motor keeps travel and ground speed in cm from the motor's encoder (rad):
    SI is the signal's, and the summary says that it is the motor's quantity."""
    from grc_hil.analysis import report

    prof = load_profile("hda_wheel_motor")
    d = report.RunData()
    d.run = run_metadata("sim", [(prof.name, prof, "grc", "virtual")], seed=1)
    d.meta[prof.name] = {"state_names": [s.name for s in prof.control.states]}
    cols = d.state_columns(prof.name, 4)
    assert [c.label for c in cols] == [
        "s_ground: position [rad]",
        "v_ground: velocity [rad/s]",
        "P_l: p_a − p_b [Pa]",
        "W_x_v: spool [m]",
    ]
    # 1 cm at the ground is 1/4.80226 rad at the motor; 1 (2.56e+06 Pa) is 1/3.9e-7 Pa
    assert cols[0].error(1.0) == pytest.approx(1 / 4.80226) and cols[2].value(1.0) == pytest.approx(
        1 / 3.9e-7
    )
    states = {
        c.name: {"signal": c.si.signal, "unit": c.unit, "controller_unit": c.controller_unit, "si": True}
        for c in cols
    }
    note = report._si_note(states)
    assert "s_ground (cm) from position in rad; v_ground (cm/s) from velocity in rad/s." in note
