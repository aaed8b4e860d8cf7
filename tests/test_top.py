"""The dashboard's model and view without a terminal, and the reset request over Zenoh."""

from __future__ import annotations

import json
import time

import pytest
import zenoh
from jsonschema import validate
from rig import free_port

from grc_hil.analysis.top import Dashboard, event_text, reset_text, sparkline
from grc_hil.telemetry.schemas import RESET, SCHEMAS
from grc_hil.telemetry.zenoh import ZenohTelemetry, request_reset, zenoh_config_text


def _feed(d: Dashboard, node="rig", axis="lift", n=50, mode="RUNNING", events=()):
    for i in range(n):
        d.ingest(
            f"grc/{node}/{axis}/state",
            json.dumps(
                {
                    "t": i * 1e-3,
                    "cycle": i,
                    "mode": mode,
                    "x": [0.01 * i, 0.0],
                    "x_d": [0.0, 0.0],
                    "e": [0.01 * i, 0.0],
                    "chi_hat": [0.1, 0.2],
                    "state_names": ["position", "velocity"],
                    "units": ["mm", "mm/s"],
                }
            ).encode(),
        )
        d.ingest(
            f"grc/{node}/{axis}/command",
            json.dumps(
                {"commands": {"u_q": float(i % 7)}, "limits": {"u_q": [-48, 48]}, "saturated": {"u_q": False}}
            ).encode(),
        )
        d.ingest(
            f"grc/{node}/loop",
            json.dumps(
                {"cycle": i, "total_us": 40.0 + i, "wake_us": 9.0, "overruns": 3, "missed": 1}
            ).encode(),
        )
    for ev in events:
        d.ingest(f"grc/{node}/events", json.dumps(ev).encode())


def test_sparkline_scales_to_its_range_and_shows_gaps():
    assert sparkline([0, 1, 2, 3, 4, 5, 6, 7], 8) == "▁▂▃▄▅▆▇█"
    assert sparkline([5, 5, 5], 3) == "▄▄▄"
    assert sparkline([0, None, 7], 3) == "▁ █"
    assert sparkline(range(100), 10) == sparkline(range(90, 100), 10)  # the last `width` values


def test_every_line_fits_the_width_and_sparklines_follow_it():
    d = Dashboard()
    _feed(d, events=[{"t": 0.5, "level": "warning", "code": "overrun", "message": "overrun: " + "x" * 300}])
    for width in (60, 80, 130, 200):
        lines = [t.plain for t in d.lines(width)]
        assert max(len(x) for x in lines) <= width, width
        text = d.render(width)
        assert all(len(x) <= width for x in text.splitlines())
        spark = next(x for x in lines if x.lstrip().startswith("e position"))
        assert spark.count("▁") + sum(spark.count(c) for c in "▂▃▄▅▆▇█") >= min(49, width - 45)
    wide = d.render(200)
    assert "overruns 3" in wide and "missed 1" in wide and "cmd u_q" in wide and "[   -48,     48]" in wide


def test_an_event_code_is_not_repeated():
    assert (
        event_text({"code": "overrun", "message": "overrun: cycle 7 ended late"})
        == "overrun: cycle 7 ended late"
    )
    fault = {"code": "stale", "message": "RUNNING -> FAULT: stale: position is 205 ms old"}
    assert event_text(fault) == "RUNNING -> FAULT: stale: position is 205 ms old"
    assert event_text({"code": "ready", "message": "all sensors fresh"}) == "ready: all sensors fresh"
    d = Dashboard()
    _feed(d, events=[{"t": 1.25, "level": "warning", "code": "overrun", "message": "overrun: cycle 9"}])
    out = d.render(120)
    assert "overrun: overrun" not in out and "event t+1.250 s [warning] overrun: cycle 9" in out


def test_a_fault_shows_its_reason_and_age_from_the_status_reply():
    d = Dashboard()
    _feed(d, mode="FAULT")
    d.set_status(
        {
            "rig": {
                "state": "FAULT",
                "faults": [{"axis": "lift", "code": "stale", "text": "position old", "age_s": 12.0}],
            }
        }
    )
    line = next(x for x in d.render(160).splitlines() if "axis lift" in x)
    assert "mode FAULT" in line and "stale: position old (latched 12.0 s ago)" in line
    assert d.faulted() == [("rig", "lift")]


