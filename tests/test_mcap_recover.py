"""A real SIGKILL mid-run, then `grc-hil recover`: at most the chunk in flight is lost."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap

import pytest
from mcap.reader import make_reader

from grc_hil.cli import main

WRITER = textwrap.dedent("""
    import sys, time
    from grc_hil.runtime.records import axis_record
    from grc_hil.telemetry.mcap import McapLogger
    log = McapLogger(sys.argv[1], node="killme", profile_text="name: victim\\n", chunk_size=4096,
                     fsync="chunk", flush_interval_s=60.0)
    i = 0
    deadline = time.monotonic() + 60  # stops by itself if nobody kills it
    while time.monotonic() < deadline:
        for _ in range(50):
            log.offer(axis_record(i, 1.7e9 + i * 1e-3, x=[i * 1e-3, 0.0], ref=[0.0, 0.0, 0.0], u=[0.0]))
            i += 1
        time.sleep(0.002)
        print("durable", log.counters["durable"], "offered", i, "dropped", log.counters["dropped"], flush=True)
""")


@pytest.fixture
def killed_log(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    durable = 0
    try:
        for line in proc.stdout:
            parts = line.split()
            durable = int(parts[1])
            assert int(parts[5]) == 0  # the ring never overflowed, so messages are contiguous
            if durable >= 3000:
                os.kill(proc.pid, signal.SIGKILL)
                break
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    return path, durable


@pytest.mark.slow  # a writer process killed with SIGKILL
def test_recover_after_sigkill(killed_log, tmp_path, capsys):
    path, durable = killed_log
    with open(path, "rb") as f:  # the killed file has no summary or footer
        with pytest.raises(Exception):
            _ = make_reader(f).get_summary().statistics.message_count
    out = tmp_path / "fixed.mcap"
    assert main(["recover", str(path), "-o", str(out), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["truncated"] or not res["complete"]
    assert res["messages"] >= durable
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == res["messages"]
        cycles = [
            json.loads(m.data)["cycle"] for _, ch, m in reader.iter_messages() if ch.topic.endswith("/state")
        ]
        atts = {a.name: a.data for a in reader.iter_attachments()}
        meta = [m.name for m in reader.iter_metadata()]
    assert cycles == list(range(len(cycles)))  # a clean prefix: only the chunk in flight is gone
    assert atts == {"profile.yaml": b"name: victim\n"} and meta == ["grc_hil"]
    with open(out, "rb") as f:  # the footer points at the summary
        f.seek(-8, os.SEEK_END)
        assert f.read() == b"\x89MCAP0\r\n"


def test_recover_rejects_non_mcap(tmp_path, capsys):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"hello world, not mcap")
    assert main(["recover", str(bad)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    assert main(["recover", str(tmp_path / "missing.mcap")]) == 2
