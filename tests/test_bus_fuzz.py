"""Every decoder under Hypothesis: arbitrary bytes never crash, never yield a value outside
the limits of the DBC / process image."""

import functools
import math
import os
import socket
import struct

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from grc_hil.bus import drivers_dir
from grc_hil.bus.can import CanBus, CanDevice, load_dbc
from grc_hil.bus.ecat import LRW, Datagram, EcatUdpBus, EcatUdpSlave, FrameError, decode_frame, encode_frame
from grc_hil.bus.image import load_image

SETTINGS = settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
DBCS = ("electric_drive.dbc", "electric_drive_fd.dbc", "hydraulic_valve.dbc", "pneumatic_valve.dbc")
IMAGES = ("cia402_drive.yaml", "cia402_valve.yaml", "cia402_pneumatic_valve.yaml")


class _QueueBus(can.BusABC):
    """A python-can bus fed from a list (no threads, no timing)."""

    def __init__(self):
        super().__init__(channel="fuzz")
        self.q, self.sent = [], []

    def send(self, msg, timeout=None):
        self.sent.append(msg)

    def _recv_internal(self, timeout):
        return (self.q.pop(0) if self.q else None), False


@functools.cache
def _dbc(name):
    """A shipped DBC, parsed once per run (the codecs only read it)."""
    return load_dbc(os.path.join(drivers_dir(), name))


def _ranges(db):
    return {s.name: (s.minimum, s.maximum) for m in db.messages for s in m.signals}


frames = st.lists(
    st.tuples(
        st.integers(0, 0x7FF),
        st.binary(max_size=64),
        st.booleans(),
        st.sampled_from(["data", "data", "data", "error", "remote"]),
    ),
    max_size=40,
)


MULTITURN = {"position"}  # GrcMultiTurn in every device DBC


@pytest.mark.parametrize("dbc", DBCS)
@pytest.mark.parametrize("cls", [CanBus, CanDevice])
@SETTINGS
@given(
    batch=frames,
    near=st.lists(st.tuples(st.integers(0, 15), st.binary(min_size=8, max_size=32)), max_size=20),
)
@pytest.mark.slow
def test_can_decoders_take_only_values_inside_the_dbc_range(dbc, cls, batch, near):
    db = _dbc(dbc)
    ranges = _ranges(db)
    ids = [m.frame_id for m in db.messages]
    q = _QueueBus()
    end = cls(q, db, fd=any(m.is_fd for m in db.messages))
    for arb, data, fd, kind in batch:
        q.q.append(
            can.Message(
                arbitration_id=arb,
                data=data if kind == "data" else b"",
                is_fd=fd,
                is_error_frame=kind == "error",
                is_remote_frame=kind == "remote",
                is_extended_id=False,
                check=False,
            )
        )
    # frames with known IDs and the right length: they get past the DLC check
    for i, data in near:
        m = db.messages[i % len(ids)]
        q.q.append(
            can.Message(
                arbitration_id=m.frame_id,
                data=(data * 8)[: m.length],
                is_fd=m.is_fd,
                is_extended_id=False,
                check=False,
            )
        )
    out = end.read(0.0) if cls is CanBus else end.read_commands(0.0)
    h = end.health
    assert h.frames_in == len(batch) + len(near)
    n = len(batch) + len(near)
    for name, s in out.items():
        lo, hi = ranges[name]
        # a multi-turn position may leave its range by whole turns, at most one per frame
        turns = n * (hi - lo) if name in MULTITURN else 0.0
        assert math.isfinite(s.value) and lo - turns - 1e-9 <= s.value <= hi + turns + 1e-9, (name, s.value)


@SETTINGS
@given(
    values=st.dictionaries(
        st.sampled_from(
            [
                "position",
                "velocity",
                "torque",
                "i_a",
                "i_b",
                "i_c",
                "theta_e",
                "i_d",
                "i_q",
                "current",
                "bogus",
            ]
        ),
        st.floats(allow_nan=True, allow_infinity=True),
        max_size=11,
    )
)
def test_can_device_encodes_anything_and_the_controller_reads_it_back_in_range(values):
    db = _dbc("electric_drive.dbc")
    ranges = _ranges(db)
    q = _QueueBus()
    dev = CanDevice(q, db)
    dev.write_sensors(values, 0.0)
    bus_q = _QueueBus()
    bus_q.q = list(q.sent)
    bus = CanBus(bus_q, db)
    got = bus.read(0.0)
    for name, s in got.items():
        lo, hi = ranges[name]
        assert lo - 1e-9 <= s.value <= hi + 1e-9
        v = values.get(name)
        if name != "theta_e" and v is not None and math.isfinite(v) and lo <= v <= hi:
            step = next(sg.scale for m in db.messages for sg in m.signals if sg.name == name)
            assert abs(s.value - v) <= step / 2 + 1e-9 * max(1.0, abs(v))
    assert bus.health.decode_errors == 0 and bus.health.out_of_range == 0


