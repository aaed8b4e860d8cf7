"""Integration accuracy and the sensor/noise machinery of the plant emulators."""

from __future__ import annotations

import math
import statistics

import pytest

from grc_hil.emulation.plants import build_plant, load_preset

QUIET = {"supply": {}, "sensors": {}}


def quiet(name, **over):
    sec = load_preset(name)
    sec.update(QUIET)
    sec.update(over)
    return sec


def _drive(model: str, k: int) -> dict:
    s = math.sin(2 * math.pi * 2.0 * k * 1e-3)
    if model == "universal_motor":
        return {"voltage": 30.0 + 20.0 * s}
    if model == "pmsm":
        return {"u_d": 2.0 * s, "u_q": 10.0 + 10.0 * s}
    if model.startswith("pneumatic"):
        return {"valve": 5.0 + 0.4 * s}
    return {"valve": 3.0 * s}


def _final(name: str, h: float, seconds: float = 0.1) -> dict:
    p = build_plant(quiet(name, step_s=h), "t")
    for k in range(int(round(seconds * 1000))):
        p.step(_drive(p.model, k), 1e-3)
    return p.truth()


# signals compared per preset, with a scale to make errors comparable
_CONV = {
    "universal_motor_eda": {"position": 1.0, "current": 1.0},
    "pmsm_rotary_eda": {"position": 1.0, "i_q": 1.0, "i_d": 1.0},
    "pmsm_linear_eda": {"position": 1e3, "i_q": 1.0},
    "hda_cylinder": {"position": 1e3, "p_a": 1e-6},
    "hda_wheel_motor": {"position": 1.0, "p_l": 1e-6},
    "pda_cylinder": {"position": 1e3, "p_a": 1e-5},
    "pda_cylinder_valve": {"position": 1e3, "p_a": 1e-5},
}


@pytest.mark.parametrize("name", sorted(_CONV))
def test_error_falls_with_the_step_at_least_first_order(name):
    ref = _final(name, 1e-6)
    errs = []
    for h in (2.5e-4, 1.25e-4, 6.25e-5):
        tr = _final(name, h)
        errs.append(sum(abs(tr[s] - ref[s]) * w for s, w in _CONV[name].items()))
    assert errs[0] > 0
    # observed order from the three steps: log2 of successive error ratios
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert min(orders) >= 0.8, (errs, orders)
    assert errs[-1] < errs[0] / 3


def test_pneumatic_linear_is_exact_for_any_step():
    a = _final("pda_linear", 1e-3)
    b = _final("pda_linear", 1e-5)
    for s in ("position", "velocity", "acceleration"):
        assert a[s] == pytest.approx(b[s], rel=1e-3, abs=1e-9)


def test_substeps_do_not_depend_on_how_time_is_cut():
    # ten 1 ms steps or one 10 ms step: same sub-step length, same result (constant input)
    p1 = build_plant(quiet("hda_cylinder", load=[]), "t")
    p2 = build_plant(quiet("hda_cylinder", load=[]), "t")
    for _ in range(10):
        p1.step({"valve": 2.0}, 1e-3)
    p2.step({"valve": 2.0}, 1e-2)
    assert p1.t == pytest.approx(p2.t)
    for k, v in p1.truth().items():
        assert p2.truth()[k] == pytest.approx(v, rel=1e-6, abs=1e-9)


def test_default_step_respects_the_fastest_mode():
    for name in _CONV:
        p = build_plant(quiet(name, step_s=None), "t")
        assert p.step_s * p.fastest_rate() <= 0.3 + 1e-12


# --- sensors -------------------------------------------------------------------------------


def test_noise_statistics():
    sec = quiet(
        "hda_cylinder", sensors={"position": {"noise_std": 1e-3}, "p_a": {"noise_std": 1e5, "bias": 2e5}}
    )
    p = build_plant(sec, "t", seed=11)
    pos, pa = [], []
    for _ in range(5000):
        m, tr = p.measure(), p.truth()
        pos.append(m["position"] - tr["position"])
        pa.append(m["p_a"] - tr["p_a"])
    assert statistics.pstdev(pos) == pytest.approx(1e-3, rel=0.05)
    assert abs(statistics.fmean(pos)) < 4 * 1e-3 / math.sqrt(5000)
    assert statistics.fmean(pa) == pytest.approx(2e5, rel=0.02)
    assert statistics.pstdev(pa) == pytest.approx(1e5, rel=0.05)
    # unconfigured signals are exact
    assert p.measure()["velocity"] == p.truth()["velocity"]


