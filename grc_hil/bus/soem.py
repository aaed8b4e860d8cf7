"""EtherCAT master on a real NIC through pysoem (SOEM), behind the same Bus interface.

The slave's PDO mapping is written from the same process image (``drivers/*.yaml``) the UDP
master uses (:func:`pdo_mapping_sdos`: 0x1C12/0x1C13 assignment of 0x1600/0x1A00), so the
bytes pysoem exchanges are decoded by the same codec. Needs ``pip install grc-hil[ethercat]``
and raw-socket rights (root or CAP_NET_RAW).
"""

from __future__ import annotations

import logging
import struct

from grc_hil.bus import cia402
from grc_hil.bus.base import Bus, Health, Sample
from grc_hil.bus.ecat import Cia402Master, MasterCodec, master_extra
from grc_hil.bus.image import ProcessImage
from grc_hil.errors import InputError

log = logging.getLogger(__name__)

RXPDO, TXPDO = 0x1600, 0x1A00
SM2_ASSIGN, SM3_ASSIGN = 0x1C12, 0x1C13


def _import_pysoem():
    try:
        import pysoem
    except ImportError:
        raise InputError("the pysoem bus needs the pysoem package: pip install grc-hil[ethercat]") from None
    return pysoem


def pdo_mapping_sdos(image: ProcessImage) -> list[tuple[int, int, bytes]]:
    """SDO writes (index, subindex, data) that map the image's objects into RxPDO 0x1600
    and TxPDO 0x1A00 and assign them to sync managers 2 and 3 (ETG.1020 procedure:
    clear the assignment, clear the PDO, write the entries, set the counts, re-assign)."""
    out: list[tuple[int, int, bytes]] = []
    for assign, pdo, entries in ((SM2_ASSIGN, RXPDO, image.outputs), (SM3_ASSIGN, TXPDO, image.inputs)):
        out.append((assign, 0, b"\x00"))
        out.append((pdo, 0, b"\x00"))
        for i, e in enumerate(entries, start=1):
            out.append((pdo, i, struct.pack("<I", (e.index << 16) | (e.subindex << 8) | e.bits)))
        out.append((pdo, 0, bytes([len(entries)])))
        out.append((assign, 1, struct.pack("<H", pdo)))
        out.append((assign, 0, b"\x01"))
    return out


class SoemBus(Cia402Master, Bus):
    """Master on a NIC: one slave (``slave`` index) carrying the image; CiA 402 sequencing."""

    def __init__(
        self,
        image: ProcessImage,
        ifname: str,
        *,
        slave: int = 0,
        timeout_ms: float = 2.0,
        auto_enable: bool = True,
        expected_wkc: int | None = None,
        master=None,
    ):
        pysoem = _import_pysoem() if master is None else None
        self.image = image
        self.ifname = ifname
        self.health = Health()
        self.health.extra.update(master_extra())
        self.seq = cia402.MasterSequencer(auto_enable=auto_enable)
        self._codec = MasterCodec(image, self.health, self.seq)
        self._timeout_us = int(float(timeout_ms) * 1000)
        self._last_commands: dict[str, float] = {}
        self._sent = False
        self._m = master if master is not None else pysoem.Master()
        try:
            if master is None:
                self._m.open(ifname)
                if self._m.config_init() <= slave:
                    raise InputError(f"pysoem {ifname}: no EtherCAT slave {slave} found")
            self._slave = self._m.slaves[slave]

            def setup(_pos=None):
                for index, sub, data in pdo_mapping_sdos(image):
                    self._slave.sdo_write(index, sub, data)

            self._slave.config_func = setup
            if master is None:
                self._m.config_map()
                self._op(pysoem)
        except InputError:
            self.close()
            raise
        except Exception as exc:  # pysoem raises its own error types and OSError
            self.close()
            raise InputError(f"pysoem {ifname}: cannot bring the bus up: {exc}") from None
        if expected_wkc is not None:
            self.expected_wkc = int(expected_wkc)
        else:
            self.expected_wkc = getattr(self._m, "expected_wkc", None) or image.expected_wkc

    def _op(self, pysoem) -> None:
        m = self._m
        if m.state_check(pysoem.SAFEOP_STATE, 50_000) != pysoem.SAFEOP_STATE:
            raise InputError(f"pysoem {self.ifname}: slaves did not reach SAFE-OP")
        m.state = pysoem.OP_STATE
        m.send_processdata()
        m.receive_processdata(self._timeout_us)
        m.write_state()
        for _ in range(40):
            m.send_processdata()
            m.receive_processdata(self._timeout_us)
            if m.state_check(pysoem.OP_STATE, 50_000) == pysoem.OP_STATE:
                return
        raise InputError(f"pysoem {self.ifname}: slaves did not reach OP")

    def write(self, commands: dict[str, float], now: float) -> None:
        if self._sent:
            self.health.lost_cycles += 1
        self._last_commands = commands
        try:
            self._slave.output = self._codec.outputs(commands)
            self._m.send_processdata()
            self.health.frames_out += 1
            self._sent = True
        except Exception:
            self.health.send_errors += 1
            self._sent = False

    def read(self, now: float) -> dict[str, Sample]:
        if not self._sent:
            self.write(self._last_commands, now)
        if self._sent:
            self._sent = False
            try:
                wkc = self._m.receive_processdata(self._timeout_us)
            except Exception:
                wkc = -1
            if wkc <= 0:
                self.health.lost_cycles += 1
            elif wkc != self.expected_wkc:
                self.health.wkc_errors += 1
            else:
                self.health.frames_in += 1
                data = bytes(self._slave.input)
                if len(data) != self.image.in_size:
                    self.health.decode_errors += 1
                else:
                    self._codec.inputs(data, 0, now)
        return dict(self._codec.samples)

    def describe(self) -> str:
        return f"pysoem {self.ifname}"

    def close(self) -> None:
        m = getattr(self, "_m", None)
        if m is not None:
            try:
                m.close()
            except Exception as exc:
                log.warning("m.close() failed: %s", exc)
            self._m = None


def open_soem(opts: dict, image: ProcessImage, source: str) -> SoemBus:
    _import_pysoem()
    ifname = opts.get("ifname")
    if not ifname:
        raise InputError(f"{source}: pysoem needs ifname=NIC (e.g. pysoem:ifname=eth0)")
    bus = SoemBus(
        image,
        str(ifname),
        slave=int(opts.get("slave", 0)),
        timeout_ms=float(opts.get("timeout_ms", 2.0)),
        auto_enable=bool(opts.get("auto_enable", True)),
        expected_wkc=opts.get("expected_wkc"),
    )
    return bus
