"""Progress with an ETA for reproduce, tune and bench: on stderr, on a terminal or when asked
with --progress; stdout keeps exactly one JSON object with --json."""

from __future__ import annotations

import io
import json
import os
import re
import subprocess
import sys

import pytest

from grc_hil.analysis.progress import Progress

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LINE = re.compile(r"^(\w+): \[[# ]{20}\] +(\d+)%  ([\d.]+)/([\d.]+) .*elapsed \d+:\d\d  ETA (\d+:\d\d|\?)")


def test_eta_from_the_rate_so_far(monkeypatch):
    now = [0.0]
    monkeypatch.setattr("grc_hil.analysis.progress.time.monotonic", lambda: now[0])
    buf = io.StringIO()
    p = Progress(40, "x", stream=buf, live=False, every_s=0)
    now[0] = 10.0
    p.advance(10)  # 10 of 40 in 10 s: 30 s to go
    assert "25%  10/40  elapsed 0:10  ETA 0:30" in buf.getvalue()
    now[0] = 20.0
    p.advance(10)  # 20 of 40 in 20 s
    assert "50%  20/40  elapsed 0:20  ETA 0:20" in buf.getvalue().splitlines()[-1]


def test_off_when_not_asked_and_not_a_terminal():
    buf = io.StringIO()
    p = Progress(3, "x", stream=buf, enabled=False)
    p.advance(1)
    p.close()
    assert buf.getvalue() == ""


def _run(args, timeout=300):
    env = {**os.environ, "PYTHONPATH": ROOT}
    return subprocess.run(
        [sys.executable, "-m", "grc_hil.cli", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


def _progress_lines(err: str, label: str) -> list[re.Match]:
    found = [m for m in map(LINE.match, err.splitlines()) if m and m.group(1) == label]
    assert found, err
    assert found[-1].group(2) == "100" and found[-1].group(3) == found[-1].group(4), err
    return found


@pytest.mark.slow
def test_reproduce_shows_progress_on_stderr_and_json_alone_on_stdout(tmp_path):
    r = _run(["reproduce", "--quick", "--only", "exp1", "--out", str(tmp_path), "--json", "--progress"])
    assert r.returncode == 0, r.stderr
    json.loads(r.stdout)  # one object, nothing else
    lines = _progress_lines(r.stderr, "reproduce")
    assert len(lines) >= 2 and "s simulated" in r.stderr
    assert any(m.group(5) != "?" for m in lines[1:])  # an ETA once something is done
    quiet = _run(["reproduce", "--quick", "--only", "exp1", "--seeds", "1", "--out", str(tmp_path), "--json"])
    assert quiet.returncode == 0 and "reproduce: [" not in quiet.stderr  # not a terminal, not asked


@pytest.mark.slow
def test_bench_and_tune_show_progress(tmp_path):
    r = _run(["bench", "--quick", "--only", "core", "--json", "--progress"])
    assert r.returncode == 0, r.stderr
    json.loads(r.stdout)
    assert len(_progress_lines(r.stderr, "bench")) >= 2
    r = _run(["tune", "pda_cylinder", "--controller", "pid", "--budget", "3", "--json", "--progress"])
    assert r.returncode == 0, r.stderr
    json.loads(r.stdout)
    assert "evaluations" in _progress_lines(r.stderr, "tune")[-1].group(0)