def test_quantisation():
    q = 1e-4
    sec = quiet("universal_motor_eda", sensors={"position": {"quantum": q}})
    p = build_plant(sec, "t")
    for _k in range(300):
        p.step({"voltage": 40.0}, 1e-3)
        m, tr = p.measure()["position"], p.truth()["position"]
        assert abs(m - tr) <= q / 2 + 1e-12
        assert abs(m / q - round(m / q)) < 1e-6
    assert p.truth()["position"] > 100 * q


def test_noise_then_quantisation_dithers_to_the_truth():
    sec = quiet(
        "hda_cylinder",
        sensors={"position": {"noise_std": 6e-6, "quantum": 1e-5}},
        initial={"position": 3.3e-6},
    )
    p = build_plant(sec, "t", seed=2)
    vals = [p.measure()["position"] for _ in range(20000)]
    assert set(round(v / 1e-5) for v in vals) <= {-3, -2, -1, 0, 1, 2, 3}
    assert statistics.fmean(vals) == pytest.approx(3.3e-6, abs=3e-7)


def _trace(seed, name="pmsm_linear_eda", n=300):
    p = build_plant({"preset": name}, "t", seed=seed)
    out = []
    for k in range(n):
        p.step(_drive(p.model, k), 1e-3)
        out.append(tuple(p.measure().values()))
    return out


def test_seed_determinism():
    assert _trace(7) == _trace(7)
    assert _trace(7) != _trace(8)
    assert _trace(3, "hda_cylinder") == _trace(3, "hda_cylinder")


def test_supply_noise_independent_of_sensor_configuration():
    a = build_plant(quiet("hda_cylinder", supply={"noise_frac": 0.01}), "t", seed=5)
    b = build_plant(
        quiet("hda_cylinder", supply={"noise_frac": 0.01}, sensors={"position": {"noise_std": 1e-3}}),
        "t",
        seed=5,
    )
    for _ in range(50):
        a.step({"valve": 1.0}, 1e-3)
        a.measure()
        b.step({"valve": 1.0}, 1e-3)
        b.measure()
    assert a.truth()["p_s"] == b.truth()["p_s"] != 20e6
    assert a.truth()["position"] == b.truth()["position"]


# --- loads and commands ----------------------------------------------------------------------


def test_load_terms_sum():
    from grc_hil.emulation.plants.loads import Load

    L = Load(
        [
            {"kind": "constant", "value": 10.0},
            {"kind": "step", "t": 1.0, "value": 5.0},
            {"kind": "sine", "amplitude": 2.0, "freq_hz": 1.0, "phase": 0.0},
            {"kind": "ramp", "t0": 2.0, "t1": 4.0, "value": 8.0},
        ],
        scale=2.0,
    )
    assert L.value(0.0) == pytest.approx(20.0)
    assert L.value(0.25) == pytest.approx(2 * (10 + 2))
    assert L.value(1.5) == pytest.approx(2 * (15 + 0.0), abs=1e-9)
    assert L.value(3.0) == pytest.approx(2 * (15 + 4.0), abs=1e-9)
    assert L.value(10.0) == pytest.approx(2 * (15 + 8.0), abs=1e-9)


def test_scale_multiplies_params_and_load():
    base = build_plant(quiet("hda_cylinder"), "t")
    sc = build_plant(quiet("hda_cylinder"), "t", scale={"m": 1.2, "beta_e": 0.8, "load": 0.5})
    assert sc.p["m"] == pytest.approx(1.2 * base.p["m"])
    assert sc.p["beta_e"] == pytest.approx(0.8 * base.p["beta_e"])
    assert sc.load.value(0.0) == pytest.approx(0.5 * base.load.value(0.0))


def test_bad_commands_are_ignored_and_counted():
    p = build_plant(quiet("hda_cylinder"), "t")
    p.step({"valve": 3.0}, 1e-3)
    p.step({"valve": float("nan")}, 1e-3)
    p.step({"valve": "x"}, 1e-3)
    p.step({"valve": float("inf"), "unrelated": 1.0}, 1e-3)
    assert p.bad_commands == 3
    assert p.u == 3.0  # held the last valid input
    p.step({"valve": 99}, 1e-3)  # ints accepted, clipped to ±u_max
    assert p.u == 10.0
    assert all(math.isfinite(v) for v in p.measure().values())


def test_missing_commands_hold_the_last_value():
    p = build_plant(quiet("pmsm_rotary_eda"), "t")
    p.step({"u_q": 10.0, "u_d": 1.0}, 1e-3)
    p.step({"u_q": 12.0}, 1e-3)
    assert (p.ud, p.uq) == (1.0, 12.0)


