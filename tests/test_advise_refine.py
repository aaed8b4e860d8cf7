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
    assert len(r["chosen"]["rms"]) == 1 + len(rf.probes())  # its own run and every probe
    assert r["open_loop"]["scales"] == adv.advise(load_profile("pda_cylinder_valve_spool")).scales
    text = out.read_text(encoding="utf-8")
    assert "closed-loop check" in text and "open-loop advice:" in text and "chosen:" in text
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
