"""Session files (JSON lines and raw js_event), replay, recording, config schema, CLI."""

import json
import math
import os
from pathlib import Path

import pytest

from grc_hil.cli import main
from grc_hil.errors import ConfigError
from grc_hil.inputs import (
    FeedSample,
    FeedSource,
    FileJoystickSource,
    JoystickReference,
    build_joystick_reference,
    load_session,
    parse_joystick_config,
)
from grc_hil.inputs.jsdev import JS_EVENT_AXIS, JS_EVENT_BUTTON, JS_EVENT_INIT, encode
from grc_hil.inputs.session import SCHEMA

DATA = Path(__file__).parent / "data" / "joystick"
EXP2 = DATA / "exp2_session.jsonl"
RAW = DATA / "sample_js_events.bin"
HDR = json.dumps({"schema": SCHEMA, "axes": 2, "buttons": 1})


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return str(p)


# -- the shipped sessions --------------------------------------------------------------------


def test_exp2_session_is_human_like_and_long_enough():
    s = load_session(EXP2)
    assert s.format == "jsonl" and s.duration >= 60.0
    ax = [e.axes[1] for e in s.events]
    assert min(ax) <= -0.95 and max(ax) >= 0.95  # full stroke both ways
    en = [e.buttons[0] for e in s.events]
    released = [e for e in s.events if not e.buttons[0] and e.t > 5]
    assert any(abs(e.axes[1]) > 0.5 for e in released)  # stick pushed during the enable pause
    assert sum(a != b for a, b in zip(en, en[1:])) >= 4  # pressed/released several times
    # reversals: sign changes of a deflected stick
    big = [math.copysign(1, a) for a in ax if abs(a) > 0.3]
    assert sum(a != b for a, b in zip(big, big[1:])) >= 4


def test_exp2_replay_through_shaping_is_deterministic_and_bounded():
    cfg = {
        "kind": "joystick",
        "source": {"kind": "file", "path": str(EXP2)},
        "axis": 1,
        "invert": True,
        "dead_band": 0.05,
        "expo": 0.3,
        "v_max": 2.0,
        "a_max": 8.0,
        "deadman_ms": 200,
        "enable_button": 0,
    }

    def replay():
        ref = build_joystick_reference(cfg)
        ref.start(0.0)
        return [ref.sample(k * 0.002) for k in range(1, 32_000)], ref

    a, ref = replay()
    b, _ = replay()
    assert a == b
    assert max(abs(v) for _, v, _ in a) == pytest.approx(2.0)
    assert max(abs(acc) for _, _, acc in a) <= 8.0 + 1e-9
    # during the enable pause (24..32 s) the reference stands still after its ramp-down
    pause = a[int(25.0 / 0.002) : int(31.9 / 0.002)]
    assert all(v == 0.0 for _, v, _ in pause)
    assert len({x for x, _, _ in pause}) == 1
    trips = ref.shaper.diagnostics()["deadman_trips"]
    assert trips["enable_released"] >= 2 and trips["stale"] == 1  # end of the session


def test_raw_js_event_file_replays():
    s = load_session(RAW)
    assert s.format == "js_event" and s.n_axes == 2 and s.n_buttons == 4
    assert 7.9 < s.duration <= 8.0
    src = FileJoystickSource(s, t0=10.0)
    assert src.poll(9.0) is None
    st = src.poll(10.0 + 4.0)
    assert st.stamp == 14.0 and len(st.axes) == 2
    assert src.poll(30.0).stamp == pytest.approx(18.0, abs=0.01)  # ended: stamp frozen


def test_raw_times_from_records_with_wraparound(tmp_path):
    t0 = 2**32 - 500
    data = (
        encode(t0, 0, JS_EVENT_AXIS | JS_EVENT_INIT, 0)
        + encode(t0 + 300, 1000, JS_EVENT_AXIS, 0)
        + encode((t0 + 1500) & 0xFFFFFFFF, 1, JS_EVENT_BUTTON, 0)
    )
    s = load_session(write(tmp_path, "wrap.js", data))
    assert [e.t for e in s.events] == [0.0, 0.3, 1.5]
    assert s.events[-1].buttons == (True,)


# -- malformed files: the file, the line/record and what is wrong ------------------------------


