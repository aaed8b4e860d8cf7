"""Several machines: a Zenoh router, two daemon-like publishers as clients, one observer."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import zenoh
from rig import free_port

from grc_hil.telemetry.zenoh import query_status, zenoh_config_text

ROUTER = Path(__file__).resolve().parents[1] / "tools" / "zenoh" / "router.py"

PUBLISHER = textwrap.dedent("""
    import sys, time
    from grc_hil.runtime.records import AxisInfo, axis_record, loop_record, start_record
    from grc_hil.telemetry.zenoh import ZenohTelemetry, zenoh_config_text
    node, ep = sys.argv[1], sys.argv[2]
    tel = ZenohTelemetry(node, zenoh_config_text("client", connect=[ep]),
                         status=lambda: {"profile": "profile-" + node, "state": "RUNNING", "faults": []}).start()
    print("ready", flush=True)
    end = time.monotonic() + 30  # stops by itself
    i = 0
    ax = AxisInfo("ax", ("voltage",), (-1.0,), (1.0,), state_names=("position",), units=("m",), desired=("ref",))
    tel.offer(start_record([ax], node=node, rate_hz=100.0, wall_offset=time.time() - time.monotonic()))
    while time.monotonic() < end:
        tel.offer(axis_record(i, time.monotonic(), x=[float(i)], ref=[0.0, 0.0, 0.0], u=[0.0]))
        tel.offer(loop_record(i, time.monotonic(), total=10e-6))
        i += 1
        time.sleep(0.01)
    tel.close()
""")


def spawn(args):
    return subprocess.Popen(
        [sys.executable, *args], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )


def wait_ready(proc, timeout=20.0):
    import select

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        r, _, _ = select.select([proc.stdout], [], [], 0.2)
        if r and proc.stdout.readline().strip() == "ready":
            return
        assert proc.poll() is None, "process exited early"
    raise AssertionError("process did not become ready")


@pytest.fixture
def plant():
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    procs = []
    try:
        router = spawn([str(ROUTER), zenoh_config_text("router", listen=[ep]), "--seconds", "60"])
        procs.append(router)
        wait_ready(router)
        for node in ("pc1", "pc2"):
            p = spawn(["-c", PUBLISHER, node, ep])
            procs.append(p)
            wait_ready(p)
        yield ep, procs
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)


@pytest.mark.slow
def test_observer_sees_both_nodes_through_the_router(plant):
    ep, procs = plant
    obs = zenoh.open(zenoh.Config.from_json5(zenoh_config_text("client", connect=[ep])))
    try:
        seen: dict[str, set] = {}
        counts: dict[str, int] = {}

        def cb(s):
            key = str(s.key_expr)
            node = key.split("/")[1]
            msg = json.loads(s.payload.to_bytes())
            assert msg["node"] == node
            seen.setdefault(node, set()).add(key)
            counts[key] = counts.get(key, 0) + 1

        sub = obs.declare_subscriber("grc/**", cb)
        want = {"pc1": {"grc/pc1/ax/state", "grc/pc1/loop"}, "pc2": {"grc/pc2/ax/state", "grc/pc2/loop"}}
        end = time.monotonic() + 20
        while time.monotonic() < end and not all(want[n] <= seen.get(n, set()) for n in want):
            time.sleep(0.05)
        assert all(want[n] <= seen.get(n, set()) for n in want), seen
        status = {}
        end = time.monotonic() + 10
        while time.monotonic() < end and set(status) != {"pc1", "pc2"}:
            status = query_status(obs, "*", timeout=2.0)
        assert set(status) == {"pc1", "pc2"}
        assert status["pc1"]["profile"] == "profile-pc1" and status["pc2"]["profile"] == "profile-pc2"
        assert all(
            s["schema"] == "grc_hil.status/1" and s["telemetry"]["dropped"] == 0 for s in status.values()
        )
        alive = sorted(str(r.ok.key_expr) for r in obs.liveliness().get("grc/*/alive") if r.ok)
        assert alive == ["grc/pc1/alive", "grc/pc2/alive"]
        procs[1].kill()  # pc1 dies: its token goes away, pc2's stays
        procs[1].wait(timeout=10)
        end = time.monotonic() + 15
        while time.monotonic() < end and len(alive) != 1:
            time.sleep(0.1)
            alive = sorted(str(r.ok.key_expr) for r in obs.liveliness().get("grc/*/alive") if r.ok)
        assert alive == ["grc/pc2/alive"]
        sub.undeclare()
    finally:
        obs.close()
