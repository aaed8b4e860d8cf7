"""MCAP logger: layout Foxglove reads, attachments, rotation, degradation on disk trouble."""

from __future__ import annotations

import errno
import json
import math

import pytest
from mcap.reader import make_reader

from grc_hil.errors import InputError
from grc_hil.telemetry.mcap import McapLogger, segment_path, topic_of
from grc_hil.telemetry.zenoh import COMMAND, LOOP, SCHEMAS, STATE


def state(i, axis="x"):
    return {
        "kind": "state",
        "node": "n1",
        "axis": axis,
        "t": i * 1e-3,
        "wall": 1.7e9 + i * 1e-3,
        "cycle": i,
        "mode": "RUNNING",
        "x": [0.1 * i, float("nan")],
        "x_d": [0.0, 0.0],
        "e": [0.1 * i, 0.0],
        "z": [0.0, 0.0],
        "chi_hat": [0.5],
        "u": [1.0, 2.0],
        "u_sat": [1.0, 1.5],
        "saturated": [False, True],
        "state_names": ["position", "velocity"],
        "units": ["m", "m/s"],
    }


def command(i, axis="x"):
    return {
        "kind": "command",
        "axis": axis,
        "t": i * 1e-3,
        "cycle": i,
        "commands": {"voltage": 1.5},
        "limits": {"voltage": [-24.0, 24.0]},
        "saturated": {"voltage": False},
    }


def loop(i):
    return {
        "kind": "loop",
        "t": i * 1e-3,
        "cycle": i,
        "read_us": 1.0,
        "update_us": 2.0,
        "write_us": 1.0,
        "publish_us": 0.5,
        "total_us": 4.5,
        "wake_us": 30.0,
        "overruns": 0,
        "missed": 0,
        "drops": {},
    }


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
        for i in range(200):
            assert log.offer(state(i))
            assert log.offer(command(i))
            assert log.offer(loop(i))
        log.offer(
            {
                "kind": "event",
                "t": 0.2,
                "level": "warning",
                "axis": "x",
                "message": "saturated",
                "code": "sat",
            }
        )
        log.offer({"kind": "unknown"})
    c = log.counters
    assert c["written"] == 601 and c["durable"] == 601 and c["dropped"] == 0 and c["ignored"] == 1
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
    assert st[3]["schema"] == STATE and st[3]["x"][1] is None  # NaN -> null, valid JSON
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
    # log time follows `wall`; records without wall get t + the last offset
    lt = {(t, m.get("cycle")): ns for t, _, m, ns in msgs}
    assert lt[("/grc/x/state", 10)] == int((1.7e9 + 0.010) * 1e9)
    assert abs(lt[("/grc/loop", 10)] - lt[("/grc/x/state", 10)]) < 1_000_000


def test_rotation_by_size_makes_self_contained_files(tmp_path):
    p = tmp_path / "rot.mcap"
    with McapLogger(p, node="n1", profile_text="p: 1\n", chunk_size=2048, rotate_bytes=8192) as log:
        for i in range(1500):
            log.offer(state(i))
            log.offer(command(i))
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
    for i in range(30):
        log._handle([state(i)])
        clock[0] += 1.0
    log.close()
    assert len(log.paths) == 3
    total = sum(read_all(p)[0].statistics.message_count for p in log.paths)
    assert total == 30


def test_unwritable_directory_degrades_not_raises(tmp_path):
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    events = []
    log = McapLogger(blocker / "run.mcap", on_event=events.append)  # parent is a file: cannot open
    for i in range(100):
        log.offer(state(i))  # the loop keeps going
    log.close()
    c = log.counters
    assert c["state"] == "degraded" and c["errors"] == 1 and c["lost"] == 100 and c["written"] == 0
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
    c = log.counters
    assert accepted == 2000  # the loop never saw the failure
    assert c["state"] == "degraded" and c["errors"] == 1
    assert [e["code"] for e in events] == ["mcap.write_failed"]
    assert "disk full" in events[0]["message"]
    assert 0 < c["durable"] < 2000
    assert c["durable"] + c["lost"] == 2000  # every record is either on disk or counted lost
    res = recover(p, tmp_path / "rec.mcap")
    assert res["messages"] == c["durable"]
    _summary, msgs, _, _ = read_all(tmp_path / "rec.mcap")
    assert [m["cycle"] for _, _, m, _ in msgs] == list(range(c["durable"]))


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
    assert [e["code"] for e in log.events] == ["mcap.write_failed", "mcap.resumed"]
    assert len(log.paths) == 2 and log.paths[1].name == "r.001.mcap"
    n = read_all(log.paths[1])[0].statistics.message_count
    c = log.counters
    assert n > 0 and c["errors"] == 1 and c["state"] == "closed"
    assert c["durable"] + c["lost"] == 300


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
    assert topic_of({"kind": "state", "axis": "a"}) == "/grc/a/state"
    assert topic_of({"kind": "loop"}) == "/grc/loop"
    assert topic_of({"kind": "event"}) == "/grc/events"
    assert topic_of({"kind": "x"}) is None
    assert math.isnan(float("nan"))
