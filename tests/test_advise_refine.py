"""`grc-hil advise`'s closed-loop check: the advised scales run in closed loop on the device,
with margin probes, and are refined or refused by what the runs show."""

import json

import numpy as np
import pytest

from grc_hil.analysis import advise as adv
from grc_hil.analysis import refine as rf
from grc_hil.analysis import robustness as rb
from grc_hil.cli import main
from grc_hil.config.profile import load_profile
from grc_hil.emulation.probe import EmulatedDevice


class _Recording:
    """An emulated device that also records the command written at each cycle."""

    def __init__(self, profile):
        self.inner = EmulatedDevice(profile)
        self.written: list[dict] = []

    def trial(self, command_of_cycle, cycles, stop=None):
        def cmd(k):
            c = command_of_cycle(k)
            self.written.append(dict(c))
            return c

        return self.inner.trial(cmd, cycles, stop)


def test_the_probes_scale_the_command_about_its_neutral_and_delay_it_one_sample():
    p = load_profile("hda_cylinder")
    spec = p.control
    ref, _ = rf.test_trajectory(p)
    dev = _Recording(p)
    loop = rf._Loop(p, ref, gain=2.0, extra_delay=1)
    dev.trial(loop.command, 400, loop.stop)
    name = spec.commands[0]
    (lo, hi), n = spec.command_limits[0], spec.command_neutral[0]
    assert dev.written[0] == spec.safe_command  # nothing computed a sample before the first
    clipped = 0
    for k in range(1, len(dev.written)):
        u = loop.rows[k - 1][1][0]  # GRC's command of the cycle before
        want = min(max(n + 2.0 * (u - n), lo), hi)
        assert dev.written[k][name] == pytest.approx(want, abs=1e-12)
        clipped += want in (lo, hi)
    assert any(abs(r[1][0] - n) > 1e-6 for r in loop.rows)  # the loop did command something
    m = loop.metrics()
    assert m["finite"] and set(m["real_saturated"]) == {name} and set(m["virtual_saturated"]) == {"u0", "u1"}


def test_the_test_trajectory_covers_the_references_stroke_and_speed_but_is_not_it():
    for name in ("pda_cylinder_valve", "hda_cylinder"):
        p = load_profile(name)
        ref, text = rf.test_trajectory(p)
        ts = np.linspace(0.0, ref.duration + 1.0, 4000)
        got = np.array([ref.sample(float(t)) for t in ts])
        want = np.array([p.reference.sample(float(t)) for t in ts])
        assert got[:, 0].min() == pytest.approx(want[:, 0].min(), abs=1e-9)
        assert got[:, 0].max() == pytest.approx(want[:, 0].max(), rel=1e-9)  # the far stroke end
        assert np.abs(got[:, 1]).max() == pytest.approx(np.abs(want[:, 1]).max(), rel=0.01)
        assert np.abs(got[:, 0] - want[: len(got), 0]).max() > 0.1 * want[:, 0].max()  # another path
        assert "far end" in text
    w = load_profile("hda_wheel_motor")  # a speed reference: a speed program in its range
    ref, text = rf.test_trajectory(w)
    v = np.array([ref.sample(float(t))[1] for t in np.linspace(0.0, ref.duration, 2000)])
    vpk = np.abs([w.reference.sample(float(t))[1] for t in np.linspace(0.0, 40.0, 4000)]).max()
    assert v.max() == pytest.approx(vpk, rel=1e-6) and v.min() < 0 and "speed program" in text


