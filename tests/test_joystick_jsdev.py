"""Linux joystick (js_event) source: a pipe stands in for /dev/input/jsN."""

import os
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from grc_hil.errors import InputError
from grc_hil.inputs.jsdev import (
    JS_EVENT_AXIS,
    JS_EVENT_BUTTON,
    JS_EVENT_INIT,
    JsDeviceSource,
    JsEventParser,
    encode,
)
from grc_hil.inputs.reference import JoystickReference
from grc_hil.inputs.shaping import ShaperParams

DT = 0.001


@pytest.fixture
def pipe():
    r, w = os.pipe()
    yield r, w
    for fd in (r, w):
        try:
            os.close(fd)
        except OSError:
            pass


def init_events(axes=2, buttons=2):
    b = b"".join(encode(100, 0, JS_EVENT_AXIS | JS_EVENT_INIT, i) for i in range(axes))
    return b + b"".join(encode(100, 0, JS_EVENT_BUTTON | JS_EVENT_INIT, i) for i in range(buttons))


def test_pipe_nonblocking_and_partial_records(pipe):
    r, w = pipe
    src = JsDeviceSource(fd=r)
    assert src.poll(0.0) is None  # nothing written: returns at once, no state
    os.write(w, init_events())
    s = src.poll(0.01)
    assert s.axes == (0.0, 0.0) and s.buttons == (False, False) and s.stamp == 0.01
    rec = encode(200, 16384, JS_EVENT_AXIS, 1) + encode(201, 1, JS_EVENT_BUTTON, 0)
    os.write(w, rec[:5])  # a read ends inside a record
    s = src.poll(0.02)
    assert s.axes[1] == 0.0 and src.parser.pending == 5
    os.write(w, rec[5:11])
    s = src.poll(0.03)
    assert s.axes[1] == pytest.approx(16384 / 32767) and s.buttons[0] is False
    os.write(w, rec[11:])
    s = src.poll(0.04)
    assert s.buttons[0] is True and src.parser.pending == 0
    assert src.health.events == 6


def test_garbage_records_counted_and_ignored(pipe):
    r, w = pipe
    src = JsDeviceSource(fd=r)
    os.write(w, init_events() + encode(300, 20000, JS_EVENT_AXIS, 0))
    before = src.poll(0.0)
    junk = (
        encode(301, 32767, 0x04, 0)  # unknown type
        + encode(302, 32767, 0x00, 0)  # no type bits
        + encode(303, -32768, JS_EVENT_AXIS, 0)  # below the driver's range
        + encode(304, 7, JS_EVENT_BUTTON, 1)  # a button is 0 or 1
        + encode(305, 32767, JS_EVENT_AXIS, 200)
    )  # no such axis
    os.write(w, junk)
    after = src.poll(0.01)
    assert after.axes == before.axes and after.buttons == before.buttons
    assert src.health.unknown_types == 2 and src.health.out_of_range == 3


def test_writer_gone_trips_deadman_ramp(pipe):
    r, w = pipe
    src = JsDeviceSource(fd=r)
    ref = JoystickReference(src, ShaperParams(axis=1, v_max=1.0, a_max=10.0, deadman_s=0.05))
    os.write(w, init_events())
    ref.start(0.0)
    t = 0.0
    for k in range(1, 50):  # neutral (arms), then full stroke
        t = k * DT
        if k == 10:
            os.write(w, encode(200, 32767, JS_EVENT_AXIS, 1))
        ref.sample(t)
    for k in range(50, 300):
        t = k * DT
        ref.sample(t)
    assert ref.sample(t)[1] == pytest.approx(1.0)
    os.close(w)  # EOF: the device is gone
    vs = [ref.sample(t + k * DT)[1] for k in range(1, 400)]
    assert ref.deadman == "stale"
    assert vs[-1] == 0.0 and all(b <= a for a, b in zip(vs, vs[1:]))
    assert max(a - b for a, b in zip(vs, vs[1:])) <= 10.0 * DT + 1e-9
    assert src.health.extra["lost"] == 1


def test_missing_device_is_a_clear_error(tmp_path):
    with pytest.raises(InputError, match="cannot open joystick device"):
        JsDeviceSource(str(tmp_path / "js9"))


def test_device_path_reopens_after_loss(tmp_path):
    """A FIFO at a path behaves like a device node that disappears and comes back."""
    path = str(tmp_path / "js0")
    os.mkfifo(path)
    w = os.open(path, os.O_RDWR | os.O_NONBLOCK)  # keep a writer so the reader's open succeeds
    src = JsDeviceSource(path, reopen_s=0.1)
    os.write(w, init_events(1, 1))
    assert src.poll(0.0).axes == (0.0,)
    os.close(w)
    assert src.poll(0.01).stamp == 0.0  # EOF: frozen stamp, device closed
    w = os.open(path, os.O_RDWR | os.O_NONBLOCK)
    os.write(w, init_events(1, 1) + encode(5, -32767, JS_EVENT_AXIS, 0))
    s = src.poll(0.2)  # reopened: fresh init events, then the change
    assert s.stamp == 0.2 and s.axes == (-1.0,)
    src.close()
    os.close(w)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=400), st.lists(st.integers(1, 40), max_size=20))
def test_fuzz_parser_any_bytes_any_split(data, cuts):
    """Any byte stream, split anywhere: same result as one read; values always in range."""
    whole = JsEventParser()
    whole.feed(data)
    split = JsEventParser()
    pos = 0
    for c in cuts:
        split.feed(data[pos : pos + c])
        pos += c
    split.feed(data[pos:])
    assert split.axes == whole.axes and split.buttons == whole.buttons
    assert split.pending == whole.pending == len(data) % 8
    assert whole.records == len(data) // 8
    h = whole.health
    assert h.events + h.unknown_types + h.out_of_range == whole.records
    assert all(-1.0 <= a <= 1.0 for a in whole.axes)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(0, 2**32 - 1),
            st.integers(-32767, 32767),
            st.sampled_from([1, 2, 0x81, 0x82]),
            st.integers(0, 15),
        ),
        max_size=50,
    )
)
def test_fuzz_valid_records_roundtrip(events):
    p = JsEventParser()
    p.feed(b"".join(struct.pack("<IhBB", t, v if ty & 2 else v & 1, ty, n) for t, v, ty, n in events))
    assert p.health.events == len(events) and p.health.unknown_types == 0
    last_axis = {n: v for t, v, ty, n in events if ty & 2}
    for n, v in last_axis.items():
        assert p.axes[n] == pytest.approx(v / 32767)
