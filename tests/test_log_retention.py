"""MCAP retention: a log directory kept under a total size and/or age, oldest files first."""

from __future__ import annotations

import os
import time

import pytest
import yaml

from grc_hil.cli import main
from grc_hil.telemetry.retention import LogRetention

NOW = 1_800_000_000.0
DAY = 86400.0


def _file(d, name, size, age_days):
    p = d / name
    p.write_bytes(b"\0" * size)
    os.utime(p, (NOW - age_days * DAY, NOW - age_days * DAY))
    return p


def _left(d):
    return sorted(p.name for p in d.iterdir())


def test_size_limit_removes_the_oldest_first(tmp_path):
    for i, age in enumerate([5, 4, 3, 2, 1]):
        _file(tmp_path, f"r{i}.mcap", 1000, age)
    _file(tmp_path, "notes.txt", 10_000, 9)  # not a log: never counted, never removed
    keep = LogRetention(tmp_path, max_bytes=2500, clock=lambda: NOW)
    removed = keep.prune()
    assert [p.name for p in removed] == ["r0.mcap", "r1.mcap", "r2.mcap"]
    assert _left(tmp_path) == ["notes.txt", "r3.mcap", "r4.mcap"]
    assert keep.counters == {"removed": 3, "removed_bytes": 3000, "errors": 0}
    assert keep.prune() == []  # within the limit now


def test_age_limit_and_both_limits(tmp_path):
    for i, age in enumerate([40, 31, 29, 2]):
        _file(tmp_path, f"r{i}.mcap", 1000, age)
    LogRetention(tmp_path, max_age_s=30 * DAY, clock=lambda: NOW).prune()
    assert _left(tmp_path) == ["r2.mcap", "r3.mcap"]
    LogRetention(tmp_path, max_age_s=30 * DAY, max_bytes=1500, clock=lambda: NOW).prune()
    assert _left(tmp_path) == ["r3.mcap"]


def test_the_segment_being_written_is_never_removed(tmp_path):
    old = _file(tmp_path, "open.mcap", 5000, 100)
    _file(tmp_path, "done.mcap", 1000, 1)
    keep = LogRetention(tmp_path, max_bytes=100, max_age_s=DAY / 2, protect=lambda: [old], clock=lambda: NOW)
    keep.prune()
    assert _left(tmp_path) == ["open.mcap"]


def test_no_limits_remove_nothing(tmp_path):
    _file(tmp_path, "a.mcap", 10, 1000)
    assert LogRetention(tmp_path, clock=lambda: NOW).prune() == []
    with pytest.raises(ValueError):
        LogRetention(tmp_path, max_bytes=0)


def test_background_thread_prunes_while_running(tmp_path):
    keep = LogRetention(tmp_path, max_bytes=1500, interval_s=0.05).start()
    try:
        for i in range(4):
            (tmp_path / f"s{i}.mcap").write_bytes(b"\0" * 1000)
            t = time.time() - 100 + i
            os.utime(tmp_path / f"s{i}.mcap", (t, t))
        deadline = time.monotonic() + 5
        while len(_left(tmp_path)) > 1 and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        keep.close()
    assert _left(tmp_path) == ["s3.mcap"]


def _cfg(tmp_path, logging):
    path = tmp_path / "c.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "node": "n",
                "loop": {"rate_hz": 100, "spin_s": 0.0},
                "axes": [
                    {"name": "x", "profile": "pmsm_linear_eda", "bus": f"virtual:channel=ret{os.getpid()}"}
                ],
                "logging": logging,
            }
        )
    )
    return str(path)


def test_daemon_prunes_its_log_directory_at_start(tmp_path, capsys):
    logs = tmp_path / "logs"
    logs.mkdir()
    for i in range(3):
        p = logs / f"old{i}.mcap"
        p.write_bytes(b"\0" * 400_000)
        t = time.time() - (40 - i) * DAY
        os.utime(p, (t, t))
    recent = logs / "recent.mcap"
    recent.write_bytes(b"\0" * 400_000)
    cfg = _cfg(tmp_path, {"mcap": str(logs), "max_total_mb": 0.3, "max_age_days": 30})
    assert main(["run", cfg, "--duration", "0.3"]) == 0
    err = capsys.readouterr().err
    left = _left(logs)
    assert not any(n.startswith("old") for n in left), left  # older than 30 days
    assert "recent.mcap" not in left  # the new run's log is being written: the next oldest went
    assert len(left) == 1 and left[0].startswith("n-")
    assert "log retention: removed" in err


@pytest.mark.parametrize(
    "logging,msg",
    [
        ({"mcap": "x.mcap", "max_total_mb": 10}, "retention needs logging.mcap to be a directory"),
        ({"mcap": "d", "max_age_days": 0}, "expected a number > 0"),
        ({"mcap": "d", "max_total_mb": "lots"}, "expected a number > 0"),
    ],
)
def test_bad_retention_settings_are_one_line(tmp_path, capsys, logging, msg):
    assert main(["run", _cfg(tmp_path, logging), "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert msg in err and len(err.strip().splitlines()) == 1
