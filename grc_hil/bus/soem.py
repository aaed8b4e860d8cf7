"""EtherCAT master on a real NIC through pysoem (SOEM), behind the same Bus interface.

One master per network interface, as on a real EtherCAT segment: every ``soem:`` bus that
names the same ``ifname`` is a view (:class:`SoemBus`, one axis, ``slave=N``, the 1-based
position on the segment) of one :class:`SoemSegment`, opened by the first of them. The
segment maps every slave into one process image and exchanges it in ONE process-data frame
per loop cycle: the frame is sent once every view has written its outputs (the loop's write
stage), and received on the first read of the next cycle; the other views of that cycle
take their inputs from the same frame. The expected working counter is the segment's
(summed over its slaves).

The slave's PDO mapping is written from the same process image (``drivers/*.yaml``) the UDP
master uses (:func:`pdo_mapping_sdos`: 0x1C12/0x1C13 assignment of 0x1600/0x1A00), so the
bytes pysoem exchanges are decoded by the same codec. Needs ``pip install grc-hil[ethercat]``
and raw-socket rights (root or CAP_NET_RAW).
"""

from __future__ import annotations

import logging
import struct
import time
from collections.abc import Callable, Mapping
from typing import Any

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


def soem_error_text(exc: BaseException) -> str:
    """One line for a pysoem exception (its own classes carry attributes, not a message)."""
    name = type(exc).__name__
    if name == "ConfigMapError":
        return "; ".join(soem_error_text(e) for e in getattr(exc, "error_list", ())) or name
    if name == "SdoError":
        return (
            f"SDO abort {exc.abort_code:#010x} ({exc.desc}) at {exc.index:#06x}:{exc.subindex} "  # type: ignore[attr-defined]
            f"of slave {exc.slave_pos}"  # type: ignore[attr-defined]
        )
    if name in ("MailboxError", "PacketError"):
        desc = getattr(exc, "desc", "") or getattr(exc, "message", "")
        return f"{name} {exc.error_code} of slave {exc.slave_pos}" + (f" ({desc})" if desc else "")  # type: ignore[attr-defined]
    if name == "WkcError":
        wkc = getattr(exc, "wkc", None)
        return "no answer (working counter " + (f"{wkc})" if wkc is not None else "0)")
    text = str(exc)
    return f"{name}: {text}" if text else name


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

#: a view's verdict on one exchange
OK, LOST, WKC = "ok", "lost", "wkc"


def al_state_text(state: int) -> str:
    return _AL_NAMES.get(state & 0x0F, f"{state & 0x0F:#x}") + (" + ERROR" if state & _AL_ERROR else "")


#: the open segments of this process, by interface name
_SEGMENTS: dict[str, SoemSegment] = {}