@pytest.mark.slow
def test_the_check_repairs_an_open_loop_advice_that_limit_cycles_the_valve(tmp_path, capsys):
    """The cascade PDA: the step tests' x3 (their 5-sample delay model is optimistic for the
    spool loop's lag) limit-cycles the valve in closed loop; the check sees it, steps the
    units until every probe passes, and the written profile does not limit-cycle on the
    profile's own reference either (which the check never ran)."""
    out = tmp_path / "refined.yaml"
    assert main(["advise", "pda_cylinder_valve_spool", "--out", str(out), "--json"]) == 0
    j = json.loads(capsys.readouterr().out)
    assert set(j) >= {"scales", "layer_gains", "bandwidths", "margins", "rate_ok", "refinement"}
    r = j["refinement"]
    ol = r["open_loop"]
    assert not ol["ok"] and any("valve limit-cycles" in x for x in ol["reasons"])
    assert r["chosen"]["ok"] and r["changed"] and j["scales"] == r["chosen"]["scales"]
    assert j["scales"]["x1"] == j["scales"]["x2"]
    assert r["runs"] <= r["max_runs"] == rf.MAX_RUNS
    # its own runs (the test trajectory's and the reference's) and every probe
    assert set(r["chosen"]["rms"]) == {
        "nominal",
        "reference",
        *r["probes"],
        "virtual limits ×0.5 on the reference",
    }
    assert len(r["probes"]) == len(rf.probes(r["latency_samples"], (2,))) + 1  # x3 read ×0.5 among them
    assert r["probes"][-1] == "every layer's gain ×2 on the reference" and r["reference_runs"] >= 2
    assert r["open_loop"]["scales"] == adv.advise(load_profile("pda_cylinder_valve_spool")).scales
    text = out.read_text(encoding="utf-8")
    assert "closed-loop check" in text and "open-loop advice:" in text and "chosen:" in text
    assert f"and {r['reference_runs']} on the profile's own reference" in text
    q = load_profile(str(out))
    assert {f"x{i + 1}": s.scale for i, s in enumerate(q.control.states)} == j["scales"]
    m = rb.run_metrics(q, "grc", {})
    assert m["finite"] and m["real_switches"]["valve"] <= rb.SWITCHES
    assert max(m["real_saturated"].values()) <= rb.SAT_LIMIT
    # the step tests' own advice on that reference: the valve limit-cycles
    raw = tmp_path / "open_loop.yaml"
    assert main(["advise", "pda_cylinder_valve_spool", "--no-refine", "--out", str(raw)]) == 0
    assert rb.run_metrics(load_profile(str(raw)), "grc", {})["real_switches"]["valve"] > rb.SWITCHES


def test_no_passing_candidate_refuses_the_advice_with_the_reason(capsys):
    """One run of budget: the open-loop advice limit-cycles, nothing else is tried, so no
    candidate passes and advise refuses, with the run's reasons, on one line."""
    assert main(["advise", "pda_cylinder_valve_spool", "--refine-runs", "1", "--json"]) == 2
    cap = capsys.readouterr()
    j = json.loads(cap.out)
    assert j["rate_ok"] is False and j["refinement"]["runs"] == 1
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and "advise refused: no candidate passes the closed-loop probes" in err[0]
    assert "limit-cycles" in err[0]


