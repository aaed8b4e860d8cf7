"""The loss budget through a lossy UDP relay: a master and an emulated slave talk through a
relay that drops each datagram with probability q (seeded), and the daemon's own bus check
(AxisSafety.check_bus with the default SafetyConfig) watches the master's health.

README ("Loss budget") and `python tools/loss_budget.py`: 0.5 % datagram loss runs for
minutes, 10 % faults an axis within a fraction of a second.
"""

from __future__ import annotations

import os
import random
import select
import socket
import threading

import pytest

from grc_hil.bus import drivers_dir
from grc_hil.bus.ecat import EcatUdpBus, EcatUdpSlave
from grc_hil.bus.image import load_image
from grc_hil.runtime.safety import AxisSafety, SafetyConfig

pytestmark = pytest.mark.slow


class LossyRelay:
    """master ⇄ relay ⇄ slave over UDP on 127.0.0.1, dropping datagrams at random."""

    def __init__(self, slave_addr, loss: float = 0.0, seed: int = 0):
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the master sends here
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the slave sees this one
        self.back.bind(("127.0.0.1", 0))
        self.slave = slave_addr
        self.loss = loss
        self.rng = random.Random(seed)
        self.master = None
        self.dropped = self.passed = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    @property
    def port(self) -> int:
        return self.front.getsockname()[1]

    def _drop(self) -> bool:
        if self.rng.random() < self.loss:
            self.dropped += 1
            return True
        self.passed += 1
        return False

    def _run(self):
        while not self._stop.is_set():
            r, _, _ = select.select([self.front, self.back], [], [], 0.01)
            for s in r:
                data, addr = s.recvfrom(2048)
                if s is self.front:
                    self.master = addr
                    if not self._drop():
                        self.back.sendto(data, self.slave)
                elif self.master is not None and not self._drop():
                    self.front.sendto(data, self.master)

    def close(self):
        self._stop.set()
        self._t.join(timeout=2)
        self.front.close()
        self.back.close()


def _run(loss: float, cycles: int, seed: int):
    img = load_image(os.path.join(drivers_dir(), "cia402_valve.yaml"))
    dev = EcatUdpSlave(img, port=0, watchdog_ms=2000)
    dev.start()
    relay = LossyRelay(dev.address, 0.0, seed)
    bus = EcatUdpBus(img, port=relay.port, timeout_ms=10)
    safety = AxisSafety("x", {}, SafetyConfig())
    try:
        bus.enable(timeout_s=10.0)
        relay.loss = loss
        lost0 = bus.health.lost_cycles
        safety.check_bus(bus.health, 0.0)
        for k in range(1, cycles + 1):
            bus.write({"valve": 0.5}, k * 1e-3)
            bus.read(k * 1e-3)
            f = safety.check_bus(bus.health, k * 1e-3)
            if f is not None:
                return k, f, bus.health.lost_cycles - lost0, relay
        return cycles, None, bus.health.lost_cycles - lost0, relay
    finally:
        bus.close()
        relay.close()
        dev.close()


def test_half_a_percent_datagram_loss_runs_on():
    k, fault, lost, relay = _run(0.005, 3000, seed=3)
    assert fault is None, (k, fault)
    assert relay.dropped > 0 and lost > 0  # the relay did drop, and the master counted it


def test_ten_percent_datagram_loss_faults_within_half_a_second():
    k, fault, lost, relay = _run(0.10, 3000, seed=3)
    assert fault is not None and fault.code in ("bus_errors", "lost_cycles"), fault
    assert k <= 500, k  # cycles of 1 ms
    assert relay.dropped > 0 and lost > 0
