"""How an axis enters its planned program (reference.start): from where it is measured to
be, by an approach no faster than the program moves, or the program as written."""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np
import pytest

from grc_hil.analysis import sim
from grc_hil.config.profile import load_profile
from grc_hil.errors import ConfigError
from grc_hil.inputs.trajectory import Approach, Shifted, Start, build_reference

_PROGRAM = {"kind": "quintic", "q0": 1.0, "q1": 3.0, "duration": 2.0, "t0": 0.5}


def _peaks(ref, t0, t1, n=4000):
    ts = np.linspace(t0, t1, n)
    s = np.array([ref.sample(t) for t in ts])
    return np.max(np.abs(s[:, 1])), np.max(np.abs(s[:, 2]))


@pytest.mark.parametrize("x", [-2.0, 6.0, 1.5])
def test_an_approach_starts_where_the_axis_is_and_joins_the_program_no_faster_than_it_moves(x):
    prog = build_reference(_PROGRAM, "t")
    st = Start(prog)
    ref, T = st.enter(x, 1e-3)
    assert isinstance(ref, Approach) and T > 0
    x_a, v_a, a_a = ref.sample(0.0)
    assert (x_a, v_a, a_a) == pytest.approx((x, 0.0, 0.0), abs=1e-12)  # from rest
    # continuous into the program, which then runs T late
    for a, b in zip(ref.sample(T - 1e-9), prog.sample(0.0)):
        assert a == pytest.approx(b, abs=1e-6)
    for t in (T, T + 0.7, T + 2.3, T + 5.0):
        assert ref.sample(t) == prog.sample(t - T)
    vp, ap = _peaks(ref, 0.0, T)  # within the program's own peaks
    assert vp <= st.v_max * (1 + 1e-6) and ap <= st.a_max * (1 + 1e-3)
    # and monotone: never beyond either end (no excursion away from the program)
    xs = [ref.sample(t)[0] for t in np.linspace(0.0, T, 500)]
    assert min(xs) >= min(x, 1.0) - 1e-9 and max(xs) <= max(x, 1.0) + 1e-9
    assert ref.duration == pytest.approx(T + prog.duration)


@pytest.mark.parametrize(
    "section",
    [
        {"kind": "quintic", "q0": 0.0, "q1": 1.0, "duration": 1.0, "t0": 2.0},
        {"kind": "trapezoid", "q0": 0.0, "q1": 1.0, "v_max": 1.0, "a_max": 2.0, "t0": 3.0},
    ],
)
def test_a_program_that_starts_late_is_paced_by_its_motion_after_the_hold(section):
    prog = build_reference(section, "t")
    st = Start(prog)
    vp, ap = _peaks(prog, 0.0, prog.t_start + prog.duration)
    assert st.v_max == pytest.approx(vp, rel=0.01) and st.a_max == pytest.approx(ap, rel=0.05)
    assert st.v_max > 0 and st.a_max > 0
    ref, T = st.enter(-3.0, 1e-3)
    assert isinstance(ref, Approach) and T > 0


def test_an_axis_nearer_than_two_cycles_of_motion_gets_the_program_as_written():
    prog = build_reference(_PROGRAM, "t")
    st = Start(prog)
    near = st.v_max * 2e-3 * 0.5  # half of what the program moves in two 1 ms cycles
    for x in (1.0, 1.0 + near, 1.0 - near):
        ref, T = st.enter(x, 1e-3)
        assert ref is prog and T == 0.0


def test_start_program_and_a_never_moving_program_are_entered_as_written():
    prog = build_reference({**_PROGRAM, "start": "program"}, "t")
    assert prog.start == "program"
    assert Start(prog).enter(-5.0, 1e-3) == (prog, 0.0)
    hold = build_reference({"kind": "quintic", "q0": 1.0, "q1": 1.0, "duration": 1.0}, "t")
    assert Start(hold).enter(-5.0, 1e-3) == (hold, 0.0)  # GRC's Sat(u0) bounds that move


def test_a_velocity_program_is_moved_to_the_measured_position():
    prog = build_reference({"kind": "velocity", "points": [[0, 0], [1, 2], [3, 2], [4, 0]]}, "t")
    ref, T = Start(prog, error_state=1).enter(7.5, 1e-3)
    assert isinstance(ref, Shifted) and T == 0.0
    for t in (0.0, 0.5, 2.0, 3.9):
        x, v, a = ref.sample(t)
        assert (x - 7.5, v, a) == pytest.approx(prog.sample(t))


@pytest.mark.parametrize("bad", ["approach", 1, None, True])
def test_an_unknown_start_is_refused_naming_the_key(bad):
    with pytest.raises(ConfigError) as e:
        build_reference({**_PROGRAM, "start": bad}, "p.yaml")
    assert "reference.start" in str(e.value) and "measured" in str(e.value)


def _offset(name, position):
    p = load_profile(name)
    plant = dict(p.plant)
    plant["initial"] = {**(plant.get("initial") or {}), "position": position}
    return dataclasses.replace(p, plant=plant)


def test_a_sim_whose_plant_starts_away_from_the_program_approaches_it_and_tracks():
    nominal = sim.run(load_profile("universal_motor_eda"), seed=0, bus="inproc").metrics()["rms_error"]
    p = _offset("universal_motor_eda", 3.0)  # rad: half a state unit away from x_d(0) = 0
    r = sim.run(p, seed=0, bus="inproc")
    assert r.final_state == "RUNNING"
    assert r.ref[0, 0] == pytest.approx(r.x[0, 0], abs=1e-3)  # the reference starts at x1
    assert r.ref[0, 0] == pytest.approx(3.0 / 6.25, abs=1e-3)
    assert r.metrics()["rms_error"] < 2.0 * nominal
    p.reference.start = "program"
    try:
        as_written = sim.run(p, seed=0, bus="inproc")
    finally:
        p.reference.start = "measured"
    assert as_written.ref[0, 0] == 0.0
    assert as_written.metrics()["rms_error"] > 20 * nominal


def test_the_loop_reports_the_approach_as_an_event():
    from grc_hil.runtime.handoff import ListSink
    from grc_hil.runtime.records import EVENT

    sink = ListSink()
    sim.run(_offset("universal_motor_eda", 3.0), duration=0.5, seed=0, bus="inproc", sinks=[sink])
    ev = [r for r in sink.records if r[0] == EVENT and r[4] == "approach"]
    assert len(ev) == 1 and ev[0][2] == "info" and ev[0][3] == "universal_motor_eda"
    assert "to the program's start 0" in ev[0][5] and math.isfinite(
        float(ev[0][5].split(" in ")[1].split()[0])
    )


def test_check_says_how_the_axis_enters_its_program(tmp_path, capsys):
    import yaml

    from grc_hil.cli import main
    from grc_hil.data import data_dir

    assert main(["check", "universal_motor_eda"]) == 0
    assert "start: measured, entered from the measured x1" in capsys.readouterr().out
    raw = yaml.safe_load(open(os.path.join(data_dir("profiles"), "universal_motor_eda.yaml")))
    raw["reference"]["start"] = "program"
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(raw))
    assert main(["check", str(path)]) == 0
    assert "start: program, run as written from t = 0" in capsys.readouterr().out