def test_a_fault_without_status_uses_its_event():
    d = Dashboard()
    ev = {
        "t": 2.0,
        "wall": time.time() - 3.0,
        "level": "error",
        "axis": "lift",
        "code": "bus_read",
        "message": "read failed",
    }
    _feed(d, mode="FAULT", events=[ev])
    line = next(x for x in d.render(160).splitlines() if "axis lift" in x)
    assert "bus_read: read failed (latched 3.0 s ago)" in line


def test_a_node_whose_liveliness_ended_is_gone_and_not_reset():
    d = Dashboard()
    d.liveliness("grc/rig/alive", True)
    _feed(d, mode="FAULT")
    assert "== node rig FAULT  alive" in d.render(120)
    d.liveliness("grc/rig/alive", False)
    assert "== node rig GONE  gone: liveliness ended" in d.render(120)
    assert d.faulted() == []  # nobody to ask
    d.liveliness("grc/rig/alive", True)  # the daemon restarted
    assert "GONE" not in d.render(120)


def test_filter_by_node_or_axis():
    d = Dashboard()
    _feed(d, node="rig", axis="lift", n=3)
    _feed(d, node="rig", axis="tilt", n=3)
    _feed(d, node="bench", axis="wheel", n=3)
    assert d.visible() == {"bench": ["wheel"], "rig": ["lift", "tilt"]}
    assert d.visible("rig") == {"rig": ["lift", "tilt"]}
    assert d.visible("rig/ti") == {"rig": ["tilt"]}
    assert d.visible("whe") == {"bench": ["wheel"]}
    assert d.visible("nothing") == {}
    view = [t.plain for t in d.lines(120, "rig/ti")]
    assert any("axis tilt" in x for x in view) and not any("axis lift" in x for x in view)


def test_reset_reply_phrases():
    assert reset_text("rig", "a", None).startswith("rig/a: no reply")
    refused = {"accepted": False, "text": "a: reset refused: sensors not fresh"}
    assert reset_text("rig", "a", refused) == "rig/a: reset refused: sensors not fresh"
    assert reset_text("rig", "a", {"accepted": True, "text": "a: READY"}) == "rig/a: reset accepted: READY"


def test_reset_request_round_trip_over_zenoh():
    ep = f"tcp/127.0.0.1:{free_port()}"
    asked = []

    def reset(axis):
        asked.append(axis)
        return (axis == "a", f"{axis}: reset refused: not healthy" if axis != "a" else "a: FAULT -> READY")

    tel = ZenohTelemetry("n1", zenoh_config_text("peer", listen=[ep])).start()
    plain = ZenohTelemetry("n2", zenoh_config_text("peer", listen=[], connect=[ep])).start()
    tel.set_reset_handler(reset)  # declared on an open session
    s = zenoh.open(zenoh.Config.from_json5(zenoh_config_text("peer", listen=[], connect=[ep])))
    try:
        rep = None
        for _ in range(20):  # the connection settles
            rep = request_reset(s, "n1", "a", timeout=1.0)
            if rep is not None:
                break
        assert rep == {
            "schema": "grc_hil.reset/1",
            "node": "n1",
            "axis": "a",
            "accepted": True,
            "text": "a: FAULT -> READY",
        }
        rep = request_reset(s, "n1", "b", timeout=2.0)
        assert rep["accepted"] is False and "not healthy" in rep["text"]
        validate(rep, SCHEMAS[RESET])
        rep = request_reset(s, "n1", None, timeout=2.0)
        assert rep["axis"] is None and asked[-1] is None
        validate(rep, SCHEMAS[RESET])
        n = len(asked)
        rep = request_reset(s, "n1", 123, timeout=2.0)  # type: ignore[arg-type]  # a bad request
        assert rep["accepted"] is False and "axis must be a string" in rep["text"]
        assert rep["axis"] is None and len(asked) == n  # not echoed, nothing reset
        validate(rep, SCHEMAS[RESET])
        assert request_reset(s, "n2", "a", timeout=1.0) is None  # that node takes no resets
    finally:
        s.close()
        plain.close()
        tel.close()


