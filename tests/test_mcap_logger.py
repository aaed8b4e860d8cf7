"""MCAP logger: layout Foxglove reads, attachments, rotation, degradation on disk trouble."""

from __future__ import annotations

import errno
import json

import pytest
from mcap.reader import make_reader

from grc_hil.errors import InputError
from grc_hil.runtime.records import AxisInfo, axis_record, event_record, loop_record, start_record
from grc_hil.telemetry.mcap import McapLogger, segment_path
from grc_hil.telemetry.schemas import COMMAND, LOOP, SCHEMAS, STATE

INFO = AxisInfo(
    "x",
    ("voltage",),
    (-24.0,),
    (24.0,),
    state_names=("position", "velocity"),
    units=("m", "m/s"),
    desired=("ref", "ref"),
    u_names=("u0", "u1"),
    u_lo=(-1.0, -2.0),
    u_hi=(1.0, 1.5),
    limits={"voltage": (-24.0, 24.0)},
)
START = start_record([INFO], node="n1", rate_hz=1000.0, wall_offset=1.7e9)


def state(i):
    """One cycle of axis x: a state and a command message."""
    return axis_record(
        i,
        i * 1e-3,
        x=[0.1 * i, float("nan")],
        ref=[0.0, 0.0, 0.0],
        u_raw=[1.5],
        u=[1.5],
        diag=[(0.0, 0.0), (0.5,), (1.0, 2.0), (1.0, 1.5)],
    )


def loop(i):
    return loop_record(i, i * 1e-3, read=1e-6, update=2e-6, write=1e-6, publish=0.5e-6, wake_latency=30e-6)


def read_all(path):
    with open(path, "rb") as f:
        r = make_reader(f)
        summary = r.get_summary()
        msgs = [
            (ch.topic, sc.name if sc else None, json.loads(m.data), m.log_time)
            for sc, ch, m in r.iter_messages()
        ]
        atts = {a.name: a.data for a in r.iter_attachments()}
        meta = {m.name: dict(m.metadata) for m in r.iter_metadata()}
    return summary, msgs, atts, meta


def test_channels_schemas_and_attachments(tmp_path):
    p = tmp_path / "run.mcap"
    with McapLogger(
        p, node="n1", profile_text="name: eda\n", config_text="loop: {rate_hz: 1000}\n", chunk_size=4096
    ) as log:
        assert log.offer(START)
        for i in range(200):
            assert log.offer(state(i))
            assert log.offer(loop(i))
        log.offer(event_record(0.2, "warning", "x", "sat", "saturated"))
        log.offer((99, "not a record"))
    c = log.counters
    assert c["written"] == 601 and c["durable"] == 601 and c["dropped"] == 0
    assert log.decoder.unknown == 1
    summary, msgs, atts, meta = read_all(p)
    assert summary.statistics.message_count == 601
    assert all(ch.message_encoding == "json" for ch in summary.channels.values())
    assert all(s.encoding == "jsonschema" for s in summary.schemas.values())
    assert {s.name for s in summary.schemas.values()} == {STATE, COMMAND, LOOP, "foxglove.Log"}
    for s in summary.schemas.values():
        doc = json.loads(s.data)
        assert doc["type"] == "object" and "properties" in doc
    topics = {ch.topic: ch for ch in summary.channels.values()}
    assert set(topics) == {"/grc/x/state", "/grc/x/command", "/grc/loop", "/grc/events"}
    assert topics["/grc/x/state"].metadata["zenoh_key"] == "grc/n1/x/state"
    assert all(ci.compression == "lz4" for ci in summary.chunk_indexes)
    assert len(summary.chunk_indexes) > 1
    assert atts == {"profile.yaml": b"name: eda\n", "config.yaml": b"loop: {rate_hz: 1000}\n"}
    assert meta["grc_hil"]["node"] == "n1" and meta["grc_hil"]["fsync"] == "chunk"
    st = [m for t, _, m, _ in msgs if t == "/grc/x/state"]
    assert [m["cycle"] for m in st] == list(range(200))
    assert st[3]["schema"] == STATE and st[3]["x"] == {"position": pytest.approx(0.3), "velocity": None}
    assert set(st[0]) >= set(SCHEMAS[STATE]["required"])
    ev = [m for t, _, m, _ in msgs if t == "/grc/events"]
    assert ev == [
        {
            "timestamp": ev[0]["timestamp"],
            "level": 3,
            "message": "saturated",
            "name": "n1/x",
            "file": "sat",
            "line": 0,
        }
    ]
    # log time: the loop's stamp plus the START record's offset
    lt = {(t, m.get("cycle")): ns for t, _, m, ns in msgs}
    assert lt[("/grc/x/state", 10)] == int((1.7e9 + 0.010) * 1e9)
    assert abs(lt[("/grc/loop", 10)] - lt[("/grc/x/state", 10)]) < 1_000_000


@pytest.mark.slow
def test_rotation_by_size_makes_self_contained_files(tmp_path):
    p = tmp_path / "rot.mcap"
    with McapLogger(p, node="n1", profile_text="p: 1\n", chunk_size=2048, rotate_bytes=8192) as log:
        log.offer(START)
        for i in range(1500):
            log.offer(state(i))
    assert log.counters["segments"] == len(log.paths) > 2
    assert log.paths[1] == segment_path(p, 1) == tmp_path / "rot.001.mcap"
    cycles = []
    for path in log.paths:
        summary, msgs, atts, _meta = read_all(path)
        assert atts == {"profile.yaml": b"p: 1\n"}
        assert {ch.topic for ch in summary.channels.values()} == {"/grc/x/state", "/grc/x/command"}
        cycles += [m["cycle"] for t, _, m, _ in msgs if t == "/grc/x/state"]
    assert cycles == list(range(1500))  # nothing lost or duplicated across segments


