"""Remote reference input: validation, clamping, slew limit, deadman, flood; and the hand-off ring."""

from __future__ import annotations

import math
import threading
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from grc_hil.errors import ConfigError
from grc_hil.inputs.remote import RemoteReference, RemoteReferenceConfig
from grc_hil.runtime.handoff import Fanout, Ring, Sink

CFG = dict(enabled=True, min=-1.0, max=1.0, max_rate=2.0, deadman_ms=200, safe=0.0, max_msgs_per_s=100)


def make(**kw):
    clock = [0.0]
    ref = RemoteReference(RemoteReferenceConfig.from_dict({**CFG, **kw}), clock=lambda: clock[0])
    return ref, clock


def test_disabled_by_default_ignores_everything():
    ref = RemoteReference(RemoteReferenceConfig.from_dict({}))
    assert not ref.config.enabled
    assert ref.feed(b"0.5") is False
    assert ref.value(1.0) == 0.0 and ref.counters["disabled"] == 1


def test_accepts_number_and_object_and_slews():
    ref, _clock = make(deadman_ms=1000)
    assert ref.value(0.0) == 0.0
    assert ref.feed(b"0.5", now=0.0)
    assert ref.value(0.1) == pytest.approx(0.2)  # 2 units/s for 0.1 s
    assert ref.value(0.2) == pytest.approx(0.4)
    assert ref.value(0.25) == pytest.approx(0.5)
    assert ref.feed(b'{"schema": "grc_hil.reference/1", "value": -0.5}', now=0.25)
    assert ref.value(0.3) == pytest.approx(0.4)
    assert ref.counters["accepted"] == 2 and ref.active


@pytest.mark.parametrize(
    "payload, counter",
    [
        (b"not json", "garbage"),
        (b"true", "garbage"),
        (b'"0.3"', "garbage"),
        (b"[1]", "garbage"),
        (b'{"schema": "other/1", "value": 0.1}', "garbage"),
        (b'{"val": 0.1}', "garbage"),
        (b"\xff\xfe", "garbage"),
        (b"1" * 300, "garbage"),
        (b"NaN", "nonfinite"),
        (b"Infinity", "nonfinite"),
        (b"1e308", "huge"),
        (b"-3.5", "huge"),
    ],
)
def test_bad_payloads_are_counted_and_ignored(payload, counter):
    ref, _clock = make()
    ref.feed(b"0.25", now=0.0)
    assert ref.feed(payload, now=0.01) is False
    assert ref.counters[counter] == 1 and ref.counters["accepted"] == 1
    assert ref._latest[0] == 0.25


def test_out_of_range_values_are_clamped():
    ref, _clock = make(max_rate=1e9)
    assert ref.feed(b"1.5", now=0.0)
    ref.value(0.0)
    assert ref.value(0.001) == 1.0 and ref.counters["clamped"] == 1


def test_deadman_returns_to_safe_slew_limited():
    ref, _clock = make()
    ref.feed(b"1.0", now=0.0)
    ref.value(0.0)
    assert ref.value(0.2) == pytest.approx(0.4)
    # last message at 0.0, deadman 200 ms: at 0.25 the target is safe again
    assert ref.value(0.25) == pytest.approx(0.3)
    assert not ref.active and ref.counters["deadman_trips"] == 1
    v = [ref.value(0.25 + 0.05 * k) for k in range(1, 10)]
    assert v[-1] == 0.0 and all(a >= b for a, b in zip(v, v[1:]))
    ref.feed(b"0.1", now=1.0)
    assert ref.value(1.0) == pytest.approx(0.1) and ref.active  # last value() at 0.7: 0.6 of slew


def test_flood_is_limited():
    ref, _clock = make(max_msgs_per_s=100)
    ok = sum(ref.feed(b"0.1", now=0.0) for _ in range(1000))  # a burst at one instant
    assert ok == 10 and ref.counters["flood"] == 990
    assert sum(ref.feed(b"0.1", now=1.0) for _ in range(1000)) == 10  # bucket refilled (burst cap)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.one_of(
            st.floats(allow_nan=True, allow_infinity=True),
            st.binary(max_size=40),
            st.text(max_size=20).map(str.encode),
        ),
        max_size=40,
    ),
    st.floats(min_value=1e-4, max_value=0.5),
)
@pytest.mark.slow
def test_output_always_within_limits_and_rate(payloads, dt):
    ref, _clock = make(max_msgs_per_s=1e6)
    t, prev = 0.0, ref.value(0.0)
    for p in payloads:
        ref.feed(p if isinstance(p, bytes) else repr(p).encode(), now=t)
        t += dt
        v = ref.value(t)
        assert -1.0 <= v <= 1.0 and math.isfinite(v)
        assert abs(v - prev) <= 2.0 * dt + 1e-9
        prev = v


@pytest.mark.parametrize(
    "cfg, key",
    [
        ({"enabled": True}, "reference.remote"),
        ({"enabled": True, "min": 1, "max": 0}, "reference.remote"),
        ({"enabled": True, "min": 0, "max": 1, "safe": 2}, "reference.remote.safe"),
        ({"enabled": "yes"}, "reference.remote.enabled"),
        ({"max_rate": 0}, "reference.remote.max_rate"),
        ({"bogus": 1}, "reference.remote.bogus"),
        ({"deadman_ms": float("nan")}, "reference.remote.deadman_ms"),
    ],
)
def test_bad_config_names_the_key(cfg, key):
    with pytest.raises(ConfigError) as ei:
        RemoteReferenceConfig.from_dict(cfg, source="eda.yaml")
    assert ei.value.path == key and "eda.yaml" in str(ei.value)


def test_ring_is_fifo_bounded_and_counts_drops():
    r = Ring(5)
    assert r.capacity == 8
    assert [r.put(i) for i in range(10)] == [True] * 8 + [False] * 2 and r.drops == 2
    assert r.get_batch(3) == [0, 1, 2]
    assert r.put(10) and r.put(11) and r.put(12) and not r.put(13)
    assert r.get_batch(100) == [3, 4, 5, 6, 7, 10, 11, 12] and len(r) == 0 and r.get_batch() == []


def test_ring_spsc_threads_lose_nothing():
    r = Ring(64)
    n = 20_000
    got = []

    def consume():
        while len(got) < n:
            b = r.get_batch(32)
            got.extend(b)
            if not b:
                time.sleep(0)

    th = threading.Thread(target=consume)
    th.start()
    i = 0
    while i < n:
        if r.put(i):
            i += 1
        else:  # full: let the consumer run (else this spins out the interpreter's switch interval)
            time.sleep(0)
    th.join(60)
    assert got == list(range(n))


def test_fanout_counts_per_sink():
    class S(Sink):
        def __init__(self, cap):
            self.r = Ring(cap)
            self.offer = self.r.put
            self.sink_name = f"s{cap}"

        @property
        def counters(self):
            return {"dropped": self.r.drops}

    f = Fanout([S(2), S(4)])
    assert [f.offer(()) for _ in range(4)] == [True, True, False, False]
    assert f.drops == {"s2": 2, "s4": 0}
