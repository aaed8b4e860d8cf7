"""The CoE object dictionary of an emulated CiA 402 device (ETG.1000.6, CiA 301/402).

Communication area: 0x1000 device type, 0x1008 device name, 0x1018 identity, 0x1600/0x1A00
PDO mapping, 0x1C00 sync manager communication types, 0x1C12/0x1C13 PDO assignment. Device
area: the objects of the description (:mod:`.device`). Values are raw integers (floats
for REAL32, bytes for strings); :meth:`ObjectDictionary.encode`/``decode`` use the
entry's data type. The PDO mapping objects are writable in PRE-OP only, entries only while
subindex 0 is 0, as ETG.1020 asks; the ESC builds its process data layout from them when it
leaves PRE-OP (:meth:`ObjectDictionary.pdo_layout`).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Any

from grc_hil.bus.esc.device import COE_TYPES, DT_VISIBLE_STRING, SlaveDescription

# SDO abort codes (ETG.1000.6 table 41)
ABORT_TOGGLE = 0x05030000
ABORT_TIMEOUT = 0x05040000
ABORT_COMMAND = 0x05040001
ABORT_UNSUPPORTED_ACCESS = 0x06010000
ABORT_WRITE_ONLY = 0x06010001
ABORT_READ_ONLY = 0x06010002
ABORT_SUBINDEX0_NOT_ZERO = 0x06010003
ABORT_NO_OBJECT = 0x06020000
ABORT_NOT_MAPPABLE = 0x06040041
ABORT_PDO_LENGTH = 0x06040042
ABORT_TYPE_LENGTH = 0x06070010
ABORT_TOO_LONG = 0x06070012
ABORT_TOO_SHORT = 0x06070013
ABORT_NO_SUBINDEX = 0x06090011
ABORT_VALUE_RANGE = 0x06090030
ABORT_GENERAL = 0x08000000
ABORT_STATE = 0x08000022

DT_UNSIGNED8, DT_UNSIGNED16, DT_UNSIGNED32 = 0x0005, 0x0006, 0x0007
DT_PDO_MAPPING, DT_IDENTITY = 0x0021, 0x0023
OC_VAR, OC_ARRAY, OC_RECORD = 7, 8, 9

#: object access bits of the SDO information entry description (ETG.1000.6 table 50)
ACC_READ = 0x0007  # read in PRE-OP, SAFE-OP, OP
ACC_WRITE_PREOP = 0x0008
ACC_WRITE = 0x0038  # write in PRE-OP, SAFE-OP, OP
ACC_RXPDO, ACC_TXPDO = 0x0040, 0x0080

_STRUCT = {
    0x0001: "B",
    0x0002: "b",
    0x0003: "h",
    0x0004: "i",
    0x0005: "B",
    0x0006: "H",
    0x0007: "I",
    0x0008: "f",
    0x001B: "Q",
}

MAX_PDO_ENTRIES = 32
MAX_STRING = 512
RXPDO, TXPDO = 0x1600, 0x1A00
SM2_ASSIGN, SM3_ASSIGN = 0x1C12, 0x1C13


@dataclass
class Entry:
    subindex: int
    name: str
    dtype: int
    bits: int
    access: int
    value: Any = 0

    @property
    def readable(self) -> bool:
        return bool(self.access & ACC_READ)


@dataclass
class Object:
    index: int
    name: str
    code: int  # OC_VAR, OC_ARRAY, OC_RECORD
    dtype: int
    entries: dict[int, Entry] = field(default_factory=dict)
    #: where an image entry maps it: the canonical signal, if any
    signal: str | None = None
    pdo: str | None = None  # rx | tx

    @property
    def max_subindex(self) -> int:
        return 0 if self.code == OC_VAR else max(self.entries)


def _var(index, name, dtype, bits, access, value, pdo=None, signal=None) -> Object:
    return Object(index, name, OC_VAR, dtype, {0: Entry(0, name, dtype, bits, access, value)}, signal, pdo)


class ObjectDictionary:
    def __init__(self, desc: SlaveDescription, serial: int = 0):
        self.desc = desc
        self.objects: dict[int, Object] = {}
        add = self._add
        add(_var(0x1000, "Device type", DT_UNSIGNED32, 32, ACC_READ, desc.device_type))
        name = desc.name.encode()
        add(_var(0x1008, "Device name", DT_VISIBLE_STRING, 8 * len(name), ACC_READ, name))
        ident = Object(0x1018, "Identity", OC_RECORD, DT_IDENTITY)
        for sub, nm, v in (
            (1, "Vendor ID", desc.vendor_id),
            (2, "Product code", desc.product_code),
            (3, "Revision", desc.revision),
            (4, "Serial number", serial),
        ):
            ident.entries[sub] = Entry(sub, nm, DT_UNSIGNED32, 32, ACC_READ, v)
        ident.entries[0] = Entry(0, "Number of entries", DT_UNSIGNED8, 8, ACC_READ, 4)
        add(ident)
        for base, nm, entries in (
            (RXPDO, "RxPDO mapping", desc.rx_entries),
            (TXPDO, "TxPDO mapping", desc.tx_entries),
        ):
            o = Object(base, nm, OC_RECORD, DT_PDO_MAPPING)
            rw = ACC_READ | ACC_WRITE_PREOP
            o.entries[0] = Entry(0, "Number of entries", DT_UNSIGNED8, 8, rw, len(entries))
            for sub in range(1, MAX_PDO_ENTRIES + 1):
                v = 0
                if sub <= len(entries):
                    e = entries[sub - 1]
                    v = (e.index << 16) | (e.subindex << 8) | COE_TYPES[e.type][1]
                o.entries[sub] = Entry(sub, f"Mapping entry {sub}", DT_UNSIGNED32, 32, rw, v)
            add(o)
        smt = Object(0x1C00, "Sync manager type", OC_ARRAY, DT_UNSIGNED8)
        smt.entries[0] = Entry(0, "Number of sync managers", DT_UNSIGNED8, 8, ACC_READ, 4)
        for sub, t in ((1, 1), (2, 2), (3, 3), (4, 4)):
            smt.entries[sub] = Entry(sub, f"SM{sub - 1} type", DT_UNSIGNED8, 8, ACC_READ, t)
        add(smt)
        for idx, nm, pdo in (
            (SM2_ASSIGN, "SM2 PDO assignment", RXPDO),
            (SM3_ASSIGN, "SM3 PDO assignment", TXPDO),
        ):
            o = Object(idx, nm, OC_ARRAY, DT_UNSIGNED16)
            rw = ACC_READ | ACC_WRITE_PREOP
            o.entries[0] = Entry(0, "Number of assigned PDOs", DT_UNSIGNED8, 8, rw, 1)
            o.entries[1] = Entry(1, "PDO 1", DT_UNSIGNED16, 16, rw, pdo)
            add(o)
        # manufacturer-specific strings longer than a mailbox (segmented SDO transfers):
        # what the process image maps, and a tag the operator may write (e.g. the axis name)
        text = "; ".join(
            f"{e.index:#06x}:{e.subindex} {e.name} {e.type}" for e in desc.image.outputs + desc.image.inputs
        ).encode()
        add(_var(0x2FFF, "Process image", DT_VISIBLE_STRING, 8 * len(text), ACC_READ, text))
        add(_var(0x2FFE, "Application tag", DT_VISIBLE_STRING, 0, ACC_READ | ACC_WRITE, b""))
        for spec in desc.objects:
            dtype, bits, _ = COE_TYPES[spec.type]
            acc = ACC_READ | (ACC_WRITE if spec.access == "rw" else 0)
            acc |= ACC_RXPDO if spec.pdo == "rx" else ACC_TXPDO if spec.pdo == "tx" else 0
            default = float(spec.default) if spec.type == "f32" else int(spec.default)
            add(_var(spec.index, spec.name, dtype, bits, acc, default, spec.pdo, spec.unit))

    def _add(self, o: Object) -> None:
        self.objects[o.index] = o

    # -- access ---------------------------------------------------------------------------
    def entry(self, index: int, sub: int) -> Entry | int:
        """The entry, or an abort code."""
        o = self.objects.get(index)
        if o is None:
            return ABORT_NO_OBJECT
        e = o.entries.get(sub)
        if e is None:
            return ABORT_NO_SUBINDEX
        return e

    def get(self, index: int, sub: int = 0):
        return self.objects[index].entries[sub].value

    def set(self, index: int, sub: int, value) -> None:
        self.objects[index].entries[sub].value = value

    @staticmethod
    def encode(e: Entry) -> bytes:
        if e.dtype == DT_VISIBLE_STRING:
            return bytes(e.value)
        return struct.pack("<" + _STRUCT[e.dtype], e.value)

    def upload(self, index: int, sub: int) -> bytes | int:
        e = self.entry(index, sub)
        if isinstance(e, int):
            return e
        if not e.readable:
            return ABORT_WRITE_ONLY
        return self.encode(e)

    def download(self, index: int, sub: int, data: bytes, al_state: int) -> int:
        """Write an entry from an SDO download; 0 or an abort code."""
        e = self.entry(index, sub)
        if isinstance(e, int):
            return e
        preop = al_state == 2
        if not (e.access & ACC_WRITE or (e.access & ACC_WRITE_PREOP and preop)):
            return ABORT_STATE if e.access & ACC_WRITE_PREOP else ABORT_READ_ONLY
        if e.dtype == DT_VISIBLE_STRING:
            if len(data) > MAX_STRING:
                return ABORT_TOO_LONG
            e.value, e.bits = bytes(data), 8 * len(data)
            return 0
        size = e.bits // 8
        if len(data) != size:
            return ABORT_TOO_LONG if len(data) > size else ABORT_TOO_SHORT
        (v,) = struct.unpack("<" + _STRUCT[e.dtype], data)
        if index in (RXPDO, TXPDO, SM2_ASSIGN, SM3_ASSIGN):
            code = self._check_pdo_write(index, sub, v)
            if code:
                return code
        e.value = v
        return 0

    def _check_pdo_write(self, index: int, sub: int, v: int) -> int:
        o = self.objects[index]
        if sub == 0:
            limit = 1 if index in (SM2_ASSIGN, SM3_ASSIGN) else MAX_PDO_ENTRIES
            if v > limit:
                return ABORT_VALUE_RANGE
            if index in (RXPDO, TXPDO):
                bits = 0
                for s in range(1, v + 1):
                    code = self._check_mapping(index, o.entries[s].value)
                    if code:
                        return code
                    bits += o.entries[s].value & 0xFF
                if bits % 8 or bits // 8 > 0x300:
                    return ABORT_PDO_LENGTH
            elif v == 1 and o.entries[1].value != (RXPDO if index == SM2_ASSIGN else TXPDO):
                return ABORT_VALUE_RANGE
            return 0
        if o.entries[0].value != 0:
            return ABORT_SUBINDEX0_NOT_ZERO  # ETG.1020: clear the count first
        if index in (SM2_ASSIGN, SM3_ASSIGN) and v != (RXPDO if index == SM2_ASSIGN else TXPDO):
            return ABORT_VALUE_RANGE  # one fixed PDO per direction
        return 0

    def _check_mapping(self, pdo: int, m: int) -> int:
        idx, sub, bits = m >> 16, (m >> 8) & 0xFF, m & 0xFF
        if idx == 0:  # padding (a gap of `bits` bits)
            return 0
        e = self.entry(idx, sub)
        if isinstance(e, int):
            return ABORT_NOT_MAPPABLE
        need = ACC_RXPDO if pdo == RXPDO else ACC_TXPDO
        if not e.access & need:
            return ABORT_NOT_MAPPABLE
        if e.bits != bits:
            return ABORT_PDO_LENGTH
        return 0

    def pdo_layout(self, pdo: int, assign: int) -> list[tuple[int, int, int]]:
        """(index, subindex, bits) of the assigned PDO's entries; [] if unassigned."""
        if self.get(assign, 0) == 0:
            return []
        o = self.objects[pdo]
        out = []
        for s in range(1, o.entries[0].value + 1):
            m = o.entries[s].value
            out.append((m >> 16, (m >> 8) & 0xFF, m & 0xFF))
        return out

    # -- SDO information --------------------------------------------------------------------
    def indices(self, list_type: int) -> list[int]:
        """Object list of an SDO information OD list request (1 all, 2 RxPDO- and 3
        TxPDO-mappable, 4 backup, 5 settings)."""
        if list_type == 1:
            return sorted(self.objects)
        bit = {2: ACC_RXPDO, 3: ACC_TXPDO}.get(list_type)
        if bit is None:
            return []
        return sorted(i for i, o in self.objects.items() if any(e.access & bit for e in o.entries.values()))


def struct_code(dtype: int) -> str:
    return _STRUCT[dtype]
