"""`grc-hil report` an engineer can trust: run metadata, times since the start, statistics over
RUNNING only, FAULT periods shaded in the plots, units on every axis; the sim plot's units."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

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


def test_periods():
    t = np.arange(6) * 0.1
    assert periods(t, np.array([0, 1, 1, 0, 0, 1], bool)) == [(0.1, pytest.approx(0.3)), (0.5, 0.5)]
    assert periods(t, np.zeros(6, bool)) == []


def test_statistics_over_running_only_and_fault_periods(tmp_path, capsys):
    _, paths = write_faulted_run(tmp_path / "run.mcap")
    out = tmp_path / "rep"
    assert main(["report", *map(str, paths), "--out", str(out), "--json"]) == 0
    summ = json.loads(capsys.readouterr().out)
    ax = summ["axes"]["lift"]
    assert ax["samples"] == N and ax["running_samples"] == 700
    assert ax["running_s"] == pytest.approx(0.7)
    assert ax["states"]["x_L"]["rms_error"] == pytest.approx(0.5)  # the 100s were not RUNNING
    assert ax["states"]["x_L"]["max_abs_error"] == pytest.approx(0.5)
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


def test_fault_periods_are_shaded_in_every_plot(tmp_path, capsys):
    _, paths = write_faulted_run(tmp_path / "run.mcap")
    assert main(["report", *map(str, paths), "--out", str(tmp_path / "f")]) == 0
    for name in (
        "lift_states.png",
        "lift_errors.png",
        "lift_commands.png",
        "lift_chi_hat.png",
        "loop_timing.png",
    ):
        assert _fault_tint(tmp_path / "f" / name) > 100, name


def test_no_shading_without_faults(tmp_path, capsys):
    prof = load_profile("pmsm_linear_eda")
    path = tmp_path / "sim.mcap"
    assert main(["sim", "pmsm_linear_eda", "--duration", "0.3", "--seed", "7", "--mcap", str(path)]) == 0
    capsys.readouterr()
    out = tmp_path / "rep"
    assert main(["report", str(path), "--out", str(out), "--json"]) == 0
    summ = json.loads(capsys.readouterr().out)
    for name in ("pmsm_linear_eda_states.png", "pmsm_linear_eda_commands.png"):
        assert _fault_tint(out / name) < 20, name
    # what sim wrote into the log, as the report shows it
    run = summ["run"]
    assert run["command"] == "sim" and run["seed"] == "7" and run["bus"] == "virtual"
    assert run["controller"] == "grc" and run["profile"] == "pmsm_linear_eda"
    assert run["profile_sha256"] == hashlib.sha256(prof.text.encode()).hexdigest()
    from grc_hil import __version__

    assert run["version"] == __version__
    md = (out / "summary.md").read_text()
    assert "| seed | 7 |" in md and f"| grc-hil version | {__version__} |" in md
    ax = summ["axes"]["pmsm_linear_eda"]
    assert ax["commands"]["u_q"]["unit"] == "V" and ax["commands"]["u_d"]["unit"] == "V"


def test_every_plot_axis_has_a_unit(tmp_path):
    """The labels matplotlib drew, read back from the report's figures."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from grc_hil.analysis import report

    _, paths = write_faulted_run(tmp_path / "run.mcap")
    d = report.RunData.load(paths)
    seen = []
    real_save = plt.Figure.savefig

    def spy(fig, *a, **k):
        for ax in fig.axes:
            seen.append((ax.get_xlabel(), ax.get_ylabel()))
        return real_save(fig, *a, **k)

    plt.Figure.savefig = spy
    try:
        report.plot(d, tmp_path)
    finally:
        plt.Figure.savefig = real_save
    assert seen
    for xl, yl in seen:
        for label in (xl, yl):
            if label:
                assert "[" in label and "]" in label and "unit not logged" not in label, label
    assert ("", "u_q [V]") in seen and ("t [s]", "u_d [V]") in seen and ("t [s]", "cycle time [µs]") in seen


def test_sim_plot_commands_in_volts_with_a_limits_legend(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from grc_hil.analysis import plots, sim

    prof = load_profile("pmsm_linear_eda")
    res = sim.run(prof, duration=0.1, bus="inproc")
    seen = {}
    real_save = plt.Figure.savefig

    def spy(fig, *a, **k):
        for ax in fig.axes:
            leg = ax.get_legend()
            seen[ax.get_ylabel()] = [t.get_text() for t in leg.get_texts()] if leg else []
        return real_save(fig, *a, **k)

    plt.Figure.savefig = spy
    try:
        plots.plot_sim(res, str(tmp_path / "x.png"), command_units=plots.command_units(prof.control))
    finally:
        plt.Figure.savefig = real_save
    assert seen["u_q [V]"] == ["u_q written", "limits [-170, 170] V"]
    assert seen["u_d [V]"] == ["u_d written", "limits [-170, 170] V"]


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