def test_sensor_models_follow_the_formula_and_the_seeded_stream_across_noise_blocks():
    """y = quantum·round((x + bias + noise_std·n) / quantum) per signal, n the seeded
    generator's normals in spec order, one per noisy signal and call, the same over the
    calls that draw a new block of noise (every 4096 draws)."""
    import math

    import numpy as np

    from grc_hil.emulation.plants.sensors import Sensors

    raw = {
        "a": {"noise_std": 0.5, "quantum": 0.1, "bias": 0.25},  # every stage
        "b": {"quantum": 0.01},  # quantised only
        "c": {"noise_std": 2.0},  # noisy only
        "d": {"bias": -1.5},  # offset only
        "e": {},  # passed through
        "f": {"noise_std": 1e-3, "quantum": 1e-3},
    }
    outputs = ("a", "b", "c", "d", "e", "f", "g")
    sens = Sensors(raw, outputs, "test", np.random.default_rng(7))
    normals = np.random.default_rng(7).standard_normal(3 * 4096).tolist()  # one stream
    k = 0
    for call in range(3000):  # 3 draws per call: blocks end inside calls 1365 and 2730
        x = {name: math.sin(0.37 * call + j) * 3.0 for j, name in enumerate(outputs)}
        y = sens.apply(dict(x))
        na, nc, nf = normals[k : k + 3]
        k += 3
        assert y["a"] == 0.1 * math.floor((x["a"] + 0.25 + 0.5 * na) / 0.1 + 0.5)
        assert y["b"] == 0.01 * math.floor(x["b"] / 0.01 + 0.5)
        assert y["c"] == x["c"] + 2.0 * nc
        assert y["d"] == x["d"] - 1.5
        assert y["e"] == x["e"]
        assert y["f"] == 1e-3 * math.floor((x["f"] + 1e-3 * nf) / 1e-3 + 0.5)
        assert y["g"] == x["g"]  # no sensor model: the plant's value


def test_selected_sensors_read_as_without_a_selection_and_the_others_go_unmodelled():
    """Sensors.select: the selected signals get exactly the values of an unselected model on
    the same seed (every noisy signal keeps its draw, across noise blocks); the others pass
    through as the plant gave them; select(None) models them all again."""
    import numpy as np

    from grc_hil.emulation.plants.sensors import Sensors

    raw = {
        "a": {"noise_std": 0.5, "quantum": 0.1, "bias": 0.25},
        "b": {"noise_std": 0.2},  # not read: its draw still consumed
        "c": {"quantum": 0.01},
        "d": {"noise_std": 1.0, "quantum": 0.5},
        "e": {"bias": 3.0},  # not read
    }
    outputs = ("a", "b", "c", "d", "e")
    full = Sensors(raw, outputs, "test", np.random.default_rng(3))
    part = Sensors(raw, outputs, "test", np.random.default_rng(3))
    part.select(("a", "c", "d"))
    for call in range(5000):  # 3 draws per call: blocks of 4096 end inside calls
        x = {name: math.cos(0.11 * call + j) for j, name in enumerate(outputs)}
        if call == 4000:
            part.select(None)
        y_full, y_part = full.apply(dict(x)), part.apply(dict(x))
        for name in ("a", "c", "d"):
            assert y_part[name] == y_full[name], (call, name)
        for name in ("b", "e"):
            assert y_part[name] == (y_full[name] if call >= 4000 else x[name]), (call, name)


def test_the_emulator_models_only_the_sensors_the_in_process_bus_passes():
    from grc_hil.bus.inproc import pair
    from grc_hil.emulation.emulator import Emulator

    p = build_plant(load_preset("pmsm_linear_eda"), "t", seed=1)
    ref = build_plant(load_preset("pmsm_linear_eda"), "t", seed=1)
    bus, dev = pair()
    bus.select_signals(["position", "i_a"])
    emu = Emulator(p, dev, {"u_q": 0.0, "u_d": 0.0}, 1e-3)
    for k in range(50):
        bus.write({"u_q": 2.0, "u_d": 0.0}, k * 1e-3)
        emu.cycle(k * 1e-3)
        ref.step({"u_q": 2.0, "u_d": 0.0}, 1e-3)
        want = ref.measure()
        got = bus.read(k * 1e-3)
        assert sorted(got) == ["i_a", "position"]
        assert (got["position"].value, got["i_a"].value) == (want["position"], want["i_a"])
    assert p.measure()["i_d"] == p.truth()["i_d"]  # not passed on, so not modelled
