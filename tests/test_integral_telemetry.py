"""GRC's integral layers (README "Readings of the paper") reach the state channel: a sim of
pmsm_linear_eda logs each layer's z_I, χ̂_I, u_I and Sat(u_I) under its law's name (`ui3`,
`ui4`), equal to the controller's diagnostics of the same cycle, declared by the channel's
schema; a profile without integral layers logs the fields it always did."""

from __future__ import annotations

import json

import pytest
from fakes import saved_axes
from mcap.reader import make_reader

from grc_hil.analysis import sim
from grc_hil.cli import main
from grc_hil.config.profile import load_profile
from grc_hil.control import make_controller
from grc_hil.runtime.records import AXIS, AxisInfo, as_dicts, axis_record, start_record
from grc_hil.runtime.safety import AxisState
from grc_hil.telemetry.mcap import McapLogger
from grc_hil.telemetry.records import Decoder, open_telemetry
from grc_hil.telemetry.schemas import state_schema

#: the state payload's fields (grc_hil.state/2) of a law without integral layers
FIELDS = {
    "schema", "node", "axis", "t", "cycle", "wall", "mode", "fault", "t_ctrl", "x", "x_d", "e", "z",
    "chi_hat", "u", "u_sat", "saturated", "state_names", "units", "u_names", "error_state",
}  # fmt: skip
LAYER = {"z": "z", "chi_hat": "chi_hat", "u": "u", "u_sat": "u_sat"}


def _states(path, topic):
    with open(path, "rb") as f:
        return [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=[topic])]


def _channel_schema(path, topic) -> dict:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    ch = next(c for c in summary.channels.values() if c.topic == topic)
    return json.loads(summary.schemas[ch.schema_id].data)


def test_sim_logs_the_integral_layers_equal_to_the_controllers_diagnostics(tmp_path, check_mcap_schemas):
    prof = load_profile("pmsm_linear_eda")
    seen: dict[int, tuple[list, dict]] = {}
    dt = 1.0 / prof.control.rate_hz

    def observe(row, t, x, r, u, cmd, diag):
        seen[round(t / dt)] = (list(x), {k: dict(v) for k, v in diag["integral"].items()})

    p = tmp_path / "eda.mcap"
    tee = open_telemetry([McapLogger(p, node="sim", start=False, fsync="none")], "sim", mode="inline")
    try:
        sim.run(prof, duration=0.3, sinks=[tee, observe])
    finally:
        tee.close()
    check_mcap_schemas(p)
    topic = f"/grc/{prof.name}/state"
    running = [m for m in _states(p, topic) if m["mode"] == "RUNNING"]
    assert len(running) >= 290 and len(seen) >= 290
    layers = sorted(seen[0][1])
    assert layers == ["ui3", "ui4"]
    matched = 0
    for m in running:
        k = round(m["t_ctrl"] / dt)
        x, integral = seen[k]
        assert [m["x"][n] for n in m["state_names"]] == x  # the same cycle
        assert m["integral_names"] == layers
        for name in layers:
            for field, key in LAYER.items():
                assert m[field][name] == integral[name][key], (k, field, name)
            d = integral[name]
            assert m["saturated"][name] == (not (d["u_min"] < d["u"] < d["u_max"]))
        matched += 1
    assert matched == len(running)
    # the layers moved: not a log of initial values
    last = running[-1]
    assert all(last["z"][n] != 0.0 and last["chi_hat"][n] > 0.0 for n in layers)
    # the channel's schema names them where a plot tool looks (chi_hat.ui4, ...)
    props = _channel_schema(p, topic)["properties"]
    for field in ("z", "chi_hat", "u", "u_sat", "saturated"):
        assert {"ui3", "ui4"} <= set(props[field]["properties"]), field
    assert props["chi_hat"]["properties"]["ui4"]["type"] == ["number", "null"]


