"""SIGTERM/SIGINT on a real process running the loop: exit 0, the safe command is the last
thing written, every accepted record reached the sink's file, STOPPING=1 sent."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent('''
    import json, sys
    from grc_hil.bus.base import Bus, Health, Sample
    from grc_hil.runtime.axis import AxisPorts
    from grc_hil.runtime.loop import Loop, LoopConfig, install_signal_handlers
    from grc_hil.runtime.handoff import RingSink
    from grc_hil.runtime.records import AXIS, EVENT, KIND, LOOP, TIMING
    from grc_hil.runtime.sdnotify import Notifier

    writes_path, records_path = sys.argv[1], sys.argv[2]

    class FileBus(Bus):
        """Sensors always fresh; every write appended to a file (what the drive received)."""
        def __init__(self):
            self.health = Health()
            self.f = open(writes_path, "a", buffering=1)
        def read(self, now):
            return {"position": Sample(0.0, now), "velocity": Sample(0.0, now)}
        def write(self, commands, now):
            self.f.write(json.dumps(commands) + "\\n")

    class Ctl:
        def update(self, x, ref):
            return [7.0]
        def reset(self):
            pass

    class FileSink(RingSink):
        """The daemon's gated consumer; one JSON line per record."""
        def __init__(self):
            super().__init__(1 << 16, name="file", mode="gated")
            self.out = open(records_path, "w")
            self._start_thread()
        def _handle(self, batch):
            for r in batch:
                d = {"kind": KIND[r[0]]}
                if r[0] in (AXIS, LOOP):
                    d["k"] = r[1]
                elif r[0] == EVENT:
                    d["text"] = r[5]
                elif r[0] == TIMING:
                    d["cycles"], d["states"] = r[3]["cycles"], dict(r[4])
                self.out.write(json.dumps(d) + "\\n")
        def _finish(self):
            self.out.close()
        def close(self):
            self._join(timeout=None)

    sink = FileSink()
    axis = AxisPorts(name="a", bus=FileBus(), state=lambda s: [s["position"].value],
                     controller=Ctl(), reference=lambda t: (0.0, 0.0, 0.0),
                     commands=["voltage"], u_min=[-10.0], u_max=[10.0],
                     safe={"voltage": 0.25}, max_age={"position": 0.5, "velocity": 0.5})
    n = [0]
    def announce(_):
        n[0] += 1
        if n[0] == 50:
            print("running", flush=True)
    loop = Loop([axis], LoopConfig(rate_hz=500.0, spin_s=0.0), sinks=[sink],
                notifier=Notifier(), idle_hooks=[announce])
    install_signal_handlers(loop)
    sys.exit(loop.run())
''')


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_stops_cleanly(tmp_path, sig):
    script = tmp_path / "loop_script.py"
    script.write_text(SCRIPT)
    writes, records = tmp_path / "writes.jsonl", tmp_path / "records.jsonl"
    ns = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    ns.bind(str(tmp_path / "notify"))
    env = dict(os.environ, NOTIFY_SOCKET=str(tmp_path / "notify"))
    p = subprocess.Popen(
        [sys.executable, str(script), str(writes), str(records)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        line = p.stdout.readline()
        assert line.strip() == "running", p.stderr.read()
        p.send_signal(sig)
        rc = p.wait(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    err = p.stderr.read()
    assert rc == 0, err
    assert "Traceback" not in err
    cmds = [json.loads(x) for x in writes.read_text().splitlines()]
    assert len(cmds) >= 50
    assert {"voltage": 7.0} in cmds  # it was running
    assert cmds[-1] == {"voltage": 0.25}  # safe command last
    recs = [json.loads(x) for x in records.read_text().splitlines()]
    ks = [r["k"] for r in recs if r["kind"] == "loop"]
    # flushed, nothing lost: one record per executed cycle (k may skip after an overrun)
    assert recs[-1]["kind"] == "timing"
    assert len(ks) == recs[-1]["cycles"] >= 50
    assert [r["k"] for r in recs if r["kind"] == "axis"] == ks
    assert ks == sorted(set(ks))
    assert recs[-1]["states"] == {"a": "STOPPING"}
    assert any(r["kind"] == "event" and signal.Signals(sig).name in r["text"] for r in recs)
    ns.setblocking(False)
    got = []
    try:
        while True:
            got.append(ns.recv(65536).decode())
    except BlockingIOError:
        pass
    ns.close()
    assert any(m.startswith("STOPPING=1") for m in got)