@pytest.mark.parametrize("bad", ["0", "-3"])
def test_a_bad_run_budget_is_one_line_and_exit_2(capsys, bad):
    assert main(["advise", "hda_cylinder", "--refine-runs", bad]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--refine-runs must be ≥ 1" in err[0] and bad in err[0]


@pytest.mark.slow
def test_an_open_loop_advice_that_passes_and_is_not_beaten_is_kept():
    """Experiment 2's wheel: the step tests give back its own scales; the closed-loop check
    passes them, and the finer position unit that would track better makes the valve
    limit-cycle under sensor noise ×3 (the probe the harness's noise variation matches),
    so the advice stays the profile's own."""
    p = load_profile("hda_wheel_motor")
    a = adv.advise(p, EmulatedDevice(p, seed=0), refine=True)
    r = a.refinement
    assert r["open_loop"]["ok"] and not r["changed"]
    assert a.scales == {f"x{j + 1}": s.scale for j, s in enumerate(p.control.states)}
    finer = [t for t in r["trials"] if t["scales"]["x1"] > a.scales["x1"] and t["runs"] > 1]
    assert finer and all(not t["ok"] for t in finer)
    assert any("sensor noise ×3" in x and "limit-cycles" in x for t in finer for x in t["reasons"])


def test_the_cascade_drives_advice_is_its_own_units_the_finer_one_failing_the_noise_probe():
    """Experiment 1 in cascade form: the step tests give its 0.1 mm units back, and the
    0.05 mm units that track twice as well on the nominal motor limit-cycle the set-point
    under the noise probe, as they do under the harness's noise ×3 with 16-bit readings."""
    p = load_profile("pmsm_linear_eda_cst")
    a = adv.advise(p, EmulatedDevice(p, seed=0), refine=True)
    assert (
        a.scales
        == {"x1": 10000.0, "x2": 10000.0}
        == {f"x{j + 1}": s.scale for j, s in enumerate(p.control.states)}
    )
    finer = [t for t in a.refinement["trials"] if t["scales"]["x1"] == 20000.0]
    assert finer and not finer[0]["ok"]
    assert finer[0]["rms"]["nominal"] < 0.6 * a.refinement["trials"][0]["rms"]["nominal"]
    assert any(x.startswith("sensor noise ×3, 16-bit") and "limit-cycles" in x for x in finer[0]["reasons"])


def test_a_candidate_with_its_layers_out_of_order_is_not_run_where_the_fits_are_reliable():
    """hda_cylinder's pressure layer halved under a doubled velocity layer: by the step
    tests' gains the velocity layer would then run faster than the pressure layer serving
    it, which GRC (no derivative of the virtual controls) cannot follow; such a candidate
    is refused without a run. The PDA's fits do not explain its layers (R² < 0.8), so
    there the runs decide."""
    p = load_profile("hda_cylinder")
    dev = EmulatedDevice(p)
    layers = adv.identify(p, adv.measure(p, dev))
    a0 = adv.choose(p, layers)
    s = rf._Search(p, dev, a0, layers, 10)
    assert s.out_of_order(a0) == ""
    bad = adv.with_scales(p, a0, layers, {"x1": 40.0, "x2": 40.0, "x3": 6e-7})
    assert bad.bandwidths[2] < bad.bandwidths[1]
    why = s.out_of_order(bad)
    assert why.startswith("not run: x3's layer") and "x2 layer it serves" in why
    t = s.evaluate({"x1": 40.0, "x2": 40.0, "x3": 6e-7})
    assert t is not None and not t.ok and t.runs == 0 and s.runs == 0 and t.reasons == [why]
    q = load_profile("pda_cylinder")
    qdev = EmulatedDevice(q)
    ql = adv.identify(q, adv.measure(q, qdev))
    qa = adv.with_scales(
        q, adv.choose(q, ql), ql, {f"x{j + 1}": st.scale for j, st in enumerate(q.control.states)}
    )
    assert qa.bandwidths[2] < qa.bandwidths[1]  # out of order by the (unreliable) fits …
    assert rf._Search(q, qdev, qa, ql, 10).out_of_order(qa) == ""  # … which are not trusted


def test_the_probes_that_decide_come_first_and_the_delay_decides_only_with_a_latency_of_its_own():
    """One more sample of delay is stricter than the harness's verdict (which varies no
    delay) on a device without latency of its own: there it is a margin probe; where the
    step tests saw a valve's lag (≥ LATENCY_SAMPLES), ±30 % of it is a sample or more, and
    it decides."""
    plain = rf.probes(0, (2,))
    assert [p.name for p in plain if not p.margin] == [
        "gain ×2",
        "x3 read ×0.5",
        "sensor noise ×3, 16-bit",
        "gain ×0.5",
    ]
    assert [p.name for p in plain if p.margin] == ["+1 sample delay", "gain ×0.5 and +1 sample delay"]
    assert plain.index(next(p for p in plain if p.margin)) == 4  # after every probe that decides
    lagged = rf.probes(rf.LATENCY_SAMPLES, (2,))
    assert not any(p.margin for p in lagged) and len(lagged) == len(plain)
    assert not any(p.margin for p in rf.probes(rf.LATENCY_SAMPLES + 10))
    assert [p.margin for p in rf.probes(rf.LATENCY_SAMPLES - 1) if p.delay] == [True, True]
    # what the step tests see: the spool-loop valve's lag, and none on the electric drive
    for name, lag in (("pda_cylinder_valve_spool", True), ("pmsm_linear_eda", False)):
        p = load_profile(name)
        dev = EmulatedDevice(p, seed=0)
        layers = adv.identify(p, adv.measure(p, dev))
        s = rf._Search(p, dev, adv.choose(p, layers), layers, 10)
        assert (s.latency >= rf.LATENCY_SAMPLES) is lag
        assert any(pr.delay and not pr.margin for pr in s.probes) is lag
        assert [pr.sensor for pr in s.probes if pr.sensor and not pr.on_reference] == [
            ((2, rf.SENSOR_PROBE),)
        ]  # x3 chained; i_d is not
        assert any(pr.on_reference for pr in s.probes) is lag  # every gain ×2 decides with the delay


def test_every_layers_gain_doubled_reads_each_chained_state_at_half_the_one_it_serves():
    """The sensor factors and the command gain that double every layer's gain as the
    controller sees it: x3 read ×½ doubles x2's layer (per measured x3) and halves its own,
    which the command ×4 doubles back; a fourth chained state at ¼ with the command ×8; a
    drive's i_d (a real-input state off the chain) read × 2 / the command gain."""
    cases = {
        "hda_wheel_motor_spool": (((2, 0.5),), 4.0),
        "hda_wheel_motor": (((2, 0.5), (3, 0.25)), 8.0),
        "pda_cylinder_valve": (((2, 0.5), (3, 0.25)), 8.0),
        "pmsm_rotary_eda": (((2, 0.5), (3, 0.5)), 4.0),
        "pmsm_linear_eda_cst": ((), 2.0),  # the drive closes the current loop: the command alone
    }
    for name, want in cases.items():
        assert rf.every_gain_doubled(load_profile(name).control) == want, name
    pr = rf.doubled_probe(load_profile("hda_cylinder").control)
    assert pr.on_reference and not pr.margin and (pr.sensor, pr.gain) == (((2, 0.5),), 4.0)
    # it decides where the delay probes do (a valve's latency), and is not run elsewhere
    assert rf.probes(rf.LATENCY_SAMPLES, (2,), pr)[-1] is pr
    assert pr not in rf.probes(rf.LATENCY_SAMPLES - 1, (2,), pr)


def test_the_probe_on_the_reference_runs_the_profiles_own_program_and_judges_against_its_run():
    """The wheel motor in cascade form: x1, x2 in 1.25 cm pass every probe on the test
    trajectory (a speed program built from the reference's range) but, with every layer's
    gain doubled on the profile's own program, track 3.4× worse than their own run there
    (the harness's 2× displacement and adversarial plant fail these units); the profile's
    2.5 cm pass. The runs on the reference are the program's first robustness.DURATION_CAP
    s, the harness's length, in the candidate's units."""
    p = load_profile("hda_wheel_motor_spool")
    dev = _Recording(p)
    layers = adv.identify(p, adv.measure(p, dev.inner))
    s = rf._Search(p, dev, adv.choose(p, layers), layers, 100)
    assert s.latency >= rf.LATENCY_SAMPLES and s.probes[-1].on_reference
    own = {f"x{j + 1}": st.scale for j, st in enumerate(p.control.states)}
    base = len(dev.written)
    t = s.evaluate(own)
    assert t is not None and t.ok and s.reference_runs == 3  # its own run, every gain ×2, the headroom run
    assert set(t.rms) == {
        "nominal",
        "reference",
        *(pr.name for pr in s.probes),
        "virtual limits ×0.5 on the reference",
    }
    assert t.rms["reference"] != t.rms["nominal"]
    cycles = round(rb.duration_of(p) * p.control.rate_hz)
    assert len(dev.written) - base == s.runs * round((s.ref.duration + rf.DWELL_S) * 1000) + 3 * cycles
    finer = s.evaluate({**own, "x1": 2 * own["x1"], "x2": 2 * own["x2"]})
    assert finer is not None and not finer.ok and s.reference_runs == 5
    assert finer.reasons[0].startswith("every layer's gain ×2 on the reference: RMS")
    assert all(finer.rms[pr.name] < 3 * finer.rms["nominal"] for pr in s.probes if not pr.on_reference)
    assert finer.rms["nominal"] < 0.6 * t.rms["nominal"]  # it tracks better on the test trajectory


def test_the_headroom_run_halves_the_virtual_limits_on_the_reference_and_not_the_commands(monkeypatch):
    p = load_profile("hda_cylinder")
    dev = EmulatedDevice(p, seed=0)
    layers = adv.identify(p, adv.measure(p, dev))
    s = rf._Search(p, dev, adv.choose(p, layers), layers, 10)
    seen = []
    real = rf.closed_loop

    def spy(device, profile, reference, **kw):
        seen.append((profile.control, reference))
        return real(device, profile, reference, **kw)

    monkeypatch.setattr(rf, "closed_loop", spy)
    rms: dict = {}
    score = s.headroom(p, s.program, None, rms, abs(p.control.states[0].scale))
    assert [r for _, r in seen] == [s.program, s.program]  # its own run there, then the halved one
    own, halved = seen[0][0], seen[1][0]
    for v, (a, b) in enumerate(zip(own.controls, halved.controls)):
        f = 1.0 if v in own.real_inputs else rf.HEADROOM
        assert (b.u_min, b.u_max) == (a.u_min * f, a.u_max * f)
    assert halved.command_limits == own.command_limits
    assert set(rms) == {"reference", "virtual limits ×0.5 on the reference"} and s.reference_runs == 2
    assert 0 < score < 1  # the profile's own units hold it (hda_cylinder: 0.39)


def test_a_candidate_that_degrades_more_with_less_headroom_does_not_replace_one_that_holds_it():
    cur = _trial({"x1": 1.0}, 1.0, 1.0, headroom=0.4)
    finer = _trial({"x1": 2.0}, 0.5, 0.5, headroom=0.6)  # 2× better, 1.5× the degradation
    assert not rf._better(finer, cur)
    assert rf._better(_trial({"x1": 2.0}, 0.5, 0.5, headroom=0.5), cur)  # within IMPROVE×
    # a current candidate that does not hold the halved limits itself: they rank nothing
    assert rf._better(finer, _trial({"x1": 1.0}, 1.0, 1.0, headroom=1.5))


def test_the_hydraulic_cylinders_advice_keeps_its_units_the_finer_one_losing_headroom():
    """hda_cylinder: x1, x2 in 2.5 cm track 2× better than the profile's 5 cm on every run
    of the test trajectory, but with the pressure demand's limit halved on the profile's
    own reference they degrade 1.5× as much (relative to their own run) as the 5 cm do, as
    the harness's adversarial plant (load × 1.5, area × 0.7) fails them; the advice keeps
    the profile's own scales."""
    p = load_profile("hda_cylinder")
    a = adv.advise(p, EmulatedDevice(p, seed=0), refine=True)
    own = {f"x{j + 1}": st.scale for j, st in enumerate(p.control.states)}
    assert a.rate_ok and a.scales == own
    chosen = a.refinement["chosen"]
    finer = [t for t in a.refinement["trials"] if t["scales"] == {**own, "x1": 40.0, "x2": 40.0}]
    assert finer and finer[0]["ok"] and finer[0]["worst_rms"] * rf.IMPROVE <= chosen["worst_rms"]
    assert finer[0]["headroom"] > rf.IMPROVE * chosen["headroom"] and chosen["headroom"] <= 1.0


def test_the_sensor_probe_reads_the_state_times_its_factor():
    p = load_profile("hda_cylinder")
    ref, _ = rf.test_trajectory(p)
    seen: dict[str, list] = {"plain": [], "read": []}
    for key, sensor in (("plain", None), ("read", {2: 0.5})):
        loop = rf._Loop(p, ref, sensor=sensor)
        update = loop.ctl.update

        def spy(x, r, update=update, key=key):
            seen[key].append(list(x))
            return update(x, r)

        loop.ctl.update = spy
        EmulatedDevice(p, seed=0).trial(loop.command, 50, loop.stop)
    a, b = np.array(seen["plain"]), np.array(seen["read"])
    assert np.abs(a[:, 2]).max() > 0
    assert b[0, 2] == pytest.approx(0.5 * a[0, 2], rel=1e-12)  # the same device state at k = 0
    assert b[0, :2] == pytest.approx(a[0, :2], rel=1e-12)  # the other states as measured


def test_the_noise_probe_reads_each_state_on_a_16_bit_grid_over_twice_its_peak():
    p = load_profile("pmsm_linear_eda_cst")
    ref, _ = rf.test_trajectory(p)
    nominal = rf.closed_loop(EmulatedDevice(p, seed=0), p, ref)
    q = [4.0 * pk / 2.0**rf.QUANT_BITS for pk in nominal["x_peak"]]
    assert all(v > 0 for v in q)
    seen: list = []
    loop = rf._Loop(p, ref, quantum=q)
    update = loop.ctl.update

    def spy(x, r):
        seen.append(list(x))
        return update(x, r)

    loop.ctl.update = spy
    EmulatedDevice(p, seed=0).trial(loop.command, 2000, loop.stop)
    x = np.array(seen)
    assert np.abs(x[:, 1]).max() > 100 * q[1]  # moving: many levels crossed
    for j in range(2):
        levels = x[:, j] / q[j]
        assert np.allclose(levels, np.round(levels), atol=1e-6)
    probe = next(pr for pr in rf.probes() if pr.noise != 1.0)
    assert probe.bits == rf.QUANT_BITS == 16 and "16-bit" in probe.name


def test_the_rest_noise_estimate_is_the_sensor_noise_and_ignores_a_drift():
    """Second differences of the rest segments: a quadratic drift (a load pulling the axis)
    changes nothing, and on white noise the estimate is its σ; the quadratic fit's residual
    (`Layer.noise`) reads well under it on ten samples."""
    rng = np.random.default_rng(7)
    sigma = 2e-4
    segs = [sigma * rng.standard_normal(10) for _ in range(400)]
    t = np.arange(10.0)
    drifted = [s + 3e-3 * t * t - 0.02 * t + 1.0 for s in segs]
    est = adv.rest_noise(segs)
    assert est == pytest.approx(sigma, rel=0.05)
    assert adv.rest_noise(drifted) == pytest.approx(est, rel=1e-6)
    fitted = np.concatenate([s - np.polyval(np.polyfit(t, s, 2), t) for s in segs])
    assert np.sqrt(np.mean(fitted**2)) < 0.9 * sigma
    assert adv.rest_noise([np.array([1.0, np.nan]), np.array([])]) == 0.0
    # what the step tests give the probe: the cascade drive's velocity at rest, falling
    # under its load, with the emulator's 1e-4 m/s noise
    p = load_profile("pmsm_linear_eda_cst")
    layers = adv.identify(p, adv.measure(p, EmulatedDevice(p, seed=0)))
    assert 0.6e-4 < layers[1].white_noise < 1.4e-4


def test_a_scale_steps_along_the_1_2_5_multiples_of_the_profiles_own_and_can_come_back_to_it():
    p = load_profile("pmsm_rotary_eda")  # x4 0.03 in the profile
    sc = {"x1": 2.0, "x2": 2.0, "x3": 0.05, "x4": 0.032}
    assert rf._step(p, sc, (3,), up=False)["x4"] == pytest.approx(0.03)  # back to its own
    assert rf._step(p, sc, (3,), up=True)["x4"] == pytest.approx(0.06)
    assert rf._step(p, {**sc, "x4": 0.03}, (3,), up=False)["x4"] == pytest.approx(0.015)
    q = load_profile("pda_cylinder_valve_spool")  # x3 0.02; the step tests give 0.21
    s = {"x1": 5.0, "x2": 5.0, "x3": 0.21}
    assert rf._step(q, s, (2,), up=False)["x3"] == pytest.approx(0.1)  # not a 5 % step to 0.2
    assert rf._step(q, s, (2,), up=True)["x3"] == pytest.approx(0.4)


def _trial(scales, score, nominal, **kw):
    t = rf.Trial(scales, True, score, nominal, 6, 6, 0.5, [], {})
    for k, v in kw.items():
        setattr(t, k, v)
    return t


def test_between_candidates_that_track_alike_the_margins_then_the_softer_then_the_profiles_own_win():
    a = _trial({"x1": 1.0}, 1.0, 1.0, noise_gain=1.0, margins_run=True, margin_failures=[], own=0)
    b = _trial(
        {"x1": 2.0},
        1.02,
        1.01,
        noise_gain=0.5,
        margins_run=True,
        margin_failures=["+1 sample delay: x"],
        own=4,
    )
    assert rf._better(a, b) and not rf._better(b, a)  # holds the delay margin
    c = _trial({"x1": 3.0}, 1.02, 1.01, noise_gain=0.5, margins_run=True, margin_failures=[], own=0)
    assert rf._better(c, a)  # softer
    d = _trial({"x1": 4.0}, 1.01, 1.0, noise_gain=0.502, margins_run=True, margin_failures=[], own=3)
    assert rf._better(d, c) and not rf._better(c, d)  # as soft: the profile's own units
    far = _trial(
        {"x1": 5.0}, 0.7, 0.7, noise_gain=9.0, margins_run=True, margin_failures=["+1 sample delay: x"]
    )
    assert rf._better(far, a)  # 1.25× better: a margin probe does not stand in its way


def test_the_order_check_leaves_a_layer_carried_by_an_integral_layer_to_the_runs():
    """pmsm_rotary_eda's velocity layer runs above its q layer by the step tests' gains,
    which its q integral layer carries (the profile passes the harness); the check, which
    does not model integral layers, does not refuse it without a run."""
    p = load_profile("pmsm_rotary_eda")
    dev = EmulatedDevice(p, seed=0)
    layers = adv.identify(p, adv.measure(p, dev))
    a0 = adv.choose(p, layers)
    own = {f"x{j + 1}": st.scale for j, st in enumerate(p.control.states)}
    a = adv.with_scales(p, a0, layers, own)
    assert a.bandwidths[2] < a.bandwidths[1]  # out of order by the step tests' gains …
    assert p.control.states[2].integral is not None
    assert rf._Search(p, dev, a0, layers, 10).out_of_order(a) == ""  # … left to the runs


@pytest.mark.slow
def test_scales_that_fail_only_the_delay_margin_are_advised_with_a_warning_not_refused(tmp_path, capsys):
    """Experiment 1 at 1 kHz: its current layers run at their sampling limit, so one more
    sample of delay breaks every candidate, the profile's own scales too, which pass the
    whole robustness harness (it varies no delay). The advice gives them back, passing
    every probe that decides, with the failed margin as a warning in the JSON and in the
    written profile's comment block."""
    out = tmp_path / "advised.yaml"
    assert main(["advise", "pmsm_linear_eda", "--out", str(out), "--json"]) == 0
    j = json.loads(capsys.readouterr().out)
    p = load_profile("pmsm_linear_eda")
    assert j["rate_ok"] is True
    assert j["scales"] == {f"x{i + 1}": s.scale for i, s in enumerate(p.control.states)}
    r = j["refinement"]
    assert r["chosen"]["ok"] and r["margin_probes"] == ["+1 sample delay", "gain ×0.5 and +1 sample delay"]
    assert r["chosen"]["margins_run"] and any(
        x.startswith("+1 sample delay: ") for x in r["chosen"]["margin_failures"]
    )
    assert set(r["chosen"]["rms"]) - {"reference", "virtual limits ×0.5 on the reference"} == {
        "nominal",
        *r["probes"],
    }  # every probe ran, the margins too
    warn = [w for w in j["warnings"] if w.startswith("closed-loop margin:")]
    assert len(warn) == 1 and "+1 sample delay" in warn[0]
    text = out.read_text(encoding="utf-8")
    assert "# warning: closed-loop margin:" in text and "margin probes (reported" in text
    assert "rate_ok: True" in text


@pytest.mark.slow
def test_the_rotary_drives_advice_gives_back_its_scales_and_the_sensor_probe_refuses_a_coarser_q_unit():
    """pmsm_rotary_eda at 1 kHz: the advice comes back to the profile's scales (before, the
    delay probe steered it to units 5× less accurate); halving its i_q unit tracks 2× better
    on the test trajectory but makes its velocity layer's i_q demand limit-cycle with x3 read
    ×0.5, as the harness's adversarial plant does (virtual u1 at a limit 66 % of cycles)."""
    p = load_profile("pmsm_rotary_eda")
    a = adv.advise(p, EmulatedDevice(p, seed=0), refine=True)
    own = {f"x{j + 1}": st.scale for j, st in enumerate(p.control.states)}
    assert a.rate_ok and a.scales == own
    coarse = [t for t in a.refinement["trials"] if t["scales"] == {**own, "x3": 0.025}]
    assert coarse and not coarse[0]["ok"]
    assert coarse[0]["rms"]["nominal"] < 0.6 * a.refinement["chosen"]["nominal_rms"]
    assert any(x.startswith("x3 read ×0.5: virtual u1") for x in coarse[0]["reasons"])


def _pda_of_twice_the_bore(tmp_path):
    """`pda_cylinder` as a larger actuator: bore and payload ×2 (the plant section only;
    the controller's scales, limits and reference are the shipped profile's)."""
    import yaml

    from grc_hil.config.profile import PROFILE_DIR
    from grc_hil.emulation.plants import load_preset

    raw = yaml.safe_load(open(f"{PROFILE_DIR}/pda_cylinder.yaml", encoding="utf-8"))
    params = dict(load_preset(raw["plant"]["preset"])["params"])
    params.update(raw["plant"].get("params") or {})
    params["bore"] *= 2.0
    params["m"] *= 2.0
    raw["plant"]["params"] = params
    raw["name"] = "pda_cylinder_bore2"
    path = tmp_path / "pda_cylinder_bore2.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False, allow_unicode=True), encoding="utf-8")
    return path


@pytest.mark.slow
def test_advise_on_a_pneumatic_cylinder_of_twice_the_bore_gives_scales_that_track(tmp_path, capsys):
    """The step tests' units limit-cycle the valve; the search, inner layer first and walking
    on through failing candidates, reaches units that pass the harness and track within
    2.5× of the shipped units on this cylinder (measured 3.4 against 1.7 mm; the shipped
    units fail the harness's bore ×2 here, and the search from the position layer first
    stopped at 4× coarser units, 8.4 mm)."""
    big = _pda_of_twice_the_bore(tmp_path)
    out = tmp_path / "advised.yaml"
    assert main(["advise", str(big), "--out", str(out), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)["refinement"]
    assert not r["open_loop"]["ok"] and r["chosen"]["ok"]
    own = load_profile(str(big))
    q = load_profile(str(out))
    s_own, s_q = own.control.states[0].scale, q.control.states[0].scale
    m_own, m_q = rb.run_metrics(own, "grc", {}), rb.run_metrics(q, "grc", {})
    assert rb.verdict(m_q, m_q)["ok"]
    assert m_q["rms_error"] / s_q <= 2.5 * m_own["rms_error"] / s_own
    res = rb.harness(q, "grc", n=8, search=False, jobs=1)
    assert res["ok"], rb.summary_row(res)["worst_reasons"]