def test_sim_cli_log_names_the_layers_and_report_lists_them(tmp_path, capsys, check_mcap_schemas):
    p = tmp_path / "eda.mcap"
    assert main(["sim", "pmsm_linear_eda", "--duration", "0.2", "--mcap", str(p), "--json"]) == 0
    capsys.readouterr()
    check_mcap_schemas(p)
    last = _states(p, "/grc/pmsm_linear_eda/state")[-1]
    assert set(last["chi_hat"]) == {"u0", "u1", "u2", "u3", "ui3", "ui4"}
    assert set(last["z"]) == {"x_L", "xdot_L", "i_q", "i_d", "ui3", "ui4"}
    out = tmp_path / "rep"
    with saved_axes() as axes:
        assert main(["report", str(p), "--out", str(out), "--json"]) == 0
    legends = {a["title"]: a["legend"] for a in axes}
    # χ̂ curves by their keys in the state channel, the controls' as well as the layers'
    chi = legends["pmsm_linear_eda: adaptive gains chi_hat (eq. 22)"]
    assert chi[:6] == [f"chi_hat_{k}" for k in ("u0", "u1", "u2", "u3", "ui3", "ui4")], chi
    rep = json.loads(capsys.readouterr().out)
    ax = rep["axes"]["pmsm_linear_eda"]
    assert ax["chi_hat_names"] == ["u0", "u1", "u2", "u3", "ui3", "ui4"]
    assert ax["chi_hat_final"][-1] == pytest.approx(last["chi_hat"]["ui4"])
    assert "ui4 " in (out / "summary.md").read_text()


def test_a_profile_without_integral_layers_logs_the_fields_it_did(tmp_path, check_mcap_schemas):
    prof = load_profile("pda_cylinder")
    assert make_controller("grc", prof.control).integral_layers == ()
    p = tmp_path / "pda.mcap"
    tee = open_telemetry([McapLogger(p, node="sim", start=False, fsync="none")], "sim", mode="inline")
    try:
        sim.run(prof, duration=0.2, sinks=[tee])
    finally:
        tee.close()
    check_mcap_schemas(p)
    topic = f"/grc/{prof.name}/state"
    msgs = _states(p, topic)
    assert any(m["mode"] == "RUNNING" for m in msgs)
    for m in msgs:
        assert set(m) == FIELDS
        if m["mode"] == "RUNNING":
            assert list(m["z"]) == m["state_names"]
            for field in ("chi_hat", "u", "u_sat", "saturated"):
                assert list(m[field]) == m["u_names"], field
    props = _channel_schema(p, topic)["properties"]
    # declared at the first message (READY, no controls' values yet), from the ControlSpec
    assert msgs[0]["mode"] != "RUNNING" and msgs[0]["u_names"] == []
    for field in ("chi_hat", "u", "u_sat", "saturated"):
        assert list(props[field]["properties"]) == msgs[-1]["u_names"] == ["u0", "u1", "u2"], field
    assert list(props["z"]["properties"]) == msgs[-1]["state_names"]


def test_the_literal_form_runs_no_integral_layer_and_logs_none():
    spec = load_profile("pmsm_linear_eda").control
    ctl = make_controller("grc", spec, {"literal": True})
    assert ctl.integral_layers == ()
    ctl.update([0.1, 0.0, 0.0, 0.0], (0.0, 0.0, 0.0))
    assert len(ctl.snapshot()) == 4


def test_a_layer_without_values_outside_running_is_named_but_not_filled():
    spec = load_profile("pmsm_linear_eda").control
    ctl = make_controller("grc", spec)
    info = AxisInfo.of("eda", spec.commands, (-1.0, -1.0), (1.0, 1.0), spec, ctl.integral_layers)
    dec = Decoder("n")
    recs = [start_record([info])]
    recs.append(axis_record(1, 0.001, state=AxisState.READY, u=(0.0, 0.0)))
    ctl.update([0.1, 0.0, 0.0, 0.0], (0.0, 0.0, 0.0))
    recs.append(axis_record(2, 0.002, x=(0.1, 0, 0, 0), ref=(0, 0, 0), u=(0.0, 0.0), diag=ctl.snapshot()))
    assert recs[-1][0] == AXIS and len(recs[-1][-1]) == 5
    states = [m.payload for m in dec(recs) if m.kind == "state"]
    ready, run = states
    assert ready["integral_names"] == ["ui3", "ui4"] and "ui4" not in ready["chi_hat"]
    d = ctl.diagnostics()["integral"]
    assert run["z"]["ui3"] == d["ui3"]["z"] and run["u_sat"]["ui4"] == d["ui4"]["u_sat"]
    # the records as dicts (tests, short runs) carry them as diagnostics() does
    ready_d, run_d = (c["axes"]["eda"]["diagnostics"] for c in as_dicts(recs))
    assert "integral" not in ready_d
    assert run_d["integral"] == {n: {k: d[n][k] for k in LAYER} for n in d}
    import jsonschema

    v = jsonschema.Draft7Validator(state_schema(info.state_names, info.u_names, info.layer_names))
    for s in states:
        assert not list(v.iter_errors(json.loads(json.dumps(s)))), s