@SETTINGS
@given(buf=st.binary(max_size=1700))
def test_ecat_frame_decoder_raises_only_frame_error(buf):
    try:
        dgs = decode_frame(buf)
    except FrameError:
        return
    assert encode_frame(dgs) == buf[: 2 + sum(12 + len(d.data) for d in dgs)]


@SETTINGS
@given(
    dgs=st.lists(
        st.builds(
            Datagram,
            st.integers(0, 14),
            st.integers(0, 255),
            st.integers(0, 0xFFFFFFFF),
            st.binary(max_size=100),
            st.integers(0, 0xFFFF),
            st.integers(0, 0xFFFF),
            st.booleans(),
        ),
        min_size=1,
        max_size=8,
    )
)
def test_ecat_frames_round_trip(dgs):
    assert decode_frame(encode_frame(dgs)) == dgs


@pytest.fixture(scope="module")
def sockets():
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    yield sink
    sink.close()


@pytest.mark.parametrize("name", IMAGES)
@SETTINGS
@given(
    payloads=st.lists(st.one_of(st.binary(max_size=120), st.binary(min_size=1, max_size=80)), max_size=8),
    cws=st.lists(st.integers(0, 0xFFFF), max_size=8),
    data=st.data(),
)
@pytest.mark.slow
def test_ecat_slave_never_applies_a_command_outside_the_image(name, sockets, payloads, cws, data):
    img = load_image(os.path.join(drivers_dir(), name))
    dev = EcatUdpSlave(img, port=0)
    try:
        peer = sockets.getsockname()
        for p in payloads:
            dev._handle(p, peer)
        # well-addressed LRWs with arbitrary output bytes, walking the state machine too
        for cw in [0x06, 0x07, 0x0F] + cws:
            out = bytearray(data.draw(st.binary(min_size=img.out_size, max_size=img.out_size)))
            struct.pack_into("<H", out, 0, cw)
            if data.draw(st.booleans()):
                struct.pack_into("<b", out, 2, img.mode)
            dev._handle(
                encode_frame([Datagram(LRW, 0, img.logical_address, bytes(out) + bytes(img.in_size))]), peer
            )
            for e in img.out_signals:
                s = dev.read_commands(0.0)[e.name]
                assert e.lo <= s.value <= e.hi
    finally:
        dev.close()


@pytest.mark.slow
@pytest.mark.parametrize("name", IMAGES)
@SETTINGS
@given(replies=st.lists(st.binary(max_size=200), max_size=6), inputs=st.data())
def test_ecat_master_never_takes_an_input_outside_the_image(name, replies, inputs):
    img = load_image(os.path.join(drivers_dir(), name))
    fake = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fake.bind(("127.0.0.1", 0))
    bus = EcatUdpBus(img, port=fake.getsockname()[1], timeout_ms=1)
    try:
        bus.write({}, 0.0)
        peer = fake.getsockname()
        for r in replies:
            bus._handle(r, peer, 0.0)
        raw_in = inputs.draw(st.binary(min_size=img.in_size, max_size=img.in_size))
        wkc = inputs.draw(st.sampled_from([3, 3, 0, 1, 2, 7]))
        frame = encode_frame(
            [Datagram(LRW, bus._pending or 0, img.logical_address, bytes(img.out_size) + raw_in, wkc=wkc)]
        )
        bus._handle(frame, peer, 0.0)
        for e in img.in_signals:
            s = bus._codec.samples.get(e.name)
            if s is not None:
                assert math.isfinite(s.value) and e.lo - abs(e.scale) <= s.value <= e.hi + abs(e.scale)
    finally:
        bus.close()
        fake.close()


def _messages():
    from grc_hil.bus.can import _FastCodec

    out = []
    for name in DBCS:
        for m in load_dbc(os.path.join(drivers_dir(), name)).messages:
            assert _FastCodec.eligible(m), m.name
            out.append((m, _FastCodec(m)))
    return out


MESSAGES = _messages()


@SETTINGS
@given(i=st.integers(0, len(MESSAGES) - 1), data=st.data())
def test_fast_codec_matches_cantools(i, data):
    m, fc = MESSAGES[i]
    raw = data.draw(st.binary(min_size=m.length, max_size=m.length))
    ref = m.decode(raw, decode_choices=False, scaling=True)
    got = fc.decode(raw)
    assert got.keys() == ref.keys()
    for k in ref:
        assert got[k] == pytest.approx(ref[k], rel=1e-12, abs=1e-12)
    # and back: encoding what was decoded gives the same bits cantools gives
    assert fc.encode(got) == m.encode(ref, scaling=True, strict=False)
