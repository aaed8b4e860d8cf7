"""EtherCAT master on a real NIC through pysoem (SOEM), behind the same Bus interface.

The slave's PDO mapping is written from the same process image (``drivers/*.yaml``) the UDP
master uses (:func:`pdo_mapping_sdos`: 0x1C12/0x1C13 assignment of 0x1600/0x1A00), so the
bytes pysoem exchanges are decoded by the same codec. Needs ``pip install grc-hil[ethercat]``
and raw-socket rights (root or CAP_NET_RAW).
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Mapping

from grc_hil.bus import cia402
from grc_hil.bus.base import Bus, Health, Sample
from grc_hil.bus.ecat import Cia402Master, MasterCodec, master_extra
from grc_hil.bus.esc.esc import al_status_text
from grc_hil.bus.image import ProcessImage
from grc_hil.errors import BusOpenError, ConfigError, InputError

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


#: AL states (ETG.1000.6) as SOEM reports them in ``slave.state``
_AL_NAMES = {0: "NONE", 1: "INIT", 2: "PRE-OP", 3: "BOOT", 4: "SAFE-OP", 8: "OP"}
_AL_ERROR = 0x10
_AL_OP, _AL_SAFEOP = 0x08, 0x04


def al_state_text(state: int) -> str:
    return _AL_NAMES.get(state & 0x0F, f"{state & 0x0F:#x}") + (" + ERROR" if state & _AL_ERROR else "")


class SoemBus(Cia402Master, Bus):
    """Master on a NIC: one slave (``slave`` index) carrying the image; CiA 402 sequencing.

    Startup: ``config_init`` (the slaves' identity from their SII, checked against the
    device description the ESI is generated from, when one is given), the PDO mapping
    through SDOs in the PRE-OP -> SAFE-OP hook, ``config_map``, optionally ``config_dc``,
    SAFE-OP -> OP. Each cycle: ``write`` sends the process data, ``read`` receives it and
    checks the working counter: no frame is a lost cycle, a wrong count a WKC error (both
    bus errors of the safety budget). On either, the slaves' AL states are read, in the
    manner of SOEM's ecatcheck: a slave out of OP puts its AL state and AL status code into
    ``health.extra['drive_fault']`` (the fault text), and is brought back (an error
    acknowledged, SAFE-OP -> OP, a lost slave recovered and reconfigured); the axis stays
    faulted until a reset, which also resets the drive (CiA 402 fault reset).
    """

    #: cycles between two AL state checks while the working counter stays wrong
    CHECK_EVERY = 100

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
        identity: tuple[int, int] | None = None,
        dc: bool = False,
        state_timeout_ms: float = 2000.0,
    ):
        pysoem = _import_pysoem() if master is None else None
        self.image = image
        self.ifname = ifname
        self.health = Health()
        self.health.extra.update(master_extra())
        self.health.extra.update(al_state="unknown", al_status_code=0, al_checks=0, recoveries=0)
        self.seq = cia402.MasterSequencer(auto_enable=auto_enable)
        self._codec = MasterCodec(image, self.health, self.seq)
        self._timeout_us = int(float(timeout_ms) * 1000)
        self._state_us = int(float(state_timeout_ms) * 1000)
        self._last_commands: Mapping[str, float] = {}
        self._sent = False
        self._index = slave
        self._cycles = 0
        self._next_check = 0
        self._m = master if master is not None else pysoem.Master()
        try:
            if master is None:
                t = pysoem.settings.timeouts
                # configuration frames and mailboxes: at least the state timeout's tenth
                t.ret = max(t.ret, self._state_us // 100)
                t.safe = max(t.safe, self._state_us // 40)
                t.eeprom = max(t.eeprom, self._state_us // 40)
                t.tx_mailbox = max(t.tx_mailbox, self._state_us // 10)
                t.rx_mailbox = max(t.rx_mailbox, self._state_us // 4)
                t.state = max(t.state, self._state_us)
                self._m.open(ifname)
                found = self._m.config_init()
                if found <= slave:
                    raise BusOpenError(
                        f"soem {ifname}: no EtherCAT slave {slave + 1} found ({max(found, 0)} on the segment)"
                    )
            self._slave = self._m.slaves[slave]
            if identity is not None and (self._slave.man, self._slave.id) != identity:
                raise BusOpenError(
                    f"soem {ifname}: slave {slave + 1} is vendor {self._slave.man:#010x} product "
                    f"{self._slave.id:#010x}, the device description (and its ESI) says vendor "
                    f"{identity[0]:#010x} product {identity[1]:#010x}"
                )

            def setup(_pos=None):
                for index, sub, data in pdo_mapping_sdos(image):
                    self._slave.sdo_write(index, sub, data)

            self._slave.config_func = setup
            if master is None:
                self._m.config_map()
                if len(self._slave.input) != image.in_size or len(self._slave.output) != image.out_size:
                    raise BusOpenError(
                        f"soem {ifname}: slave {slave + 1} maps {len(self._slave.output)} output and "
                        f"{len(self._slave.input)} input bytes, the image {image.out_size} and {image.in_size}"
                    )
                if dc:
                    self._m.config_dc()
                self._op(pysoem)
        except InputError:
            self.close()
            raise
        except Exception as exc:  # pysoem raises its own error types and OSError
            self.close()
            raise BusOpenError(f"soem {ifname}: cannot bring the bus up: {exc}") from None
        if expected_wkc is not None:
            self.expected_wkc = int(expected_wkc)
        else:
            self.expected_wkc = self._m.expected_wkc or image.expected_wkc
        self.health.extra["al_state"] = "OP" if master is None else "unknown"

    def _op(self, pysoem) -> None:
        m = self._m
        if m.state_check(pysoem.SAFEOP_STATE, self._state_us) != pysoem.SAFEOP_STATE:
            raise BusOpenError(f"soem {self.ifname}: slaves did not reach SAFE-OP ({self._states()})")
        m.state = pysoem.OP_STATE
        m.send_processdata()
        m.receive_processdata(self._timeout_us)
        m.write_state()
        for _ in range(200):
            m.send_processdata()
            m.receive_processdata(self._timeout_us)
            if m.state_check(pysoem.OP_STATE, 10_000) == pysoem.OP_STATE:
                return
        raise BusOpenError(f"soem {self.ifname}: slaves did not reach OP ({self._states()})")

    def _states(self) -> str:
        self._m.read_state()
        return ", ".join(
            f"slave {i + 1} {al_state_text(s.state)} AL status code {s.al_status:#06x}"
            for i, s in enumerate(self._m.slaves)
        )

    def write(self, commands: Mapping[str, float], now: float) -> None:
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

    def read(self, now: float) -> Mapping[str, Sample]:
        if not self._sent:
            self.write(self._last_commands, now)
        if self._sent:
            self._sent = False
            self._cycles += 1
            try:
                wkc = self._m.receive_processdata(self._timeout_us)
            except Exception:
                wkc = -1
            if wkc == self.expected_wkc:
                self.health.frames_in += 1
                data = bytes(self._slave.input)
                if len(data) != self.image.in_size:
                    self.health.decode_errors += 1
                else:
                    self._codec.inputs(data, 0, now)
            else:
                if wkc <= 0:
                    self.health.lost_cycles += 1
                else:
                    self.health.wkc_errors += 1
                if self._cycles >= self._next_check:
                    self._next_check = self._cycles + self.CHECK_EVERY
                    self.check_slaves()
        return self._codec.samples

    def check_slaves(self) -> None:
        """ecatcheck: read the AL states; report and bring back the slaves out of OP."""
        x = self.health.extra
        x["al_checks"] += 1
        try:
            self._m.read_state()
        except Exception as exc:
            x["drive_fault"] = f"AL states unreadable: {exc}"
            return
        for i, s in enumerate(self._m.slaves):
            st = s.state
            if st == _AL_OP:
                continue
            if st == 0:
                text = f"slave {i + 1} lost (no answer to the AL status read)"
            else:
                code = s.al_status
                text = f"slave {i + 1} in {al_state_text(st)}, AL status code {code:#06x} ({al_status_text(code)})"
                if i == self._index:
                    x["al_status_code"] = code
            log.warning("soem %s: %s", self.ifname, text)
            if i == self._index:
                x["al_state"] = al_state_text(st) if st else "lost"
                x["drive_fault"] = text
            self._recover(s, st)

    def _recover(self, s, st: int) -> None:
        try:
            if st == _AL_SAFEOP | _AL_ERROR:
                s.state = _AL_SAFEOP | _AL_ERROR  # acknowledge the error
                s.write_state()
            elif st == _AL_SAFEOP:
                s.state = _AL_OP
                s.write_state()
            elif st == 0:
                if s.recover(self._state_us // 1000):
                    self.health.extra["recoveries"] += 1
            elif s.reconfig(self._state_us // 1000):
                self.health.extra["recoveries"] += 1
        except Exception as exc:
            log.warning("soem %s: recovery failed: %s", self.ifname, exc)

    def describe(self) -> str:
        return f"soem {self.ifname} slave {self._index + 1}"

    def close(self) -> None:
        m = getattr(self, "_m", None)
        if m is not None:
            try:
                m.close()
            except Exception as exc:
                log.warning("m.close() failed: %s", exc)
            self._m = None


def open_soem(opts: dict, image: ProcessImage, source: str, kind=None) -> SoemBus:
    _import_pysoem()
    ifname = opts.get("ifname")
    if not ifname:
        raise InputError(f"{source}: soem needs ifname=NIC (e.g. soem:ifname=eth0)")
    slave = opts.get("slave", 1)
    if isinstance(slave, bool) or not isinstance(slave, int) or slave < 1:
        raise InputError(f"{source}: slave must be a position >= 1 on the segment, got {slave!r}")
    identity = None
    if isinstance(kind, str):
        from grc_hil.bus.esc.device import description_for

        try:
            d = description_for(kind)
            identity = (d.vendor_id, d.product_code)
        except ConfigError:
            identity = None  # a device without an ESI here: no identity check
    bus = SoemBus(
        image,
        str(ifname),
        slave=slave - 1,
        timeout_ms=float(opts.get("timeout_ms", 2.0)),
        auto_enable=bool(opts.get("auto_enable", True)),
        expected_wkc=opts.get("expected_wkc"),
        identity=identity,
        dc=bool(opts.get("dc", False)),
        state_timeout_ms=float(opts.get("state_timeout_ms", 2000.0)),
    )
    return bus
