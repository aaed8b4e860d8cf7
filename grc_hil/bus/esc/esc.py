"""An EtherCAT slave controller (ESC) in Python: register space, datagrams, AL state machine.

Register map (ETG.1000.4 / ETG.1000.6), as far as a master needs it:

========  ==========================================================================
0x0000    Type, Revision, Build, FMMUs supported, SyncManagers supported, RAM size,
          Port descriptor, ESC features supported (0x0008: DC, 64-bit system time)
0x0010    Configured station address; 0x0012 configured station alias
0x0100    DL control (0x0101 loop control, 0x0103 alias enable); 0x0110 DL status
0x0120    AL control; 0x0130 AL status; 0x0134 AL status code; 0x0140 PDI control
0x0300    RX error counters (0x0300 invalid frame, 0x0301 RX error, port 0): cleared by a write
0x0400    Watchdog divider; 0x0410 PDI watchdog; 0x0420 process data watchdog time;
          0x0440 watchdog status process data (bit 0: 1 active/disabled, 0 expired);
          0x0442 watchdog counter process data
0x0500    SII EEPROM interface: 0x0500 configuration, 0x0502 control/status, 0x0504 address,
          0x0508 data (8 bytes: 0x0502 bit 6 set)
0x0600    FMMUs, 16 bytes each: logical start, length, start/stop bit, physical start, start
          bit, type (1 read, 2 write), activate
0x0800    SyncManagers, 8 bytes each: physical start, length, control, status (bit 3
          mailbox full), activate (bit 0 enable, bit 1 repeat), PDI control (bit 0
          deactivate, bit 1 repeat ack)
0x0900    DC: receive times ports 0-3 (latched by a write to 0x0900), 0x0910 system time,
          0x0918 receive time of the processing unit, 0x0920 system time offset,
          0x0928 system time delay, 0x092C system time difference, 0x0930 speed counter
          start, 0x0934 filter depth, 0x0980 cyclic unit control, 0x0981 activation,
          0x0990 SYNC0 start time, 0x09A0 SYNC0 cycle time
0x1000    process RAM: the mailboxes (SM0/SM1) and process data (SM2/SM3)
========  ==========================================================================

Working counters follow ETG.1000.4: +1 for a read or a write, +3 for a read-write that did
both (+1 read, +2 write, also per FMMU direction for LRW); a mailbox access the sync manager
refuses (write into a full SM0, read of an empty SM1) does not count.

The application behind the PDI (:class:`Application`) gets the outputs when the master has
written the whole SM2 buffer, provides the inputs for SM3, and hears about AL state changes.
"""

from __future__ import annotations

import logging
import struct
import time
from dataclasses import dataclass

from grc_hil.bus.esc import od as odm
from grc_hil.bus.esc.coe import CoeServer
from grc_hil.bus.esc.device import SlaveDescription

log = logging.getLogger(__name__)

# datagram commands (ETG.1000.4 table 11)
NOP, APRD, APWR, APRW, FPRD, FPWR, FPRW, BRD, BWR, BRW, LRD, LWR, LRW, ARMW, FRMW = range(15)
COMMAND_NAMES = (
    "NOP",
    "APRD",
    "APWR",
    "APRW",
    "FPRD",
    "FPWR",
    "FPRW",
    "BRD",
    "BWR",
    "BRW",
    "LRD",
    "LWR",
    "LRW",
    "ARMW",
    "FRMW",
)