def test_state_vectors_keyed_by_name_are_shown_in_order():
    d = Dashboard()
    for i in range(5):
        msg = {
            "schema": "grc_hil.state/2",
            "t": i * 1e-3,
            "cycle": i,
            "mode": "FAULT" if i == 4 else "RUNNING",
            "fault": "stale" if i == 4 else None,
            "state_names": ["x_L", "v_L"],
            "units": ["cm", "cm/s"],
            "u_names": ["u0", "u1"],
            "x": {"v_L": 2.0, "x_L": 1.0},
            "x_d": {"x_L": 0.5, "v_L": 2.5},
            "e": {"v_L": -0.5, "x_L": 0.5 + i},
            "chi_hat": {"u1": 0.25, "u0": 0.125},
        }
        d.ingest("grc/rig/a/state", json.dumps(msg).encode())
    out = d.render(120)
    line = next(x for x in out.splitlines() if x.strip().startswith("x_L"))
    assert line.split()[1:4] == ["1", "0.5", "4.5"], line
    assert "chi_hat     0.125      0.25" in out
    assert "e x_L" in out and "0.5..4.5 cm" in out
    assert "mode FAULT" in out and "stale (latched" in out  # the state's own fault code


def test_names_are_kept_when_a_message_names_none():
    d = Dashboard()
    named = {"mode": "RUNNING", "state_names": ["x_L"], "units": ["cm"], "x": {"x_L": 1.0}, "e": {"x_L": 0.5}}
    d.ingest("grc/rig/a/state", json.dumps(named).encode())
    bare = {"mode": "STOPPING", "state_names": [], "units": [], "x": {"x_L": 2.0}, "e": {"x_L": 0.25}}
    d.ingest("grc/rig/a/state", json.dumps(bare).encode())
    out = d.render(120)
    assert "x_L" in out and "cm" in out and "mode STOPPING" in out


def test_error_sparkline_follows_the_profiles_error_state():
    """The wheel tracks its ground speed (error_state x2): the state messages the decoder
    builds name it, and top's error sparkline shows e of v_ground, not of s_ground."""
    from grc_hil.config.profile import load_profile
    from grc_hil.runtime.records import AxisInfo, axis_record, start_record
    from grc_hil.runtime.safety import AxisState
    from grc_hil.telemetry.records import Decoder

    spec = load_profile("hda_wheel_motor").control
    assert spec.states[spec.error_state].name == "v_ground"
    info = AxisInfo.of("wheel", spec.commands, *zip(*spec.command_limits), spec=spec)
    dec = Decoder("rig")
    msgs = dec([start_record([info], node="rig")])
    for i in range(40):
        # travel off by 100 + i cm, ground speed by i/10 cm/s: only the second may show
        x = [100.0 + i, 0.1 * i, 0.0, 0.0]
        rec = axis_record(
            i, i * 1e-3, state=AxisState.RUNNING, x=x, ref=[0.0, 0.0, 0.0], u=[0.0], u_raw=[0.0]
        )
        msgs += dec([rec])
    states = [m for m in msgs if m.kind == "state"]
    assert states and all(m.payload["error_state"] == "v_ground" for m in states)
    d = Dashboard()
    for m in msgs:
        d.ingest(f"grc/rig/{m.axis}/{m.kind}", m.data)
    out = d.render(160)
    spark = next(x for x in out.splitlines() if x.strip().startswith("e "))
    assert spark.split()[1] == "v_ground" and spark.endswith(" 0..3.9 cm/s"), spark
    assert list(d.nodes["rig"].axes["wheel"].err)[-1] == pytest.approx(3.9)


def test_an_old_message_without_error_state_shows_x1():
    d = Dashboard()
    _feed(d, n=5)
    assert any(x.strip().startswith("e position") for x in d.render(120).splitlines())