class SoemSegment:
    """One pysoem master on one interface and the axes (views) that share it.

    Bring-up, in two steps because several axes' buses are opened one after another:
    opening (the first view) runs ``config_init`` and reads every slave's identity from its
    SII; each view then claims its slave (identity checked against the device description
    the ESI is generated from; its PDO mapping written through SDOs in the PRE-OP -> SAFE-OP
    hook). :meth:`start` (``Bus.start``, called once every bus of the process is open, or on
    the first exchange) runs ``config_map``, optionally ``config_dc``, and brings the whole
    segment to SAFE-OP; the first exchange brings it to OP.

    Each cycle is one frame: :meth:`put` stores a view's outputs and sends the frame when
    every view has written; :meth:`verdict` receives it on the first read of the next cycle
    (or sends it then, when some view did not write) and tells each view whether its slave's
    inputs in that frame are valid. A wrong working counter reads the AL states in the
    manner of SOEM's ecatcheck (at its first occurrence, then every :attr:`CHECK_EVERY`
    exchanges while it stays wrong): the error goes to the views whose slaves are out of OP,
    and to every view when the check cannot tell (all in OP, or the states unreadable). No
    frame at all is a lost cycle of every view; the AL states are read only when that goes
    on for :attr:`CHECK_EVERY` exchanges (a silent segment leaves the reads unanswered, and
    their timeouts would stall the loop). A slave found in another AL state puts that
    state and its AL status code into its view's ``health.extra['drive_fault']`` (the axis
    faults, the code in the text); a slave that does not answer is named in
    ``health.extra['diagnosis']``, which the safety budget's lost-cycle and bus-error faults
    quote (a transient loss stays within the budget). Either is brought back (an error
    acknowledged, SAFE-OP -> OP, a lost slave recovered and reconfigured), one slave at a
    time.
    """

    CHECK_EVERY = 100
    #: options that every view of one segment must agree on
    SHARED = ("timeout_ms", "state_timeout_ms", "dc", "expected_wkc")

    def __init__(
        self,
        ifname: str,
        *,
        timeout_ms: float = 2.0,
        state_timeout_ms: float = 2000.0,
        dc: bool = False,
        expected_wkc: int | None = None,
        master=None,
    ):
        self.ifname = ifname
        self.options = self.normalise(
            timeout_ms=timeout_ms, state_timeout_ms=state_timeout_ms, dc=dc, expected_wkc=expected_wkc
        )
        self._timeout_us = int(float(timeout_ms) * 1000)
        self._state_us = int(float(state_timeout_ms) * 1000)
        self.live = master is None
        self.views: dict[int, SoemBus] = {}  # slave index (0-based) -> its view
        self.started = False
        self.failed: str | None = None
        self.expected_wkc = 0
        self.exchanges = 0  # frames received or found lost
        self.frames_sent = 0
        self.al_checks = 0
        self.recoveries = 0
        self.dc_slaves = False
        self.last_wkc: int | None = None
        self._in_flight = False
        self._op_pending = False  # in SAFE-OP until the first exchange
        self._written: set[int] = set()
        self._verdicts: dict[int, str] = {}
        self._episode = False  # the working counter has been wrong since the last right one
        self._suspects: set[int] | None = None  # slaves out of OP at this episode's last check
        self._next_check = 0
        self._pysoem: Any = None
        self._m = master
        if master is not None:
            return
        pysoem = self._pysoem = _import_pysoem()
        t = pysoem.settings.timeouts
        # configuration frames and mailboxes: at least the state timeout's tenth
        t.ret = max(t.ret, self._state_us // 100)
        t.safe = max(t.safe, self._state_us // 40)
        t.eeprom = max(t.eeprom, self._state_us // 40)
        t.tx_mailbox = max(t.tx_mailbox, self._state_us // 10)
        t.rx_mailbox = max(t.rx_mailbox, self._state_us // 4)
        t.state = max(t.state, self._state_us)
        self._m = pysoem.Master()
        # SDO transfers (the PDO mapping) at least a quarter of it
        self._m.sdo_read_timeout = max(self._m.sdo_read_timeout, self._state_us // 4)
        self._m.sdo_write_timeout = max(self._m.sdo_write_timeout, self._state_us // 4)
        # slaves that come up after the master (power-up, an emulator still starting) do
        # not answer the first scan: scanned again until the state timeout
        scan_s = self._state_us / 1e6
        try:
            self._m.open(ifname)
            deadline = time.monotonic() + scan_s
            found = self._m.config_init()
            while found <= 0 and time.monotonic() < deadline:
                time.sleep(0.05)
                found = self._m.config_init()
        except Exception as exc:  # pysoem raises its own error types and OSError
            self.close()
            raise BusOpenError(f"soem {ifname}: cannot bring the bus up: {soem_error_text(exc)}") from None
        if found <= 0:
            self.close()
            raise BusOpenError(
                f"soem {ifname}: no EtherCAT slave found on the segment (scanned for {scan_s:g} s)"
            )

    # -- the registry -------------------------------------------------------------------------
    @staticmethod
    def normalise(*, timeout_ms=2.0, state_timeout_ms=2000.0, dc=False, expected_wkc=None) -> dict:
        return {
            "timeout_ms": float(timeout_ms),
            "state_timeout_ms": float(state_timeout_ms),
            "dc": bool(dc),
            "expected_wkc": None if expected_wkc is None else int(expected_wkc),
        }

    @classmethod
    def join(cls, ifname: str, master=None, **options) -> SoemSegment:
        """The open segment on ``ifname``, or a new one; its views must agree on ``options``."""
        seg = _SEGMENTS.get(ifname)
        if seg is None:
            seg = cls(ifname, master=master, **options)
            _SEGMENTS[ifname] = seg
            return seg
        mine = cls.normalise(**options)
        for key in cls.SHARED:
            if mine[key] != seg.options[key]:
                raise InputError(
                    f"soem {ifname}: the axes on one segment share one master and must give the "
                    f"same {key} (one gives {seg.options[key]!r}, another {mine[key]!r})"
                )
        return seg

    @property
    def master(self):
        return self._m

    @property
    def slave_count(self) -> int:
        return len(self._m.slaves) if self._m is not None and self._m.slaves else 0

    def attach(self, view: SoemBus, slave: int, identity: tuple[int, int] | None):
        """Claim slave ``slave`` (0-based) for ``view``: identity check, PDO mapping hook."""
        where = f"soem {self.ifname}"
        if self.started or self.failed:
            raise BusOpenError(
                f"{where}: the segment is already running; open every axis on it before the first cycle"
            )
        if slave in self.views:
            raise InputError(
                f"{where}: slave {slave + 1} is already another axis' (give each axis its own slave=N)"
            )
        n = self.slave_count
        if slave >= n:
            raise BusOpenError(f"{where}: no EtherCAT slave {slave + 1} found ({n} on the segment)")
        s = self._m.slaves[slave]
        if identity is not None and (s.man, s.id) != identity:
            raise BusOpenError(
                f"{where}: slave {slave + 1} is vendor {s.man:#010x} product "
                f"{s.id:#010x}, the device description (and its ESI) says vendor "
                f"{identity[0]:#010x} product {identity[1]:#010x}"
            )
        image = view.image

        def setup(_pos=None):
            for index, sub, data in pdo_mapping_sdos(image):
                s.sdo_write(index, sub, data)

        s.config_func = setup
        self.views[slave] = view
        return s

    def detach(self, view: SoemBus) -> None:
        """A view closed; the last one closes the master."""
        if self.views.get(view.slave) is view:
            del self.views[view.slave]
            self._written.discard(view.slave)
        if not self.views:
            self.close()

    # -- bring-up -------------------------------------------------------------------------------
    def start(self) -> None:
        """Map every slave, optionally configure DC, bring the segment to SAFE-OP (once).
        SAFE-OP -> OP waits for the first exchange (the loop's first read): from OP on, the
        slaves' sync manager watchdogs expect a frame every cycle, and whatever the daemon
        still does before its loop runs (logs, telemetry, real-time settings) must not trip
        them."""
        if self.started:
            return
        if self.failed:
            raise BusOpenError(self.failed)
        self._latched("bring the bus up", self._map_and_safeop)
        wkc = self.options["expected_wkc"]
        if wkc is None:
            wkc = self._m.expected_wkc or sum(v.image.expected_wkc for v in self.views.values())
        self.expected_wkc = int(wkc)
        self.started = True
        for v in self.views.values():
            v.seen = self.exchanges
            if self.live:
                v.health.extra["al_state"] = "SAFE-OP"

    def _map_and_safeop(self) -> None:
        """Map the slaves, check each against its image, configure DC if asked, SAFE-OP."""
        where = f"soem {self.ifname}"
        if self.live:
            m = self._m
            m.config_map()
            for i, v in sorted(self.views.items()):
                s = m.slaves[i]
                if len(s.input) != v.image.in_size or len(s.output) != v.image.out_size:
                    raise BusOpenError(
                        f"{where}: slave {i + 1} maps {len(s.output)} output and {len(s.input)} "
                        f"input bytes, the image {v.image.out_size} and {v.image.in_size}"
                    )
            if self.options["dc"]:
                self.dc_slaves = bool(m.config_dc())
                if not self.dc_slaves:
                    raise BusOpenError(
                        f"{where}: dc=true, but no slave on the segment has distributed clocks"
                    )
            self._safeop()
            self._op_pending = True

    def _latched(self, what: str, step: Callable[[], None]) -> None:
        """Run a bring-up step; a failure is latched in `failed` (a later start refuses at
        once) and raised as one BusOpenError naming the segment and what failed."""
        try:
            step()
        except BusOpenError as exc:
            self.failed = str(exc)
            raise
        except Exception as exc:
            self.failed = f"soem {self.ifname}: cannot {what}: {soem_error_text(exc)}"
            raise BusOpenError(self.failed) from None

    def _safeop(self) -> None:
        pysoem, m = self._pysoem, self._m
        if m.state_check(pysoem.SAFEOP_STATE, self._state_us) != pysoem.SAFEOP_STATE:
            raise BusOpenError(f"soem {self.ifname}: slaves did not reach SAFE-OP ({self._states()})")

    def _to_op(self) -> None:
        self._op_pending = False
        self._latched("bring the bus to OP", self._op)
        for v in self.views.values():
            v.health.extra["al_state"] = "OP"

    def _op(self) -> None:
        pysoem, m = self._pysoem, self._m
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

    # -- one frame per cycle -----------------------------------------------------------------
    def put(self, view: SoemBus, data: bytes) -> None:
        """``view``'s outputs for the next frame; the frame goes once every view has written."""
        view.slave_obj.output = data
        self._written.add(view.slave)
        if self.started and not self._op_pending and self._written >= self.views.keys():
            self._send()

    def _send(self) -> None:
        if self._in_flight:
            self._receive()  # a frame no view read: take it before the next goes out
        self._written.clear()
        try:
            self._m.send_processdata()
        except Exception as exc:
            log.debug("soem %s: send failed: %s", self.ifname, exc)
            for v in self.views.values():
                v.health.send_errors += 1
            return
        self._in_flight = True
        self.frames_sent += 1
        for v in self.views.values():
            v.health.frames_out += 1

    def verdict(self, view: SoemBus) -> str:
        """Whether ``view``'s slave's inputs of this cycle's frame are valid (:data:`OK`), or
        the frame was lost (:data:`LOST`) or its working counter wrong for this slave
        (:data:`WKC`). The first view to ask in a cycle receives the frame."""
        if not self.started:
            self.start()
        if self.failed:
            raise BusOpenError(self.failed)
        if self._op_pending:
            self._to_op()
        if view.seen == self.exchanges:
            if not self._in_flight:
                for v in self.views.values():  # some view did not write: send what is there
                    if v.slave not in self._written:
                        v.refresh_outputs()
                self._send()
            if self._in_flight:
                self._receive()
            else:
                self.exchanges += 1
                self._verdicts = dict.fromkeys(self.views, LOST)
        view.seen = self.exchanges
        return self._verdicts.get(view.slave, LOST)

    def _receive(self) -> None:
        try:
            # the GIL stays with the loop thread (pysoem's default): releasing it for the wait
            # would let another thread delay the rest of the cycle by a switch interval
            wkc = self._m.receive_processdata(self._timeout_us)
        except Exception:
            wkc = -1
        self._in_flight = False
        self.exchanges += 1
        self.last_wkc = wkc
        if wkc == self.expected_wkc:
            if self._episode:  # the end of an episode of wrong counts
                self._episode = False
                self._suspects = None
                for v in self.views.values():
                    v.health.extra["diagnosis"] = ""
            self._verdicts = dict.fromkeys(self.views, OK)
            return
        lost = wkc <= 0
        if not self._episode:
            self._episode = True
            # a silent segment would not answer the AL status reads either, and waiting for
            # them would stall every axis of the loop: first the lost-cycle budget, then the
            # check (recovery) if the silence goes on
            self._next_check = self.exchanges + (self.CHECK_EVERY if lost else 0)
        if (not lost and self._suspects is None) or self.exchanges >= self._next_check:
            self._next_check = self.exchanges + self.CHECK_EVERY
            self._suspects = self.check_slaves()
        if lost:  # no frame came back: nobody's inputs are new
            self._verdicts = dict.fromkeys(self.views, LOST)
            return
        sus = self._suspects
        self._verdicts = {i: (WKC if not sus or i in sus else OK) for i in self.views}

    # -- ecatcheck -----------------------------------------------------------------------------
    def check_slaves(self) -> set[int]:
        """Read the AL states; report and bring back the slaves out of OP. Returns their
        indices (empty: every slave in OP, or the states unreadable: the check cannot tell)."""
        self.al_checks += 1
        for v in self.views.values():
            v.health.extra["al_checks"] = self.al_checks
        try:
            self._m.read_state()
        except Exception as exc:
            for v in self.views.values():
                v.health.extra["diagnosis"] = f"AL states unreadable: {exc}"
            return set()
        out = set()
        for i, s in enumerate(self._m.slaves):
            st = s.state
            if st == _AL_OP:
                continue
            out.add(i)
            view = self.views.get(i)
            x = view.health.extra if view is not None else {}
            if st == 0:
                # no answer is what the lost frame already said: a diagnosis for the fault
                # text of the lost-cycle budget, not a device state of its own
                text = f"slave {i + 1} lost (no answer to the AL status read)"
            else:
                code = s.al_status
                text = f"slave {i + 1} in {al_state_text(st)}, AL status code {code:#06x} ({al_status_text(code)})"
                x["al_status_code"] = code
                x["drive_fault"] = text  # the slave left OP: the axis faults with it
            log.warning("soem %s: %s", self.ifname, text)
            x["al_state"] = al_state_text(st) if st else "lost"
            x["diagnosis"] = text
            self._recover(s, st, view)
        return out

    def _recover(self, s, st: int, view: SoemBus | None) -> None:
        ok = False
        try:
            if st == _AL_SAFEOP | _AL_ERROR:
                s.state = _AL_SAFEOP | _AL_ERROR  # acknowledge the error
                s.write_state()
            elif st == _AL_SAFEOP:
                s.state = _AL_OP
                s.write_state()
            elif st == 0:
                ok = bool(s.recover(self._state_us // 1000))
            else:
                ok = bool(s.reconfig(self._state_us // 1000))
        except Exception as exc:
            log.warning("soem %s: recovery failed: %s", self.ifname, exc)
        if ok:
            self.recoveries += 1
            if view is not None:
                view.health.extra["recoveries"] += 1

    def close(self) -> None:
        if _SEGMENTS.get(self.ifname) is self:
            del _SEGMENTS[self.ifname]
        m, self._m = self._m, None
        if m is not None:
            try:
                m.close()
            except Exception as exc:
                log.warning("soem %s: closing the master failed: %s", self.ifname, exc)


class SoemBus(Cia402Master, Bus):
    """One axis on an EtherCAT segment: slave ``slave`` (0-based index) of the
    :class:`SoemSegment` on ``ifname`` carrying the image; CiA 402 sequencing.

    ``write`` hands the cycle's outputs to the segment (which sends one frame for all its
    axes), ``read`` takes this slave's inputs from the frame of the cycle: no frame is a lost
    cycle, a working counter wrong for this slave a WKC error (both bus errors of the safety
    budget); an AL state check that finds the slave out of OP puts its state and AL status
    code into the fault text. The axis stays faulted until a reset, which also resets the
    drive (CiA 402 fault reset). ``master``: a stand-in for ``pysoem.Master`` (tests)."""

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
        self.image = image
        self.ifname = ifname
        self.slave = slave
        self.seen = 0
        self.health = Health()
        self.health.extra.update(master_extra())
        self.health.extra.update(
            al_state="unknown", al_status_code=0, al_checks=0, recoveries=0, diagnosis=""
        )
        self.seq = cia402.MasterSequencer(auto_enable=auto_enable)
        self._codec = MasterCodec(image, self.health, self.seq)
        self._last_commands: Mapping[str, float] = {}
        self._segment: SoemSegment | None = None
        seg = SoemSegment.join(
            ifname,
            master=master,
            timeout_ms=timeout_ms,
            state_timeout_ms=state_timeout_ms,
            dc=dc,
            expected_wkc=expected_wkc,
        )
        try:
            self.slave_obj = seg.attach(self, slave, identity)
        except BaseException:
            if not seg.views:
                seg.close()
            raise
        self._segment = seg

    @property
    def segment(self) -> SoemSegment:
        if self._segment is None:
            raise BusOpenError(f"soem {self.ifname}: slave {self.slave + 1} is closed")
        return self._segment

    @property
    def expected_wkc(self) -> int:
        """The segment's working counter (all its slaves)."""
        return self.segment.expected_wkc

    def start(self) -> None:
        self.segment.start()

    def refresh_outputs(self) -> None:
        """Encode the last commands again (the sequencer's controlword moves on)."""
        self.slave_obj.output = self._codec.outputs(self._last_commands)

    def write(self, commands: Mapping[str, float], now: float) -> None:
        self._last_commands = commands
        try:
            data = self._codec.outputs(commands)
        except Exception:
            self.health.send_errors += 1
            return
        self.segment.put(self, data)

    def read(self, now: float) -> Mapping[str, Sample]:
        v = self.segment.verdict(self)
        h = self.health
        if v == OK:
            h.frames_in += 1
            data = bytes(self.slave_obj.input)
            if len(data) != self.image.in_size:
                h.decode_errors += 1
            else:
                self._codec.inputs(data, 0, now)
        elif v == LOST:
            h.lost_cycles += 1
        else:
            h.wkc_errors += 1
        return self._codec.samples

    def check_slaves(self) -> None:
        """ecatcheck on this axis' segment (every slave)."""
        self.segment.check_slaves()

    def describe(self) -> str:
        return f"soem {self.ifname} slave {self.slave + 1}"

    def close(self) -> None:
        seg, self._segment = self._segment, None
        if seg is not None:
            seg.detach(self)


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
    return SoemBus(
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