@pytest.mark.parametrize(
    "body,where,what",
    [
        ('{"schema": "other/1", "axes": 1, "buttons": 0}\n', "line 1", "schema"),
        (
            HDR + '\n{"t": 0, "axes": [0, 0], "buttons": [0]}\n{"t": 1, "axes": [0.5], "buttons": [0]}\n',
            "line 3",
            "axes must be a list of 2",
        ),
        (HDR + '\n{"t": 0, "axes": [0, NaN], "buttons": [0]}\n', "line 2", "not valid JSON"),
        (HDR + '\n{"t": 0, "axes": [0, 1.5], "buttons": [0]}\n', "line 2: axes[1]", "-1..1"),
        (
            HDR + '\n{"t": 1, "axes": [0, 0], "buttons": [0]}\n{"t": 0.5, "axes": [0, 0], "buttons": [0]}\n',
            "line 3",
            "backwards",
        ),
        (HDR + '\n{"t": 0, "axes": [0, 0], "buttons": [2]}\n', "line 2: buttons[0]", "0, 1"),
        (HDR + '\n{"t": 0, "axes": [0, 0], "buttons": [0], "status": "meh"}\n', "line 2", "status"),
        (HDR + '\n\n{"t": 0, "axes": [0, 0], "buttons": [0]\n', "line 3", "not valid JSON"),
        (HDR + "\n", "", "no events"),
    ],
)
def test_malformed_jsonl(tmp_path, body, where, what):
    p = write(tmp_path, "bad.jsonl", body)
    with pytest.raises(ConfigError) as ei:
        load_session(p)
    assert ei.value.source == p and ei.value.path == where and what in ei.value.message


@pytest.mark.parametrize(
    "data,where,what",
    [
        (encode(0, 0, 2, 0) + b"\x01\x02\x03", "record 2", "incomplete"),
        (encode(0, 0, 2, 0) + encode(1, 5, 0x07, 0), "record 2", "unknown js_event type"),
        (encode(5, 0, 2, 0) + encode(1, 5, 2, 0), "record 2", "backwards"),
        (encode(0, -32768, 2, 0), "record 1", "out of range"),
        (encode(0, 3, 1, 0), "record 1", "not 0 or 1"),
    ],
)
def test_malformed_raw(tmp_path, data, where, what):
    p = write(tmp_path, "bad.js", data)
    with pytest.raises(ConfigError) as ei:
        load_session(p)
    assert ei.value.path == where and what in ei.value.message