def _capture():
    """A telemetry output that keeps the messages it is given (their `data`: the bytes Zenoh
    publishes) in its `messages`."""
    from grc_hil.telemetry.records import MessageSink

    class Capture(MessageSink):
        messages: list

        def write(self, messages):
            self.messages.extend(messages)

    c = Capture("sim", ring_size=1024, mode="inline")
    c.messages = []
    return c


def _sim_messages(name: str, duration: float):
    """A sim's telemetry messages and, per RUNNING cycle, the controller's integral
    diagnostics (grc_hil.control.grc: diagnostics()["integral"])."""
    from grc_hil.analysis import sim
    from grc_hil.config.profile import load_profile
    from grc_hil.telemetry.records import open_telemetry

    prof = load_profile(name)
    dt = 1.0 / prof.control.rate_hz
    seen: dict[int, dict] = {}

    def observe(row, t, x, r, u, cmd, diag):
        seen[round(t / dt)] = {k: dict(v) for k, v in (diag.get("integral") or {}).items()}

    cap = _capture()
    tee = open_telemetry([cap], "sim", mode="inline")
    try:
        sim.run(prof, duration=duration, sinks=[tee, observe])
    finally:
        tee.close()
    return cap.messages, seen, dt


def test_integral_layers_are_shown_with_their_values():
    """pmsm_linear_eda's integral layers ui3 (on i_q) and ui4 (on i_d): top shows each one's
    z_I, chi_hat_I, u_I and Sat(u_I) of the last RUNNING message, equal to the controller's
    diagnostics of that cycle, with SAT when u_I is outside its limits."""
    from grc_hil.analysis.top import _f

    msgs, seen, dt = _sim_messages("pmsm_linear_eda", 0.2)
    running = [i for i, m in enumerate(msgs) if m.kind == "state" and m.payload["mode"] == "RUNNING"]
    assert len(running) > 150
    d = Dashboard()
    for m in msgs[: running[-1] + 2]:  # up to the last RUNNING state and its command
        if m.kind in ("state", "command", "loop"):
            d.ingest(f"grc/sim/{m.axis}/{m.kind}" if m.axis else f"grc/sim/{m.kind}", m.data)
    last = msgs[running[-1]].payload
    want = seen[round(last["t_ctrl"] / dt)]
    assert sorted(want) == ["ui3", "ui4"]
    out = d.render(160).splitlines()
    head = next(i for i, x in enumerate(out) if x.split()[:1] == ["integral"])
    assert out[head].split() == ["integral", "z_I", "chi_hat_I", "u_I", "Sat(u_I)"]
    assert out[head - 1].strip().startswith("chi_hat") and len(out[head - 1].split()) == 1 + 4  # u0..u3
    for row, (name, state) in zip(out[head + 1 : head + 3], (("ui3", "i_q"), ("ui4", "i_d"))):
        w = want[name]
        cells = row.split()
        assert cells[:2] == [name, state], row
        assert cells[2:6] == [_f(w[k]).strip() for k in ("z", "chi_hat", "u", "u_sat")], row
        assert (cells[6:] == ["SAT"]) == (not (w["u_min"] < w["u"] < w["u_max"])), row
    assert all(w["z"] != 0.0 for w in want.values())  # values that moved, not initial ones
    # before RUNNING the layers have no values: no rows (as the controls' chi_hat)
    d2 = Dashboard()
    first = next(m for m in msgs if m.kind == "state")
    assert first.payload["mode"] != "RUNNING" and first.payload["integral_names"] == ["ui3", "ui4"]
    d2.ingest(f"grc/sim/{first.axis}/state", first.data)
    assert not any(x.split()[:1] == ["integral"] for x in d2.render(160).splitlines())


def test_a_law_without_integral_layers_shows_no_integral_rows():
    msgs, _, _ = _sim_messages("pda_cylinder", 0.1)
    d = Dashboard()
    for m in msgs:
        if m.kind == "state" and m.payload["mode"] == "RUNNING":
            d.ingest(f"grc/sim/{m.axis}/state", m.data)
    out = d.render(160)
    assert "chi_hat" in out and "integral" not in out and "z_I" not in out