def test_rotation_by_time(tmp_path, monkeypatch):
    import grc_hil.telemetry.mcap as ml

    clock = [1000.0]
    monkeypatch.setattr(ml.time, "monotonic", lambda: clock[0])
    log = McapLogger(tmp_path / "t.mcap", rotate_seconds=10.0, start=False)
    log._handle([START])
    for i in range(30):
        log._handle([state(i)])
        clock[0] += 1.0
    log.close()
    assert len(log.paths) == 3
    total = sum(read_all(p)[0].statistics.message_count for p in log.paths)
    assert total == 2 * 30


def test_unwritable_directory_degrades_not_raises(tmp_path):
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    events = []
    log = McapLogger(blocker / "run.mcap", on_event=events.append)  # parent is a file: cannot open
    for i in range(100):
        log.offer(state(i))  # the loop keeps going
    log.close()
    c = log.counters
    assert c["state"] == "degraded" and c["errors"] == 1 and c["lost"] == 2 * 100 and c["written"] == 0
    assert events and events[0]["code"] == "mcap.open_failed" and events[0]["level"] == "error"
    assert str(blocker / "run.mcap") in events[0]["message"]
    with pytest.raises(InputError):
        McapLogger(blocker / "run.mcap", strict=True)


class FullDisk:
    """A file stream whose write() raises ENOSPC once `budget` bytes have been written."""

    def __init__(self, path, budget):
        self.f = open(path, "wb")
        self.budget = budget

    def write(self, b):
        if self.budget - len(b) < 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.budget -= len(b)
        return self.f.write(b)

    def flush(self):
        self.f.flush()

    def fileno(self):
        return self.f.fileno()

    def close(self):
        self.f.close()


def test_enospc_degrades_counts_and_keeps_completed_chunks(tmp_path):
    from grc_hil.telemetry.mcap import recover

    p = tmp_path / "full.mcap"
    events = []
    log = McapLogger(p, chunk_size=2048, opener=lambda path: FullDisk(path, 20_000), on_event=events.append)
    accepted = sum(log.offer(state(i)) for i in range(2000))
    log.close()
    n = 2 * 2000  # a state and a command message per record
    c = log.counters
    assert accepted == 2000  # the loop never saw the failure
    assert c["state"] == "degraded" and c["errors"] == 1
    assert [e["code"] for e in events] == ["mcap.write_failed"]
    assert "disk full" in events[0]["message"]
    assert 0 < c["durable"] < n
    assert c["durable"] + c["lost"] == n  # every message is either on disk or counted lost
    res = recover(p, tmp_path / "rec.mcap")
    assert res["messages"] == c["durable"]
    _summary, msgs, _, _ = read_all(tmp_path / "rec.mcap")
    assert [m["cycle"] for _, _, m, _ in msgs] == [i // 2 for i in range(c["durable"])]


def test_retry_resumes_in_a_new_segment(tmp_path, monkeypatch):
    import grc_hil.telemetry.mcap as ml

    clock = [0.0]
    monkeypatch.setattr(ml.time, "monotonic", lambda: clock[0])
    budgets = iter([6000, 10**9])
    log = McapLogger(
        tmp_path / "r.mcap",
        chunk_size=1024,
        retry_s=5.0,
        start=False,
        opener=lambda path: FullDisk(path, next(budgets)),
    )
    for i in range(300):
        log._handle([state(i)])
        clock[0] += 0.1
    log.close()
    total = 2 * 300
    assert [e["code"] for e in log.events] == ["mcap.write_failed", "mcap.resumed"]
    assert len(log.paths) == 2 and log.paths[1].name == "r.001.mcap"
    n = read_all(log.paths[1])[0].statistics.message_count
    c = log.counters
    assert n > 0 and c["errors"] == 1 and c["state"] == "closed"
    assert c["durable"] + c["lost"] == total + 1  # the mcap.resumed event is in the log too
    ev = [m for t, _, m, _ in read_all(log.paths[1])[1] if t == "/grc/events"]
    assert [e["file"] for e in ev] == ["mcap.resumed"]


def test_full_ring_drops_and_counts():
    log = McapLogger("/dev/null", ring_size=8, start=False)
    results = [log.offer(state(i)) for i in range(20)]
    assert results == [True] * 8 + [False] * 12
    assert log.counters["dropped"] == 12
    log.close()


def test_bad_settings_are_clear_errors(tmp_path):
    with pytest.raises(InputError, match="fsync"):
        McapLogger(tmp_path / "a.mcap", fsync="sometimes")
    with pytest.raises(InputError, match="rotate_bytes"):
        McapLogger(tmp_path / "a.mcap", chunk_size=4096, rotate_bytes=5000)


def test_topic_of():
    from grc_hil.telemetry.encoding import topic_of

    assert topic_of("state", "a") == "/grc/a/state"
    assert topic_of("loop") == "/grc/loop"
    assert topic_of("event") == "/grc/events"
    assert topic_of("x") is None