def test_cli_malformed_file_exit_2_one_line(tmp_path, capsys):
    p = write(tmp_path, "bad.bin", b"\x00" * 13)
    assert main(["joystick", "show", p]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and p in err[0] and "record 2" in err[0]
    assert main(["joystick", "show", str(tmp_path / "missing.jsonl")]) == 2


def test_cli_show_json(capsys):
    assert (
        main(
            [
                "joystick",
                "show",
                str(EXP2),
                "--axis",
                "1",
                "--invert",
                "--v-max",
                "2",
                "--enable-button",
                "0",
                "--rate",
                "200",
                "--json",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert out["format"] == "jsonl" and out["duration_s"] >= 60
    assert out["replay"]["peak_xd_dot"] == pytest.approx(2.0)
    assert out["replay"]["peak_xd_ddot"] <= 8.0 + 1e-9
    assert out["replay"]["deadman_s"]["enable_released"] > 8.0


def test_lost_and_status_lines_drive_the_deadman(tmp_path):
    lines = [
        HDR,
        '{"t": 0, "axes": [0, 0], "buttons": [1]}',
        '{"t": 0.1, "axes": [0, 1], "buttons": [1]}',
        '{"t": 1.0, "lost": true}',
        '{"t": 2.0, "axes": [0, 1], "buttons": [1], "status": ["ok", "error"]}',
        '{"t": 3.0, "axes": [0, 0], "buttons": [1]}',
    ]
    p = write(tmp_path, "s.jsonl", "\n".join(lines) + "\n")
    cfg = {"source": {"kind": "file", "path": p}, "axis": 1, "v_max": 1.0, "a_max": 10.0, "deadman_ms": 100}
    ref = build_joystick_reference(cfg)
    ref.start(0.0)
    res = {round(k * 0.001, 3): ref.sample(k * 0.001) for k in range(1, 3500)}
    assert res[0.9][1] == 1.0
    assert res[1.3][1] == 0.0 and ref.shaper.trips["stale"] >= 1
    assert res[2.5][1] == 0.0 and ref.shaper.trips["error"] == 1


# -- recording (a FIFO stands in for the device) ----------------------------------------------


@pytest.fixture
def fifo(tmp_path):
    path = str(tmp_path / "js0")
    os.mkfifo(path)
    w = os.open(path, os.O_RDWR | os.O_NONBLOCK)
    yield path, w
    os.close(w)


def _events():
    return (
        encode(10, 0, JS_EVENT_AXIS | JS_EVENT_INIT, 0)
        + encode(10, 0, JS_EVENT_AXIS | JS_EVENT_INIT, 1)
        + encode(10, 0, JS_EVENT_BUTTON | JS_EVENT_INIT, 0)
        + encode(50, -16384, JS_EVENT_AXIS, 1)
        + encode(60, 1, JS_EVENT_BUTTON, 0)
    )


def test_record_jsonl_from_device(fifo, tmp_path, capsys):
    path, w = fifo
    os.write(w, _events())
    out = str(tmp_path / "rec.jsonl")
    assert main(["joystick", "record", path, "--out", out, "--duration", "0.3", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["snapshots"] >= 1
    s = load_session(out)
    assert s.n_axes == 2 and s.n_buttons == 1
    assert s.events[-1].axes[1] == pytest.approx(-16384 / 32767, abs=1e-5)
    assert s.events[-1].buttons == (True,)


def test_record_raw_from_device(fifo, tmp_path):
    path, w = fifo
    os.write(w, _events() + b"\x01\x02\x03")  # a trailing partial record is not written
    out = str(tmp_path / "rec.js")
    assert main(["joystick", "record", path, "--out", out, "--duration", "0.3"]) == 0
    assert Path(out).read_bytes() == _events()
    s = load_session(out)
    assert [e.t for e in s.events][-1] == 0.05


# -- config schema ----------------------------------------------------------------------------


GOOD = {
    "kind": "joystick",
    "source": {"kind": "js", "device": "/dev/input/js0"},
    "axis": 1,
    "invert": True,
    "dead_band": 0.05,
    "expo": 0.3,
    "v_max": 2.0,
    "a_max": 8.0,
    "deadman_ms": 200,
    "enable_button": 0,
}


def test_config_good_and_defaults():
    jc = parse_joystick_config(GOOD, "wheel.yaml")
    p = jc.params
    assert (p.axis, p.invert, p.dead_band, p.expo, p.v_max, p.a_max, p.deadman_s, p.enable_button) == (
        1,
        True,
        0.05,
        0.3,
        2.0,
        8.0,
        0.2,
        0,
    )
    jc = parse_joystick_config(
        {"source": {"kind": "j1939", "bus": "virtual:channel=j", "source_address": "0x13"}, "axis": "y"},
        v_max=3.0,
        a_max=9.0,
    )
    assert jc.params.axis == 1 and jc.params.v_max == 3.0 and jc.params.enable_button is None
    assert jc.source["source_address"] == 0x13
    jc = parse_joystick_config(GOOD, source_override={"kind": "file", "path": "x.jsonl"})
    assert jc.source == {"kind": "file", "path": "x.jsonl"}


@pytest.mark.parametrize(
    "change,keypath,what",
    [
        ({"kind": "quintic"}, "reference.kind", "joystick"),
        ({"axis": -1}, "reference.axis", "axis index"),
        ({"invert": "yes"}, "reference.invert", "true or false"),
        ({"dead_band": 0.9}, "reference.dead_band", "<= 0.5"),
        ({"expo": math.nan}, "reference.expo", "finite"),
        ({"v_max": 0}, "reference.v_max", "> 0"),
        ({"a_max": None}, "reference.a_max", "missing"),
        ({"deadman_ms": -5}, "reference.deadman_ms", "> 0"),
        ({"enable_button": "A"}, "reference.enable_button", "button index"),
        ({"dead_zone": 0.1}, "reference.dead_zone", "unknown key"),
        ({"source": {"kind": "hid"}}, "reference.source.kind", "one of"),
        ({"source": {"kind": "js"}}, "reference.source.device", "missing"),
        (
            {"source": {"kind": "js", "device": "/dev/input/js0", "rate": 5}},
            "reference.source.rate",
            "unknown",
        ),
        ({"source": {"kind": "j1939", "bus": "virtual:channel=j"}, "axis": 2}, "reference.axis", "two axes"),
        (
            {"source": {"kind": "j1939", "bus": "virtual:channel=j", "source_address": 254}},
            "reference.source.source_address",
            "0..253",
        ),
        ({"source": {"kind": "j1939", "bus": 5}}, "reference.source.bus", "interface"),
        (
            {"source": {"kind": "j1939", "bus": "virtual:channel=j"}, "enable_button": 12},
            "reference.enable_button",
            "0..11",
        ),
        ({"source": {"kind": "zenoh"}, "axis": 1}, "reference.axis", "one axis"),
    ],
)
def test_config_errors_name_the_key(change, keypath, what):
    cfg = {**GOOD, **change}
    with pytest.raises(ConfigError) as ei:
        parse_joystick_config(cfg, "wheel.yaml")
    assert ei.value.source == "wheel.yaml" and ei.value.path == keypath and what in ei.value.message


def test_zenoh_source_needs_a_feed_factory():
    cfg = {**GOOD, "axis": 0, "source": {"kind": "zenoh", "key": "grc/rig1/wheel/reference"}}
    with pytest.raises(ConfigError, match="telemetry session"):
        build_joystick_reference(cfg)
    seen = {}

    class Feed:
        def __init__(self, keys):
            seen.update(keys)
            self.sample = None

        def latest(self):
            return self.sample

    ref = build_joystick_reference(cfg, feed_factory=Feed)
    assert seen == {"key": "grc/rig1/wheel/reference"}
    assert isinstance(ref.source, FeedSource)


# -- the generic feed adapter (how a Zenoh-fed value plugs in) --------------------------------


class ListFeed:
    def __init__(self):
        self.sample = None

    def latest(self):
        return self.sample


def test_feed_adapter_shapes_and_deadmans():
    feed = ListFeed()
    ref = JoystickReference(
        FeedSource(feed),
        parse_joystick_config(
            {"source": {"kind": "zenoh"}, "v_max": 1.0, "a_max": 5.0, "deadman_ms": 50, "enable_button": 0}
        ).params,
    )
    ref.start(0.0)
    t = 0.0
    for k in range(1, 400):
        t = k * 0.001
        feed.sample = FeedSample(0.0 if k < 10 else 1.0, t, enable=True)
        ref.sample(t)
    assert ref.shaper.v == pytest.approx(1.0)
    feed.sample = (math.nan, t)  # garbage from the wire: ramps, never jumps
    _x, v, _a = ref.sample(t + 0.001)
    assert ref.deadman == "invalid" and 1.0 - v <= 5.0 * 0.001 + 1e-12
    feed.sample = "junk"
    ref.sample(t + 0.002)
    assert ref.source.health.garbage == 1
    feed.sample = FeedSample(1.0, t + 0.003, enable=False)
    ref.sample(t + 0.003)
    assert ref.deadman == "enable_released"


# -- sim --joystick FILE: the profile's shaping, fed by the file -------------------------------


def _profile(section):
    from types import SimpleNamespace

    return SimpleNamespace(source="wheel.yaml", reference_section=section)


def test_session_reference_uses_profile_shaping_and_limits():
    from grc_hil.inputs import session_reference

    prof = _profile(
        {
            "kind": "velocity",
            "points": [[0, 0]],
            "joystick": {"axis": 1, "invert": True, "enable_button": 0, "expo": 0.3},
            "limits": {"velocity": [-2.0, 2.0], "a_max": 8.0},
        }
    )
    ref = session_reference(EXP2, prof)
    assert ref.duration == pytest.approx(62.0)
    assert (ref.params.v_max, ref.params.a_max, ref.params.axis, ref.params.invert) == (2.0, 8.0, 1, True)
    with pytest.raises(ConfigError) as ei:
        session_reference(EXP2, _profile({"kind": "velocity", "joystick": {"axis": 1}}))
    assert ei.value.source == "wheel.yaml" and ei.value.path == "reference.joystick.v_max"
    with pytest.raises(ConfigError) as ei:
        session_reference(DATA / "nope.jsonl", prof)
    assert "not found" in ei.value.message