# registers
REG_TYPE = 0x0000
REG_STADR = 0x0010
REG_ALIAS = 0x0012
REG_DLCTL = 0x0100
REG_DLALIAS = 0x0103
REG_DLSTAT = 0x0110
REG_ALCTL = 0x0120
REG_ALSTAT = 0x0130
REG_ALSTATCODE = 0x0134
REG_PDICTL = 0x0140
REG_RXERR = 0x0300
REG_WD_DIV = 0x0400
REG_WD_TIME_PDI = 0x0410
REG_WD_TIME_PD = 0x0420
REG_WD_STAT_PD = 0x0440
REG_WD_CNT_PD = 0x0442
REG_EEPCFG = 0x0500
REG_EEPCTL = 0x0502
REG_EEPADR = 0x0504
REG_EEPDAT = 0x0508
REG_FMMU0 = 0x0600
REG_SM0 = 0x0800
REG_DCTIME0 = 0x0900
REG_DCSYSTIME = 0x0910
REG_DCSOF = 0x0918
REG_DCSYSOFFSET = 0x0920
REG_DCSYSDELAY = 0x0928
REG_DCSYSDIFF = 0x092C
REG_DCSPEEDCNT = 0x0930
REG_DCTIMEFILT = 0x0934

MEM_SIZE = 0x10000
N_FMMU, N_SM = 8, 8

# AL states and status codes (ETG.1000.6 table 11)
AL_INIT, AL_PREOP, AL_BOOT, AL_SAFEOP, AL_OP = 0x01, 0x02, 0x03, 0x04, 0x08
AL_ERROR_FLAG, AL_ACK = 0x10, 0x10
AL_STATE_NAMES = {AL_INIT: "INIT", AL_PREOP: "PRE-OP", AL_BOOT: "BOOT", AL_SAFEOP: "SAFE-OP", AL_OP: "OP"}
ALERR_NONE = 0x0000
ALERR_INVALID_STATE_CHANGE = 0x0011
ALERR_UNKNOWN_STATE = 0x0012
ALERR_BOOT_NOT_SUPPORTED = 0x0013
ALERR_INVALID_MBX_CONFIG = 0x0016
ALERR_SM_WATCHDOG = 0x001B
ALERR_INVALID_OUTPUT_CONFIG = 0x001D
ALERR_INVALID_INPUT_CONFIG = 0x001E
AL_STATUS_CODES = {
    ALERR_NONE: "no error",
    0x0001: "unspecified error",
    ALERR_INVALID_STATE_CHANGE: "invalid requested state change",
    ALERR_UNKNOWN_STATE: "unknown requested state",
    ALERR_BOOT_NOT_SUPPORTED: "bootstrap not supported",
    ALERR_INVALID_MBX_CONFIG: "invalid mailbox configuration",
    0x0017: "invalid sync manager configuration",
    ALERR_SM_WATCHDOG: "sync manager watchdog",
    ALERR_INVALID_OUTPUT_CONFIG: "invalid output configuration",
    ALERR_INVALID_INPUT_CONFIG: "invalid input configuration",
}

EEP_CMD_READ, EEP_CMD_WRITE, EEP_CMD_RELOAD = 0x1, 0x2, 0x4
EEP_STAT_R64 = 0x0040
EEP_STAT_CMD_ERROR = 0x2000

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_FMMU = struct.Struct("<IHBBHBBB3x")
_SM = struct.Struct("<HHBBBB")

#: the ESC's 25 MHz watchdog clock: one divider tick is (divider + 2) * 40 ns
WD_CLOCK_NS = 40


def al_status_text(code: int) -> str:
    return AL_STATUS_CODES.get(code, "vendor-specific error" if code >= 0x8000 else "reserved")


class Application:
    """The PDI side of an ESC (a drive's firmware). Default: no process data."""

    def configure(self, rx: list[tuple[int, int, int]], tx: list[tuple[int, int, int]]) -> int:
        """PRE-OP -> SAFE-OP with these PDO layouts; 0 or an AL status code."""
        return 0

    def outputs(self, data: bytes, state: int) -> None:
        """The master wrote the whole SM2 buffer (in SAFE-OP or OP)."""

    def inputs(self) -> bytes:
        return b""

    def al_state_changed(self, old: int, new: int, code: int) -> None:
        pass


@dataclass(slots=True)
class _SmArea:
    n: int
    start: int
    end: int
    ctrl: int
    enabled: bool

    @property
    def mailbox(self) -> bool:
        return self.ctrl & 0x03 == 0x02

    @property
    def ecat_writes(self) -> bool:
        return self.ctrl & 0x0C == 0x04


