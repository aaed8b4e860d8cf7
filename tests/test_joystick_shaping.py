"""Shaping pipeline: dead band, expo, rate limit, integration, every deadman path."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from grc_hil.inputs import JoystickState, Shaper, ShaperParams, dead_band, expo, rate_limit, shape_axis
from grc_hil.inputs.shaping import AXIS_ERROR, ENABLE_RELEASED, INVALID, NO_INPUT, NOT_AVAILABLE, REARM, STALE

DT = 0.001
V_MAX, A_MAX = 2.0, 8.0


def params(**kw):
    base = dict(
        axis=0,
        dead_band=0.05,
        expo=0.0,
        v_max=V_MAX,
        a_max=A_MAX,
        deadman_s=0.2,
        enable_button=None,
        rearm_at_neutral=True,
    )
    base.update(kw)
    return ShaperParams(**base)


def st_(x, t, buttons=(True,), status=("ok",)):
    return JoystickState((x,), tuple(buttons), t, tuple(status))


def run(shaper, states, t0=0.0):
    """states: callable k -> JoystickState | None; returns list of (t, x, v, a)."""
    out = []
    for k, s in enumerate(states):
        t = t0 + k * DT
        out.append((t, *shaper.step(s(t) if callable(s) else s, t)))
    return out


def engaged(shaper, x=1.0, n=600, t0=0.0, **kw):
    """Drive to a steady full-speed state; returns the time reached."""
    for k in range(n):
        t = t0 + k * DT
        shaper.step(st_(0.0 if k < 5 else x, t, **kw), t)
    return t0 + (n - 1) * DT


# -- pure functions ------------------------------------------------------------------------


def test_dead_band_zero_inside_and_continuous_at_edge():
    d = 0.1
    assert dead_band(0.0, d) == 0.0
    assert dead_band(0.1, d) == 0.0 and dead_band(-0.1, d) == 0.0
    assert dead_band(0.1 + 1e-9, d) == pytest.approx(0.0, abs=1e-7)
    assert dead_band(1.0, d) == 1.0 and dead_band(-1.0, d) == -1.0
    assert dead_band(0.55, d) == pytest.approx(0.5)


@given(st.floats(-1, 1), st.floats(0, 0.5), st.floats(0, 1))
def test_shape_is_odd_monotone_bounded(x, d, e):
    y = shape_axis(x, d=d, e=e)
    assert -1.0 <= y <= 1.0
    assert shape_axis(-x, d=d, e=e) == pytest.approx(-y, abs=1e-12)
    assert shape_axis(min(1.0, x + 1e-3), d=d, e=e) >= y - 1e-12
    assert shape_axis(x, invert=True, d=d, e=e) == pytest.approx(-y, abs=1e-12)


def test_expo_fixes_ends_and_softens_centre():
    assert expo(1.0, 0.3) == 1.0 and expo(-1.0, 0.3) == -1.0 and expo(0.0, 0.3) == 0.0
    assert expo(0.5, 0.3) == pytest.approx(0.7 * 0.5 + 0.3 * 0.125)
    assert expo(0.2, 1.0) < 0.2 * 0.1


@given(st.floats(-10, 10), st.floats(-10, 10), st.floats(1e-4, 0.1), st.floats(0.1, 100))
def test_rate_limit_bounds_acceleration(v, target, dt, a_max):
    v2, a = rate_limit(v, target, dt, a_max)
    assert abs(a) <= a_max + 1e-12
    assert abs(v2 - target) <= abs(v - target) + 1e-12


# -- the stateful shaper ---------------------------------------------------------------------


def test_full_stroke_reaches_v_max_at_a_max_and_integrates_position():
    s = Shaper(params())
    out = run(s, [st_(0.0, k * DT) if k < 5 else st_(1.0, k * DT) for k in range(1000)])
    vs = [o[2] for o in out]
    accs = [o[3] for o in out]
    assert max(vs) == pytest.approx(V_MAX)
    assert max(abs(a) for a in accs) <= A_MAX + 1e-9
    # 0 → v_max at a_max takes v_max/a_max = 0.25 s = 250 cycles
    first = next(i for i, v in enumerate(vs) if v >= V_MAX - 1e-9)
    assert 249 <= first - 5 <= 251
    # x_d is the integral of the velocity (trapezoid rule is exact for constant acceleration)
    x = sum(0.5 * (a[2] + b[2]) * DT for a, b in zip(out, out[1:]))
    assert out[-1][1] == pytest.approx(x, rel=1e-9)
    # ẍ_d is the derivative of ẋ_d (analytic from the limiter, not of the stick)
    for a, b in zip(out, out[1:]):
        assert b[2] - a[2] == pytest.approx(b[3] * DT, abs=1e-12)


def test_dead_band_output_zero_and_expo_scaling():
    s = Shaper(params(dead_band=0.1, expo=0.5, a_max=1e6))
    out = run(s, [st_(0.09, k * DT) for k in range(50)])
    assert all(o[2] == 0.0 for o in out) and out[-1][1] == 0.0
    for k in range(50, 60):
        s.step(st_(0.55, k * DT), k * DT)
    y = 0.5 * 0.5 + 0.5 * 0.125
    assert s.v == pytest.approx(V_MAX * y)


def _assert_ramps_to_zero(shaper, states, t0, reason):
    """From full speed, the deadman makes ẋ_d fall by a_max·dt per cycle to 0, no jump."""
    v_prev = shaper.v
    assert v_prev == pytest.approx(V_MAX)
    t = t0
    for k in range(1, 400):
        t = t0 + k * DT
        _x, v, a = shaper.step(states(t), t)
        assert abs(a) <= A_MAX + 1e-9
        assert v <= v_prev + 1e-12
        assert v_prev - v <= A_MAX * DT + 1e-9
        v_prev = v
    assert v_prev == 0.0
    assert shaper.reason == reason


def test_deadman_stale_input():
    s = Shaper(params())
    t0 = engaged(s)
    frozen = st_(1.0, t0)  # the source stops confirming
    # still fresh for deadman_s: keeps full speed
    for k in range(1, 200):
        s.step(frozen, t0 + k * DT)
    assert s.v == pytest.approx(V_MAX) and s.reason is None
    _assert_ramps_to_zero(s, lambda t: frozen, t0 + 199 * DT, STALE)
    assert s.trips[STALE] == 1


@pytest.mark.parametrize("status,reason", [("not_available", NOT_AVAILABLE), ("error", AXIS_ERROR)])
def test_deadman_status_codes(status, reason):
    s = Shaper(params())
    t0 = engaged(s)
    _assert_ramps_to_zero(s, lambda t: st_(1.0, t, status=(status,)), t0, reason)


def test_deadman_enable_button_released_and_rearm_at_neutral():
    s = Shaper(params(enable_button=0))
    t0 = engaged(s, buttons=(True,))
    _assert_ramps_to_zero(s, lambda t: st_(1.0, t, buttons=(False,)), t0, ENABLE_RELEASED)
    # pressing enable again while deflected must not move: waits for neutral
    t = t0 + 0.5
    for k in range(100):
        s.step(st_(1.0, t + k * DT, buttons=(True,)), t + k * DT)
    assert s.v == 0.0 and s.reason == REARM
    t += 0.1
    s.step(st_(0.0, t), t)
    assert s.reason is None and s.armed
    s.step(st_(1.0, t + DT), t + DT)
    assert s.v == pytest.approx(A_MAX * DT)


def test_missing_enable_button_counts_as_released():
    s = Shaper(params(enable_button=3))
    for k in range(100):
        s.step(st_(1.0 if k > 5 else 0.0, k * DT, buttons=(True,)), k * DT)
    assert s.v == 0.0 and s.reason == ENABLE_RELEASED


def test_no_input_and_startup_deflected_do_not_move():
    s = Shaper(params())
    out = run(s, [None] * 100)
    assert all(o[1:] == (0.0, 0.0, 0.0) for o in out) and s.reason == NO_INPUT
    s = Shaper(params())
    out = run(s, [st_(0.8, k * DT) for k in range(100)])  # stick already deflected at start
    assert all(o[2] == 0.0 for o in out) and s.reason == REARM


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1.5, -7.0])
def test_garbage_values_never_move_the_wheel(bad):
    s = Shaper(params())
    t0 = engaged(s, x=0.5)
    v0 = s.v
    x, v, a = s.step(st_(bad, t0 + DT), t0 + DT)
    assert s.reason == INVALID
    assert all(math.isfinite(q) for q in (x, v, a))
    assert v0 - A_MAX * DT - 1e-12 <= v <= v0


def test_time_not_advancing_repeats_sample():
    s = Shaper(params())
    engaged(s)
    a = s.sample()
    t = s.t
    assert s.step(st_(-1.0, t), t) == a
    assert s.step(st_(-1.0, t - 1.0), t - 1.0) == a
    assert s.step(st_(-1.0, t), math.nan) == a


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.one_of(
            st.none(),
            st.tuples(
                st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1, 1)),
                st.sampled_from(["ok", "error", "not_available", "bogus"]),
                st.booleans(),
                st.floats(-0.5, 0.05),
            ),
        ),
        min_size=1,
        max_size=300,
    )
)
def test_fuzz_any_input_respects_bounds(seq):
    """Whatever arrives, |ẋ_d| ≤ v_max and |ẍ_d| ≤ a_max, everything finite."""
    s = Shaper(params(enable_button=0))
    for k, item in enumerate(seq):
        t = k * DT
        state = None if item is None else JoystickState((item[0],), (item[2],), t + item[3], (item[1],))
        x, v, a = s.step(state, t)
        assert math.isfinite(x) and abs(v) <= V_MAX + 1e-9 and abs(a) <= A_MAX + 1e-9
