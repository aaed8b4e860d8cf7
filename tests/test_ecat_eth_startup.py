"""An EtherCAT master that comes up before its slaves: SOEM's scan of the segment is
repeated until the state timeout, so slaves that answer late (power-up, an emulator still
starting) are found; a segment that stays silent is one clear error naming the time."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import pytest
from vethrig import ROOT, in_netns, needs_veth, veth_pair

from grc_hil.errors import BusOpenError

pytest.importorskip("pysoem")

CLI = [sys.executable, "-m", "grc_hil.cli"]


@needs_veth
@pytest.mark.slow
def test_the_master_scans_again_until_a_late_slave_answers():
    from grc_hil.bus.soem import SoemSegment

    with veth_pair() as (master, slave, ns):
        got: dict = {}

        def bring_up():
            try:
                got["segment"] = SoemSegment(master, state_timeout_ms=20000)
            except BusOpenError as exc:
                got["error"] = exc

        t = threading.Thread(target=bring_up, daemon=True)
        t.start()
        time.sleep(1.0)  # the master's first scans meet a silent segment
        emu = subprocess.Popen(
            in_netns(
                ns,
                CLI
                + ["emulate", "pmsm_linear_eda", "--bus", f"ecat-eth:ifname={slave}", "--duration", "120"],
            ),
            cwd=ROOT,
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            assert emu.stdout.readline().startswith("emulating"), "emulator did not start"
            t.join(timeout=90)
            assert not t.is_alive(), "the scan did not end"
            assert "error" not in got, got.get("error")
            seg = got["segment"]
            try:
                assert seg.slave_count == 1
            finally:
                seg.close()
        finally:
            emu.terminate()
            emu.wait(timeout=10)


@needs_veth
@pytest.mark.slow
def test_a_silent_segment_is_one_error_after_the_state_timeout():
    from grc_hil.bus.soem import SoemSegment

    with veth_pair() as (master, _slave, _ns):
        with pytest.raises(
            BusOpenError, match=r"no EtherCAT slave found on the segment \(scanned for 0.5 s\)"
        ):
            SoemSegment(master, state_timeout_ms=500)