class Esc:
    """One slave. The segment calls :meth:`begin_frame` then :meth:`datagram` for each
    datagram of a frame, and :meth:`check_watchdog` between frames."""

    def __init__(
        self,
        desc: SlaveDescription,
        sii: bytes,
        od: odm.ObjectDictionary,
        app: Application | None = None,
        *,
        wd_process_data: int | None = None,
        clock_ns=time.monotonic_ns,
    ):
        self.desc = desc
        self.sii = bytearray(sii)
        self.od = od
        self.app = app or Application()
        self.clock_ns = clock_ns
        self._t0 = clock_ns()
        self.mem = bytearray(MEM_SIZE)
        self._ro = bytearray(0x1000)
        self.counters = {
            "datagrams": 0,
            "mailbox_in": 0,
            "mailbox_out": 0,
            "watchdog_trips": 0,
            "al_errors": 0,
            "outputs": 0,
            "refused_mailbox": 0,
        }
        e = desc.esc
        mem = self.mem
        mem[0] = int(e.get("type", 0xE0)) & 0xFF
        mem[1] = int(e.get("revision", 1)) & 0xFF
        _U16.pack_into(mem, 2, int(e.get("build", 1)))
        mem[4], mem[5] = int(e.get("fmmus", N_FMMU)), int(e.get("syncmanagers", N_SM))
        mem[6] = int(e.get("ram_kib", 8))
        mem[7] = 0x0F  # ports 0 and 1: MII
        _U16.pack_into(mem, 8, int(e.get("features", 0x000C)))
        mem[REG_PDICTL] = self.sii[0]
        for a, n in (
            (REG_TYPE, 0x10),
            (REG_DLSTAT, 2),
            (REG_ALSTAT, 6),
            (REG_PDICTL, 2),
            (REG_WD_STAT_PD, 2),
            (REG_EEPCFG + 1, 1),
            (REG_DCSYSDIFF, 4),
            (REG_DCSOF, 8),
        ):
            self._ro[a : a + n] = b"\x01" * n
        for k in range(N_SM):
            self._ro[REG_SM0 + 8 * k + 5] = 1  # status
            self._ro[REG_SM0 + 8 * k + 7] = 1  # PDI control
        _U16.pack_into(mem, REG_WD_DIV, desc.wd_divider)
        _U16.pack_into(mem, REG_WD_TIME_PDI, 1000)
        self._wd_default = desc.wd_process_data if wd_process_data is None else wd_process_data
        _U16.pack_into(mem, REG_WD_TIME_PD, self._wd_default)
        _U16.pack_into(mem, REG_WD_STAT_PD, 0x0001)
        _U16.pack_into(mem, REG_ALIAS, _U16.unpack_from(self.sii, 8)[0])
        _U16.pack_into(mem, REG_EEPCTL, EEP_STAT_R64)
        self.has_next = False
        self._set_dl_status()
        self.al = AL_INIT
        self.al_error = False
        self.al_code = 0
        self._put_al()
        self.coe = CoeServer(od, desc.mailbox_out[1], desc.mailbox_in[1], lambda: self.al, on_download=None)
        self._mbx_out: list[bytes] = []  # responses waiting for SM1
        self._mbx_last = b""  # the last one the master read
        self._mbx_current = b""  # the one in SM1
        self._mbx_in_full = False
        self._sms: list[_SmArea] = []
        self._fmmus: list[tuple[int, int, int, int]] = []
        self._sm_dirty = self._fmmu_dirty = True
        self._inputs_loaded = False
        self._wd_last = 0
        self.frame_time_ns = 0
        self.return_time_ns = 0

    # -- helpers --------------------------------------------------------------------------
    @property
    def station_address(self) -> int:
        return _U16.unpack_from(self.mem, REG_STADR)[0]

    @property
    def state_name(self) -> str:
        s = AL_STATE_NAMES.get(self.al, f"{self.al:#x}")
        return s + (" + ERROR" if self.al_error else "")

    def set_next(self, has_next: bool) -> None:
        self.has_next = has_next
        self._set_dl_status()

    def _set_dl_status(self) -> None:
        # PDI operational, link on port 0 (and 1), port 0 open with communication; port 1
        # open with communication when a slave follows, else closed; ports 2, 3 closed
        st = 0x0001 | 0x0010 | 0x0200 | 0x1000 | 0x4000
        st |= (0x0020 | 0x0800) if self.has_next else 0x0400
        _U16.pack_into(self.mem, REG_DLSTAT, st)

    def local_time_ns(self, t: int | None = None) -> int:
        return (self.clock_ns() if t is None else t) - self._t0

    def _sm_table(self) -> list[_SmArea]:
        if self._sm_dirty:
            mem = self.mem
            out = []
            for k in range(N_SM):
                a = REG_SM0 + 8 * k
                start, ln, ctrl, _st, act, pdi = _SM.unpack_from(mem, a)
                if ln:
                    out.append(_SmArea(k, start, start + ln, ctrl, bool(act & 1) and not pdi & 1))
            self._sms = out
            self._sm_dirty = False
        return self._sms

    def _sm(self, n: int) -> _SmArea | None:
        for s in self._sm_table():
            if s.n == n:
                return s
        return None

    def _sm_over(self, lo: int, hi: int) -> _SmArea | None:
        for s in self._sm_table():
            if lo < s.end and s.start < hi:
                return s
        return None

    def _fmmu_table(self):
        if self._fmmu_dirty:
            out = []
            for k in range(N_FMMU):
                ls, ln, _sb, _eb, ps, _psb, typ, act = _FMMU.unpack_from(self.mem, REG_FMMU0 + 16 * k)
                if act & 1 and ln and typ & 3:
                    out.append((ls, ln, ps, typ & 3))
            self._fmmus = out
            self._fmmu_dirty = False
        return self._fmmus

    # -- frames ---------------------------------------------------------------------------
    def begin_frame(self, rx_ns: int, return_ns: int) -> None:
        self.frame_time_ns = rx_ns
        self.return_time_ns = return_ns
        self._inputs_loaded = False

    def datagram(self, buf: bytearray, pos: int, cmd: int, n: int) -> None:
        """Process the datagram at ``buf[pos:]`` (header, n data bytes, WKC) in place."""
        self.counters["datagrams"] += 1
        d0 = pos + 10
        wpos = d0 + n
        inc = 0
        if cmd >= LRD and cmd <= LRW:
            (la,) = _U32.unpack_from(buf, pos + 2)
            inc = self._logical(cmd, la, buf, d0, n)
        elif cmd != NOP:
            adp, ado = struct.unpack_from("<HH", buf, pos + 2)
            if cmd in (APRD, APWR, APRW, ARMW):
                mine = adp == 0
                _U16.pack_into(buf, pos + 2, (adp + 1) & 0xFFFF)
            elif cmd in (BRD, BWR, BRW):
                mine = True
                _U16.pack_into(buf, pos + 2, (adp + 1) & 0xFFFF)
            else:
                mine = adp == self.station_address or (
                    self.mem[REG_DLALIAS] & 1 and adp == _U16.unpack_from(self.mem, REG_ALIAS)[0]
                )
            if cmd in (ARMW, FRMW):
                if mine:
                    inc = self._phys_read(ado, buf, d0, n, False)
                else:
                    inc = self._phys_write(ado, bytes(buf[d0 : d0 + n]))
            elif mine:
                if cmd in (APRD, FPRD, BRD):
                    inc = self._phys_read(ado, buf, d0, n, cmd == BRD)
                elif cmd in (APWR, FPWR, BWR):
                    inc = self._phys_write(ado, bytes(buf[d0 : d0 + n]))
                else:
                    new = bytes(buf[d0 : d0 + n])
                    r = self._phys_read(ado, buf, d0, n, cmd == BRW)
                    w = self._phys_write(ado, new)
                    inc = r + 2 * w
        if inc:
            (wkc,) = _U16.unpack_from(buf, wpos)
            _U16.pack_into(buf, wpos, (wkc + inc) & 0xFFFF)

    # -- physical memory ------------------------------------------------------------------
    def _phys_read(self, ado: int, buf: bytearray, d0: int, n: int, orred: bool) -> int:
        data = self._read(ado, n)
        if data is None:
            return 0
        if orred:
            buf[d0 : d0 + n] = bytes(a | b for a, b in zip(buf[d0 : d0 + n], data))
        else:
            buf[d0 : d0 + n] = data
        return 1

    def _read(self, ado: int, n: int) -> bytes | None:
        end = ado + n
        if end > MEM_SIZE:
            return None
        if ado < 0x1000:
            if ado < REG_DCSYSTIME + 8 and end > REG_DCSYSTIME:
                # latched as the frame passes (the reference clock's time in an FRMW)
                _U64.pack_into(self.mem, REG_DCSYSTIME, self._system_time(self.frame_time_ns or None))
            return bytes(self.mem[ado:end])
        sm = self._sm_over(ado, end)
        if sm is None:
            return bytes(self.mem[ado:end])
        if sm.mailbox:
            if sm.ecat_writes or not sm.enabled or not self._mbx_in_full:
                self.counters["refused_mailbox"] += 1
                return None
            data = bytes(self.mem[ado:end])
            if end >= sm.end:
                self._mbx_last = self._mbx_current
                self._mbx_in_full = False
                self._set_sm_status(sm.n, False)
                self._load_mailbox()
            return data
        if not (sm.enabled and self.al >= AL_SAFEOP):
            return None
        if not sm.ecat_writes:
            self._load_inputs(sm)
        return bytes(self.mem[ado:end])

    def _phys_write(self, ado: int, data: bytes) -> int:
        n = len(data)
        end = ado + n
        if end > MEM_SIZE:
            return 0
        if ado < 0x1000:
            self._write_regs(ado, data[: 0x1000 - ado])
            return 1
        sm = self._sm_over(ado, end)
        if sm is None:
            self.mem[ado:end] = data
            return 1
        if sm.mailbox:
            if not sm.ecat_writes or not sm.enabled or self.al < AL_PREOP:
                self.counters["refused_mailbox"] += 1
                return 0
            self.mem[ado:end] = data
            if end >= sm.end:
                self._mailbox_written(sm)
            return 1
        if not (sm.enabled and self.al >= AL_SAFEOP and sm.ecat_writes):
            return 0
        self.mem[ado:end] = data
        if end >= sm.end:
            self._outputs_written(sm)
        return 1

    def _logical(self, cmd: int, la: int, buf: bytearray, d0: int, n: int) -> int:
        read = write = False
        hi_f = la + n
        for ls, ln, ps, typ in self._fmmu_table():
            lo, hi = max(la, ls), min(hi_f, ls + ln)
            if lo >= hi:
                continue
            f0, p0, cnt = d0 + lo - la, ps + lo - ls, hi - lo
            if typ & 1 and cmd != LWR:
                data = self._read(p0, cnt)
                if data is not None:
                    buf[f0 : f0 + cnt] = data
                    read = True
            if typ & 2 and cmd != LRD:
                if self._phys_write(p0, bytes(buf[f0 : f0 + cnt])):
                    write = True
        if cmd == LRW:
            return (1 if read else 0) + (2 if write else 0)
        return 1 if (read or write) else 0

    def _load_inputs(self, sm: _SmArea) -> None:
        if not self._inputs_loaded:
            data = self.app.inputs()
            self.mem[sm.start : sm.start + min(len(data), sm.end - sm.start)] = data[: sm.end - sm.start]
            self._inputs_loaded = True

    def _outputs_written(self, sm: _SmArea) -> None:
        self.counters["outputs"] += 1
        if sm.ctrl & 0x40:
            self._wd_last = self.clock_ns()
            if self.mem[REG_WD_STAT_PD] & 1 == 0 and self.al == AL_OP:
                self.mem[REG_WD_STAT_PD] = 1
        self.app.outputs(bytes(self.mem[sm.start : sm.end]), self.al)

    # -- registers --------------------------------------------------------------------------
    def _write_regs(self, ado: int, data: bytes) -> None:
        mem, ro = self.mem, self._ro
        end = ado + len(data)
        if ado <= REG_DCTIME0 < end:
            self._latch_receive_times()
        touches_systime = ado < REG_DCSYSTIME + 8 and end > REG_DCSYSTIME
        for i, b in enumerate(data):
            a = ado + i
            if (
                not ro[a]
                and not (REG_DCTIME0 <= a < REG_DCTIME0 + 16)
                and not (REG_DCSYSTIME <= a < REG_DCSYSTIME + 8)
            ):
                mem[a] = b
        if touches_systime and ado <= REG_DCSYSTIME:
            self._system_time_written(data[REG_DCSYSTIME - ado : REG_DCSYSTIME - ado + 8])
        if ado < REG_RXERR + 0x10 and end > REG_RXERR:
            mem[REG_RXERR : REG_RXERR + 0x10] = bytes(0x10)
        if ado < REG_FMMU0 + 16 * N_FMMU and end > REG_FMMU0:
            self._fmmu_dirty = True
        if ado < REG_SM0 + 8 * N_SM and end > REG_SM0:
            self._sm_dirty = True
            self._check_repeat(ado, end)
        if ado < REG_EEPCTL + 2 and end > REG_EEPCTL:
            self._eeprom_command()
        if ado <= REG_ALCTL < end:
            self._al_control(mem[REG_ALCTL])

    def count_rx_error(self) -> None:
        """A frame the ESC could not parse (a real one counts CRC and framing errors)."""
        mem = self.mem
        mem[REG_RXERR] = min(mem[REG_RXERR] + 1, 0xFF)  # invalid frame counter port 0

    def _system_time(self, t: int | None = None) -> int:
        """Local time + system time offset (0x0920), plus the system time delay (0x0928):
        the ESC's drift control as converged, so every slave's system time is the reference
        clock's at the same instant (all slaves here run on one host clock, so there is no
        drift to control)."""
        (off,) = _U64.unpack_from(self.mem, REG_DCSYSOFFSET)
        (delay,) = _U32.unpack_from(self.mem, REG_DCSYSDELAY)
        return (self.local_time_ns(t) + off + delay) & 0xFFFFFFFFFFFFFFFF

    def _latch_receive_times(self) -> None:
        mem = self.mem
        t0 = self.local_time_ns(self.frame_time_ns)
        _U32.pack_into(mem, REG_DCTIME0, t0 & 0xFFFFFFFF)
        t1 = self.local_time_ns(self.return_time_ns) if self.has_next else t0
        _U32.pack_into(mem, REG_DCTIME0 + 4, t1 & 0xFFFFFFFF)
        _U64.pack_into(mem, REG_DCSOF, t0 & 0xFFFFFFFFFFFFFFFF)

    def _system_time_written(self, data: bytes) -> None:
        """A system time written to 0x0910 (the reference clock's, by the master's ARMW/FRMW):
        0x092C gets the local copy minus the received time plus the system time delay, bit 31
        set when the local copy is the smaller (ETG.1000.4 / ESC datasheet section DC)."""
        if len(data) < 4:
            return
        mine = self._system_time(self.frame_time_ns or None)
        (delay,) = _U32.unpack_from(self.mem, REG_DCSYSDELAY)
        got = (
            _U32.unpack_from(data.ljust(8, b"\x00"), 0)[0] if len(data) < 8 else _U64.unpack_from(data, 0)[0]
        ) + delay
        if len(data) >= 8:
            diff = mine - got
        else:
            diff = ((mine & 0xFFFFFFFF) - (got & 0xFFFFFFFF) + 2**31) % 2**32 - 2**31
        mag = min(abs(diff), 0x7FFFFFFF)
        _U32.pack_into(self.mem, REG_DCSYSDIFF, mag | (0x80000000 if diff < 0 else 0))

    def _check_repeat(self, ado: int, end: int) -> None:
        a = REG_SM0 + 8 + 6  # SM1 activate: bit 1 repeat request
        if ado <= a < end:
            mem = self.mem
            req = mem[a] & 0x02
            ack = mem[a + 1] & 0x02
            if req != ack:
                # repeat: the master lost the last mailbox it read; offer it again
                if self._mbx_last:
                    if self._mbx_in_full:
                        self._mbx_out.insert(0, self._mbx_current)
                        self._mbx_in_full = False
                    self._mbx_out.insert(0, self._mbx_last)
                    self._load_mailbox()
                mem[a + 1] = (mem[a + 1] & ~0x02) | req

    def _eeprom_command(self) -> None:
        mem = self.mem
        (ctl,) = _U16.unpack_from(mem, REG_EEPCTL)
        cmd = (ctl >> 8) & 0x07
        status = EEP_STAT_R64 | (ctl & 0x0001)
        (addr,) = _U32.unpack_from(mem, REG_EEPADR)
        if cmd == EEP_CMD_READ:
            b = 2 * addr
            data = bytes(self.sii[b : b + 8]).ljust(8, b"\xff")
            mem[REG_EEPDAT : REG_EEPDAT + 8] = data
        elif cmd == EEP_CMD_WRITE:
            if ctl & 0x0001 and 2 * addr + 2 <= len(self.sii):
                self.sii[2 * addr : 2 * addr + 2] = mem[REG_EEPDAT : REG_EEPDAT + 2]
            else:
                status |= EEP_STAT_CMD_ERROR
        elif cmd not in (0, EEP_CMD_RELOAD):
            status |= EEP_STAT_CMD_ERROR
        _U16.pack_into(mem, REG_EEPCTL, status)

    # -- AL state machine -------------------------------------------------------------------
    def _put_al(self) -> None:
        _U16.pack_into(self.mem, REG_ALSTAT, self.al | (AL_ERROR_FLAG if self.al_error else 0))
        _U16.pack_into(self.mem, REG_ALSTATCODE, self.al_code)

    def _set_state(self, new: int, code: int = 0) -> None:
        old = self.al
        if code:
            self.al_error = True
            self.al_code = code
            self.counters["al_errors"] += 1
            log.info(
                "slave %#06x: %s -> %s + ERROR, AL status code %#06x (%s)",
                self.station_address,
                AL_STATE_NAMES.get(old),
                AL_STATE_NAMES.get(new),
                code,
                al_status_text(code),
            )
        self.al = new
        sm2 = REG_SM0 + 2 * 8 + 7
        # a slave in SAFE-OP with an error stops taking outputs: SM2 deactivated by the PDI
        if self.al_error and new == AL_SAFEOP:
            self.mem[sm2] |= 0x01
        else:
            self.mem[sm2] &= ~0x01
        self._sm_dirty = True
        if new == AL_OP and old != AL_OP:
            self._wd_last = self.clock_ns()
            self.mem[REG_WD_STAT_PD] = 1
        if new <= AL_INIT:
            self._mbx_out.clear()
            self._mbx_in_full = False
            self._mbx_last = self._mbx_current = b""
            for k in (0, 1):
                self._set_sm_status(k, False)
        self._put_al()
        if old != new or code:
            self.app.al_state_changed(old, new, code)

    def _al_control(self, ctl: int) -> None:
        req, ack = ctl & 0x0F, bool(ctl & AL_ACK)
        cur = self.al
        if ack:
            self.al_error = False
            self.al_code = 0
        elif self.al_error and req > cur:
            self._put_al()
            return  # an error must be acknowledged before going up
        if req not in AL_STATE_NAMES:
            return self._set_state(cur, ALERR_UNKNOWN_STATE)
        if req == AL_BOOT:
            return self._set_state(cur, ALERR_BOOT_NOT_SUPPORTED)
        if req == cur:
            return self._set_state(cur)
        if req < cur:
            return self._set_state(req)
        if req == AL_PREOP:
            if cur != AL_INIT:
                return self._set_state(cur, ALERR_INVALID_STATE_CHANGE)
            if not self._mailbox_ok():
                return self._set_state(cur, ALERR_INVALID_MBX_CONFIG)
            return self._set_state(AL_PREOP)
        if req == AL_SAFEOP:
            if cur != AL_PREOP:
                return self._set_state(cur, ALERR_INVALID_STATE_CHANGE)
            code = self._process_data_config()
            return self._set_state(AL_PREOP if code else AL_SAFEOP, code)
        if req == AL_OP:
            if cur != AL_SAFEOP:
                return self._set_state(cur, ALERR_INVALID_STATE_CHANGE)
            return self._set_state(AL_OP)
        return None

    def _mailbox_ok(self) -> bool:
        for n, (start, size), writes in ((0, self.desc.mailbox_out, True), (1, self.desc.mailbox_in, False)):
            s = self._sm(n)
            if (
                s is None
                or not s.enabled
                or not s.mailbox
                or s.ecat_writes != writes
                or s.start != start
                or s.end - s.start != size
            ):
                return False
        return True

    def _process_data_config(self) -> int:
        rx = self.od.pdo_layout(odm.RXPDO, odm.SM2_ASSIGN)
        tx = self.od.pdo_layout(odm.TXPDO, odm.SM3_ASSIGN)
        for n, layout, writes, err in (
            (2, rx, True, ALERR_INVALID_OUTPUT_CONFIG),
            (3, tx, False, ALERR_INVALID_INPUT_CONFIG),
        ):
            size = sum(b for _, _, b in layout) // 8
            s = self._sm(n)
            if size == 0:
                continue
            if s is None or not s.enabled or s.mailbox or s.ecat_writes != writes or s.end - s.start != size:
                return err
        return self.app.configure(rx, tx)

    # -- mailbox --------------------------------------------------------------------------
    def _set_sm_status(self, n: int, full: bool) -> None:
        a = REG_SM0 + 8 * n + 5
        self.mem[a] = (self.mem[a] | 0x08) if full else (self.mem[a] & ~0x08)

    def _mailbox_written(self, sm: _SmArea) -> None:
        self.counters["mailbox_in"] += 1
        mbx = bytes(self.mem[sm.start : sm.end])
        self._mbx_out.extend(self.coe.handle(mbx))  # the PDI reads SM0 at once: empty again
        if not self._mbx_in_full:
            self._load_mailbox()

    def _load_mailbox(self) -> None:
        s = self._sm(1)
        if not self._mbx_out or s is None:
            return
        m = self._mbx_out.pop(0)
        self.mem[s.start : s.end] = m[: s.end - s.start].ljust(s.end - s.start, b"\x00")
        self._mbx_current = m
        self._mbx_in_full = True
        self._set_sm_status(1, True)
        self.counters["mailbox_out"] += 1

    # -- watchdog ---------------------------------------------------------------------------
    def watchdog_ns(self) -> int:
        (div,) = _U16.unpack_from(self.mem, REG_WD_DIV)
        (t,) = _U16.unpack_from(self.mem, REG_WD_TIME_PD)
        return t * (div + 2) * WD_CLOCK_NS

    def check_watchdog(self, now_ns: int | None = None) -> bool:
        """The process data watchdog in OP: True when it expired now (OP -> SAFE-OP + ERROR,
        AL status code 0x001B)."""
        if self.al != AL_OP:
            return False
        sm = self._sm(2)
        wd = self.watchdog_ns()
        if sm is None or not sm.ctrl & 0x40 or wd == 0:
            return False
        now = self.clock_ns() if now_ns is None else now_ns
        if now - self._wd_last <= wd:
            return False
        self.mem[REG_WD_STAT_PD] = 0
        self.mem[REG_WD_CNT_PD] = min(self.mem[REG_WD_CNT_PD] + 1, 0xFF)
        self.counters["watchdog_trips"] += 1
        self._set_state(AL_SAFEOP, ALERR_SM_WATCHDOG)
        return True
