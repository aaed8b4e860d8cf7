"""CoE over the mailbox (ETG.1000.6): SDO upload/download (expedited, normal, segmented),
SDO abort, and SDO information (OD list, object description, entry description).

:class:`CoeServer.handle` takes one mailbox written by the master into SM0 (mailbox header
+ data) and returns the mailboxes to put into SM1, in order. Mailbox header (6 bytes): length
of the data, address, channel/priority, type (low nibble; 3 = CoE) and counter (bits 4-6).
CoE header (2 bytes): number (9 bits), service (bits 12-15; 2 SDO request, 3 SDO response,
8 SDO information).
"""

from __future__ import annotations

import logging
import struct

from grc_hil.bus.esc import od as odm

log = logging.getLogger(__name__)

MBX_HDR = struct.Struct("<HHBB")
MBX_TYPE_ERR, MBX_TYPE_COE = 0x00, 0x03
MBX_ERR_UNSUPPORTED_PROTOCOL = 0x0002
MBX_ERR_INVALID_HEADER = 0x0005

COE_SDO_REQ, COE_SDO_RES, COE_SDO_INFO = 2, 3, 8
INFO_ODLIST_REQ, INFO_ODLIST_RES = 1, 2
INFO_OD_REQ, INFO_OD_RES = 3, 4
INFO_OE_REQ, INFO_OE_RES = 5, 6
INFO_ERROR = 7


