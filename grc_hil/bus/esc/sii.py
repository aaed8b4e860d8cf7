"""The SII EEPROM image of an emulated slave (ETG.2010), generated from its description.

Words 0x0000-0x003F: ESC configuration area (PDI control, station alias, CRC-8 checksum over
words 0-6), identity (vendor id, product code, revision, serial number), the bootstrap and
standard mailbox offsets and sizes, the mailbox protocols (CoE), EEPROM size and version.
From word 0x0040 the categories: Strings (10), General (30), FMMU (40), SyncM (41),
TXPDO (50), RXPDO (51), End (0xFFFF).
"""

from __future__ import annotations

import struct

from grc_hil.bus.esc.device import COE_TYPES, SlaveDescription

CAT_STRINGS, CAT_GENERAL, CAT_FMMU, CAT_SYNCM = 10, 30, 40, 41
CAT_TXPDO, CAT_RXPDO, CAT_END = 50, 51, 0xFFFF

MBX_PROTO_COE = 0x0004
#: General category CoE details: SDO, SDO information, PDO assign, PDO configuration
COE_DETAILS = 0x01 | 0x02 | 0x04 | 0x08

# ESC control register values of the sync managers (ETG.1000.4 register 0x0804)
SM_MBX_OUT_CTRL = 0x26  # mailbox, ECAT writes, PDI interrupt
SM_MBX_IN_CTRL = 0x22  # mailbox, ECAT reads, PDI interrupt
SM_OUTPUTS_CTRL = 0x64  # 3-buffer, ECAT writes, PDI interrupt, watchdog trigger
SM_INPUTS_CTRL = 0x20  # 3-buffer, ECAT reads, PDI interrupt
SM_TYPE_MBX_OUT, SM_TYPE_MBX_IN, SM_TYPE_OUTPUTS, SM_TYPE_INPUTS = 1, 2, 3, 4


def crc8(data: bytes) -> int:
    """ETG.2010 checksum of words 0-6: CRC-8, polynomial x^8 + x^2 + x + 1, initial 0xFF."""
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


class _Strings:
    def __init__(self):
        self.items: list[bytes] = []

    def index(self, s: str) -> int:
        b = s.encode("ascii", "replace")[:255]
        if b not in self.items:
            if len(self.items) >= 255:
                return 0
            self.items.append(b)
        return self.items.index(b) + 1

    def data(self) -> bytes:
        out = bytearray([len(self.items)])
        for b in self.items:
            out += bytes([len(b)]) + b
        return bytes(out)


def _category(cat: int, data: bytes) -> bytes:
    if len(data) % 2:
        data += b"\x00"
    return struct.pack("<HH", cat, len(data) // 2) + data


def pdo_sizes(desc: SlaveDescription) -> tuple[int, int]:
    return desc.image.out_size, desc.image.in_size


def build_sii(desc: SlaveDescription, serial: int = 0, alias: int = 0) -> bytes:
    esc = desc.esc
    head = bytearray(128)
    struct.pack_into("<HHHHH", head, 0, int(esc.get("pdi_control", 0x05)), 0, 0, 0, alias)
    struct.pack_into("<H", head, 14, crc8(bytes(head[:14])))
    struct.pack_into("<IIII", head, 0x08 * 2, desc.vendor_id, desc.product_code, desc.revision, serial)
    (mo, ms), (mi, mis) = desc.mailbox_out, desc.mailbox_in
    struct.pack_into("<HHHH", head, 0x14 * 2, mo, ms, mi, mis)  # bootstrap mailbox
    struct.pack_into("<HHHH", head, 0x18 * 2, mo, ms, mi, mis)  # standard mailbox
    struct.pack_into("<H", head, 0x1C * 2, MBX_PROTO_COE)
    struct.pack_into("<HH", head, 0x3E * 2, 0x000F, 1)  # 16 kbit, version 1

    strings = _Strings()
    name_i = strings.index(desc.name)
    group_i = strings.index(desc.group)
    order_i = strings.index(f"{desc.kind}")
    general = bytearray(32)
    general[0], general[1], general[2], general[3] = group_i, 0, order_i, name_i
    general[5] = COE_DETAILS
    general[9] = 1  # one CiA 402 (DS402) channel
    struct.pack_into("<h", general, 12, 0)  # current on E-Bus: none
    struct.pack_into("<H", general, 16, 0x0011)  # physical ports: 0 and 1 MII (Y)

    out_size, in_size = pdo_sizes(desc)
    syncm = b"".join(
        struct.pack("<HHBBBB", start, size, ctrl, 0, 1, typ)
        for start, size, ctrl, typ in (
            (mo, ms, SM_MBX_OUT_CTRL, SM_TYPE_MBX_OUT),
            (mi, mis, SM_MBX_IN_CTRL, SM_TYPE_MBX_IN),
            (desc.sm2_start, out_size, SM_OUTPUTS_CTRL, SM_TYPE_OUTPUTS),
            (desc.sm3_start, in_size, SM_INPUTS_CTRL, SM_TYPE_INPUTS),
        )
    )
    fmmu = bytes([1, 2, 3, 0xFF])  # outputs, inputs, SM status, unused

    def pdo(index: int, sm: int, name: str, entries) -> bytes:
        b = bytearray(struct.pack("<HBBBBH", index, len(entries), sm, 0, strings.index(name), 0))
        for e in entries:
            dtype, bits, _ = COE_TYPES[e.type]
            b += struct.pack("<HBBBBH", e.index, e.subindex, strings.index(e.name), dtype, bits, 0)
        return bytes(b)

    tx = pdo(0x1A00, 3, "Inputs", desc.tx_entries)
    rx = pdo(0x1600, 2, "Outputs", desc.rx_entries)
    body = (
        _category(CAT_STRINGS, strings.data())
        + _category(CAT_GENERAL, bytes(general))
        + _category(CAT_FMMU, fmmu)
        + _category(CAT_SYNCM, syncm)
        + _category(CAT_TXPDO, tx)
        + _category(CAT_RXPDO, rx)
        + struct.pack("<H", CAT_END)
    )
    image = bytes(head) + body
    size = 2048
    if len(image) > size:
        raise ValueError(f"SII image of {len(image)} bytes exceeds {size}")
    return image + b"\xff" * (size - len(image))


def parse_categories(sii: bytes) -> dict[int, bytes]:
    """Category type -> data (the first of each type); for tests and tools."""
    out: dict[int, bytes] = {}
    pos = 0x80
    while pos + 4 <= len(sii):
        cat, words = struct.unpack_from("<HH", sii, pos)
        if cat == CAT_END:
            break
        out.setdefault(cat, sii[pos + 4 : pos + 4 + 2 * words])
        pos += 4 + 2 * words
    return out


def parse_strings(data: bytes) -> list[str]:
    n, pos, out = data[0], 1, []
    for _ in range(n):
        ln = data[pos]
        out.append(data[pos + 1 : pos + 1 + ln].decode("ascii"))
        pos += 1 + ln
    return out
