"""Reference generators: boundary values and derivatives in closed form."""

import math

import numpy as np
import pytest
import yaml

from grc_hil.config.profile import load_profile, parse_profile
from grc_hil.errors import ConfigError
from grc_hil.inputs.trajectory import (
    Segments,
    Trapezoid,
    VelocityProgram,
    build_reference,
    quintic_coefficients,
)


def numeric_derivatives(ref, ts, h=1e-6):
    x = np.array([ref.sample(t)[0] for t in ts])
    v = np.array([ref.sample(t)[1] for t in ts])
    dx = np.array([(ref.sample(t + h)[0] - ref.sample(t - h)[0]) / (2 * h) for t in ts])
    dv = np.array([(ref.sample(t + h)[1] - ref.sample(t - h)[1]) / (2 * h) for t in ts])
    a = np.array([ref.sample(t)[2] for t in ts])
    return x, v, a, dx, dv


@pytest.mark.parametrize("bc", [(0, 0, 0, 0.1, 0, 0), (1.0, 0.5, 0.2, 2.0, -0.3, 0.1), (-2, 3, -1, 4, 0, 5)])
def test_quintic_meets_general_boundary_values(bc):
    q0, v0, a0, q1, v1, a1 = bc
    ref = Segments([(0.0, 2.5, quintic_coefficients(0.0, 2.5, q0, v0, a0, q1, v1, a1))])
    assert ref.sample(0.0) == pytest.approx((q0, v0, a0), abs=1e-9)
    assert ref.sample(2.5) == pytest.approx((q1, v1, a1), abs=1e-9)


def test_rest_to_rest_quintic_is_jazar_10_15_6():
    ref = build_reference({"kind": "quintic", "q0": 1.0, "q1": 3.0, "duration": 2.0}, "t")
    for t in np.linspace(0, 2, 9):
        s = t / 2
        assert ref.sample(t)[0] == pytest.approx(1 + 2 * (10 * s**3 - 15 * s**4 + 6 * s**5))


@pytest.mark.parametrize(
    "section",
    [
        {"kind": "quintic", "q0": 0, "q1": 5, "duration": 3, "t0": 0.5},
        {
            "kind": "via_points",
            "points": [{"t": 0, "q": 0}, {"t": 1, "q": 2}, {"t": 2.5, "q": 1}, {"t": 4, "q": 3, "v": 0.5}],
        },
        {"kind": "trapezoid", "q0": 0, "q1": 2, "v_max": 1, "a_max": 2},
        {"kind": "velocity", "points": [[0, 0], [1, 2], [2, 2], [2.5, -1], [4, 0]]},
    ],
)
def test_derivatives_are_the_analytic_ones(section):
    ref = build_reference(section, "t")
    ts = np.linspace(0.013, ref.duration - 0.013, 400)
    _x, v, a, dx, dv = numeric_derivatives(ref, ts)
    assert v == pytest.approx(dx, abs=1e-4)
    # acceleration may jump at knots (trapezoid, velocity program): compare away from them
    smooth = np.abs(np.diff(np.r_[a, a[-1]])) < 1e-3
    assert a[smooth] == pytest.approx(dv[smooth], abs=1e-3)


def test_via_points_are_continuous_and_pass_through_the_points():
    pts = [{"t": 0, "q": 0}, {"t": 1, "q": 2}, {"t": 2.5, "q": 1}, {"t": 4, "q": 3}]
    ref = build_reference({"kind": "via_points", "points": pts}, "t")
    for p in pts:
        assert ref.sample(p["t"])[0] == pytest.approx(p["q"])
    for t in (1.0, 2.5):
        left, right = ref.sample(t - 1e-9), ref.sample(t + 1e-9)
        assert left[0] == pytest.approx(right[0], abs=1e-6)
        assert left[1] == pytest.approx(right[1], abs=1e-6)
    assert ref.sample(2.5)[1] == 0.0  # a reversal: zero velocity at the point


def test_trapezoid_respects_its_bounds_and_ends_at_rest():
    ref = Trapezoid(0.0, 2.0, v_max=1.0, a_max=2.0)
    ts = np.linspace(0, ref.duration + 1, 2000)
    vs = [ref.sample(t)[1] for t in ts]
    acc = [ref.sample(t)[2] for t in ts]
    assert max(vs) == pytest.approx(1.0) and max(map(abs, acc)) == 2.0
    assert ref.sample(ref.duration + 1) == (2.0, 0.0, 0.0)
    tri = Trapezoid(0.0, 0.1, v_max=10.0, a_max=1.0)  # never reaches v_max
    assert tri.v == pytest.approx(math.sqrt(0.1))


def test_velocity_program_position_is_its_exact_integral():
    ref = VelocityProgram([(0, 0), (1, 2), (3, 2), (4, 0)])
    assert ref.sample(4.0)[0] == pytest.approx(1 + 4 + 1)
    assert ref.sample(5.0) == pytest.approx((6.0, 0.0, 0.0))


def test_a_reference_in_its_own_file(tmp_path):
    base = yaml.safe_load(open(load_profile("hda_cylinder").source))
    (tmp_path / "traj.yaml").write_text(
        yaml.safe_dump({"reference": {"kind": "trapezoid", "q0": 0, "q1": 5, "v_max": 4, "a_max": 10}})
    )
    base["reference"] = {"kind": "file", "path": "traj.yaml", "error_state": "x1"}
    p = parse_profile(base, str(tmp_path / "p.yaml"))
    assert isinstance(p.reference, Trapezoid) and p.reference.sample(10)[0] == 5.0
    base["reference"]["path"] = "missing.yaml"
    with pytest.raises(ConfigError, match=r"missing\.yaml"):
        parse_profile(base, str(tmp_path / "p.yaml"))


@pytest.mark.parametrize(
    "section,path",
    [
        ({"kind": "quintic", "q0": 0, "q1": 1}, "reference.duration"),
        ({"kind": "quintic", "q0": 0, "q1": 1, "duration": -1}, "reference.duration"),
        ({"kind": "via_points", "points": [{"t": 0, "q": 0}, {"t": 0, "q": 1}]}, "reference.points[1].t"),
        ({"kind": "velocity", "points": [[0, 0], ["a", 1]]}, "reference.points[1]"),
        ({"kind": "trapezoid", "q0": 0, "q1": 1, "v_max": 0, "a_max": 1}, "reference.v_max"),
        ({"kind": "spline"}, "reference.kind"),
    ],
)
def test_bad_reference_sections_name_the_key(section, path):
    with pytest.raises(ConfigError) as e:
        build_reference(section, "p.yaml")
    assert e.value.path == path