class CoeServer:
    def __init__(
        self,
        od: odm.ObjectDictionary,
        mbx_out_size: int,
        mbx_in_size: int,
        al_state=lambda: 2,
        on_download=None,
    ):
        self.od = od
        self.out_size = mbx_out_size  # SM0: what the master may write
        self.in_size = mbx_in_size  # SM1: what one response may hold
        self.al_state = al_state
        #: called with (index, subindex) after a successful download
        self.on_download = on_download
        self._cnt = 0
        self._up: dict | None = None  # segmented upload in progress
        self._down: dict | None = None  # segmented download in progress
        self.stats = {
            "sdo_uploads": 0,
            "sdo_downloads": 0,
            "sdo_aborts": 0,
            "sdo_info": 0,
            "mailbox_errors": 0,
            "segments": 0,
        }

    # -- mailbox framing ----------------------------------------------------------------
    def _next_cnt(self) -> int:
        self._cnt = self._cnt % 7 + 1
        return self._cnt

    def _mbx(self, mtype: int, data: bytes) -> bytes:
        return MBX_HDR.pack(len(data), 0, 0, mtype | (self._next_cnt() << 4)) + data

    def _coe(self, service: int, body: bytes) -> bytes:
        return self._mbx(MBX_TYPE_COE, struct.pack("<H", service << 12) + body)

    def _mbx_error(self, detail: int) -> bytes:
        self.stats["mailbox_errors"] += 1
        return self._mbx(MBX_TYPE_ERR, struct.pack("<HH", 0x0001, detail))

    def _abort(self, index: int, sub: int, code: int) -> bytes:
        self.stats["sdo_aborts"] += 1
        self._up = self._down = None
        log.debug("SDO abort %#06x:%02x code %#010x", index, sub, code)
        # an abort is an unconfirmed request: CoE service 2 (SDO request), ETG.1000.6 5.6.2.7
        return self._coe(COE_SDO_REQ, struct.pack("<BHBI", 0x80, index, sub, code))

    # -- entry ------------------------------------------------------------------------
    def handle(self, mbx: bytes) -> list[bytes]:
        if len(mbx) < 6:
            return [self._mbx_error(MBX_ERR_INVALID_HEADER)]
        length, _addr, _chan, tc = MBX_HDR.unpack_from(mbx, 0)
        if length < 2 or 6 + length > len(mbx):
            return [self._mbx_error(MBX_ERR_INVALID_HEADER)]
        if tc & 0x0F != MBX_TYPE_COE:
            return [self._mbx_error(MBX_ERR_UNSUPPORTED_PROTOCOL)]
        data = mbx[6 : 6 + length]
        (hdr,) = struct.unpack_from("<H", data, 0)
        service = hdr >> 12
        if service == COE_SDO_REQ:
            r = self._sdo(data)
            return [r] if r else []
        if service == COE_SDO_INFO:
            self.stats["sdo_info"] += 1
            return self._info(data)
        return [self._mbx_error(MBX_ERR_UNSUPPORTED_PROTOCOL)]

    # -- SDO ----------------------------------------------------------------------------
    def _sdo(self, d: bytes) -> bytes:
        if len(d) < 3:
            return self._abort(0, 0, odm.ABORT_COMMAND)
        cmd = d[2]
        ccs = cmd >> 5
        if ccs in (0, 3):  # segments carry no index
            return self._download_segment(d, cmd) if ccs == 0 else self._upload_segment(cmd)
        if len(d) < 10:
            return self._abort(0, 0, odm.ABORT_COMMAND)
        index, sub = struct.unpack_from("<HB", d, 3)
        if ccs == 4:  # abort from the master
            self._up = self._down = None
            return b""
        if cmd & 0x10:  # complete access: not offered (General category)
            return self._abort(index, sub, odm.ABORT_UNSUPPORTED_ACCESS)
        if ccs == 2:
            return self._upload(index, sub)
        if ccs == 1:
            return self._download(d, cmd, index, sub)
        return self._abort(index, sub, odm.ABORT_COMMAND)

    def _upload(self, index: int, sub: int) -> bytes:
        self._up = self._down = None
        v = self.od.upload(index, sub)
        if isinstance(v, int):
            return self._abort(index, sub, v)
        self.stats["sdo_uploads"] += 1
        n = len(v)
        if n <= 4:
            cmd = 0x43 | ((4 - n) << 2)  # scs 2, expedited, size indicated
            return self._coe(COE_SDO_RES, struct.pack("<BHB", cmd, index, sub) + v.ljust(4, b"\x00"))
        room = self.in_size - 6 - 10
        first, rest = v[:room], v[room:]
        if rest:
            self._up = {"index": index, "sub": sub, "rest": rest, "toggle": 0}
        return self._coe(COE_SDO_RES, struct.pack("<BHBI", 0x41, index, sub, n) + first)

    def _upload_segment(self, cmd: int) -> bytes:
        up = self._up
        if up is None:
            return self._abort(0, 0, odm.ABORT_COMMAND)
        toggle = cmd & 0x10
        if toggle != up["toggle"]:
            return self._abort(up["index"], up["sub"], odm.ABORT_TOGGLE)
        room = self.in_size - 6 - 3
        seg, up["rest"] = up["rest"][:room], up["rest"][room:]
        last = not up["rest"]
        up["toggle"] ^= 0x10
        self.stats["segments"] += 1
        unused = 7 - len(seg) if len(seg) < 7 else 0
        out = bytes([toggle | (unused << 1) | (1 if last else 0)]) + seg.ljust(7, b"\x00")
        if last:
            self._up = None
        return self._coe(COE_SDO_RES, out)

    def _download(self, d: bytes, cmd: int, index: int, sub: int) -> bytes:
        self._up = self._down = None
        if cmd & 0x02:  # expedited
            n = 4 - ((cmd >> 2) & 0x03) if cmd & 0x01 else 4
            return self._finish_download(index, sub, bytes(d[6 : 6 + n]))
        if not cmd & 0x01:
            return self._abort(index, sub, odm.ABORT_COMMAND)
        (size,) = struct.unpack_from("<I", d, 6)
        data = bytes(d[10:])
        if len(data) >= size:
            return self._finish_download(index, sub, data[:size])
        e = self.od.entry(index, sub)
        if isinstance(e, int):
            return self._abort(index, sub, e)
        self._down = {"index": index, "sub": sub, "size": size, "data": bytearray(data), "toggle": 0}
        return self._coe(COE_SDO_RES, struct.pack("<BHBI", 0x60, index, sub, 0))

    def _download_segment(self, d: bytes, cmd: int) -> bytes:
        dn = self._down
        if dn is None:
            return self._abort(0, 0, odm.ABORT_COMMAND)
        toggle = cmd & 0x10
        if toggle != dn["toggle"]:
            return self._abort(dn["index"], dn["sub"], odm.ABORT_TOGGLE)
        seg = bytes(d[3:])
        if len(d) == 10:  # minimum segment: 7 bytes, `unused` of them padding
            seg = seg[: 7 - ((cmd >> 1) & 0x07)]
        dn["data"] += seg
        dn["toggle"] ^= 0x10
        self.stats["segments"] += 1
        if cmd & 0x01:  # last segment
            self._down = None
            if len(dn["data"]) != dn["size"]:
                return self._abort(dn["index"], dn["sub"], odm.ABORT_TYPE_LENGTH)
            code = self._write(dn["index"], dn["sub"], bytes(dn["data"]))
            if code:
                return self._abort(dn["index"], dn["sub"], code)
        return self._coe(COE_SDO_RES, bytes([0x20 | toggle]) + bytes(7))

    def _write(self, index: int, sub: int, data: bytes) -> int:
        code = self.od.download(index, sub, data, self.al_state())
        if code == 0:
            self.stats["sdo_downloads"] += 1
            if self.on_download is not None:
                self.on_download(index, sub)
        return code

    def _finish_download(self, index: int, sub: int, data: bytes) -> bytes:
        code = self._write(index, sub, data)
        if code:
            return self._abort(index, sub, code)
        return self._coe(COE_SDO_RES, struct.pack("<BHBI", 0x60, index, sub, 0))

    # -- SDO information ------------------------------------------------------------------
    def _info_mbx(self, opcode: int, frags: int, body: bytes, incomplete: bool = False) -> bytes:
        return self._coe(
            COE_SDO_INFO, struct.pack("<BBH", opcode | (0x80 if incomplete else 0), 0, frags) + body
        )

    def _info_error(self, code: int) -> list[bytes]:
        self.stats["sdo_aborts"] += 1
        return [self._info_mbx(INFO_ERROR, 0, struct.pack("<I", code))]

    def _info(self, d: bytes) -> list[bytes]:
        if len(d) < 6:
            return self._info_error(odm.ABORT_COMMAND)
        opcode = d[2] & 0x7F
        body = d[6:]
        if opcode == INFO_ODLIST_REQ and len(body) >= 2:
            (lt,) = struct.unpack_from("<H", body, 0)
            if lt == 0:
                counts = [len(self.od.indices(t)) for t in (1, 2, 3, 4, 5)]
                return [self._info_mbx(INFO_ODLIST_RES, 0, struct.pack("<6H", 0, *counts))]
            payload = struct.pack("<H", lt) + b"".join(struct.pack("<H", i) for i in self.od.indices(lt))
            room = (self.in_size - 6 - 6) & ~1
            chunks = [payload[i : i + room] for i in range(0, len(payload), room)] or [b""]
            n = len(chunks)
            return [
                self._info_mbx(INFO_ODLIST_RES, n - 1 - k, c, incomplete=k < n - 1)
                for k, c in enumerate(chunks)
            ]
        if opcode == INFO_OD_REQ and len(body) >= 2:
            (index,) = struct.unpack_from("<H", body, 0)
            o = self.od.objects.get(index)
            if o is None:
                return self._info_error(odm.ABORT_NO_OBJECT)
            name = o.name.encode()[: self.in_size - 6 - 12]
            return [
                self._info_mbx(
                    INFO_OD_RES, 0, struct.pack("<HHBB", index, o.dtype, o.max_subindex, o.code) + name
                )
            ]
        if opcode == INFO_OE_REQ and len(body) >= 4:
            index, sub, _vi = struct.unpack_from("<HBB", body, 0)
            e = self.od.entry(index, sub)
            if isinstance(e, int):
                return self._info_error(e)
            name = e.name.encode()[: self.in_size - 6 - 16]
            return [
                self._info_mbx(
                    INFO_OE_RES, 0, struct.pack("<HBBHHH", index, sub, 0, e.dtype, e.bits, e.access) + name
                )
            ]
        return self._info_error(odm.ABORT_COMMAND)
