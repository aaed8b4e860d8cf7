"""The EtherCAT Slave Information file (ESI, ETG.2000) of the emulated devices.

Generated from the same description as their SII EEPROM and object dictionary
(``drivers/esc.yaml`` + the process images), so a configuration tool that imports
``drivers/grc_hil_esi.xml`` sees the vendor, product codes, sync managers, PDOs and objects
the emulated slaves report on the wire.

    python -m grc_hil.bus.esc.esi            # print it
    python -m grc_hil.bus.esc.esi --write    # regenerate drivers/grc_hil_esi.xml
    python -m grc_hil.bus.esc.esi --check    # exit 1 if the file in drivers/ is out of date
"""

from __future__ import annotations

import os
import sys
import xml.etree.ElementTree as ET

from grc_hil.bus.esc import od as odm
from grc_hil.bus.esc.device import COE_TYPES, SlaveDescription, load_descriptions
from grc_hil.bus.esc.sii import (
    SM_INPUTS_CTRL,
    SM_MBX_IN_CTRL,
    SM_MBX_OUT_CTRL,
    SM_OUTPUTS_CTRL,
    build_sii,
)
from grc_hil.bus.spec import drivers_dir

ESI_FILE = "grc_hil_esi.xml"

_TYPE_NAMES = {
    0x0001: "BOOL",
    0x0002: "SINT",
    0x0003: "INT",
    0x0004: "DINT",
    0x0005: "USINT",
    0x0006: "UINT",
    0x0007: "UDINT",
    0x0008: "REAL",
    0x0009: "STRING",
}


def _hex(v: int, digits: int = 4) -> str:
    return f"#x{v:0{digits}X}"


def _sub(parent: ET.Element, tag: str, text=None, **attrs) -> ET.Element:
    e = ET.SubElement(parent, tag, {k: str(v) for k, v in attrs.items()})
    if text is not None:
        e.text = str(text)
    return e


def _type_name(e: odm.Entry) -> str:
    if e.dtype == odm.DT_VISIBLE_STRING:
        return f"STRING({max(1, e.bits // 8)})"
    return _TYPE_NAMES[e.dtype]


def _access(e: odm.Entry) -> str:
    return "rw" if e.access & (odm.ACC_WRITE | odm.ACC_WRITE_PREOP) else "ro"


def _default(e: odm.Entry) -> str:
    return odm.ObjectDictionary.encode(e).hex().upper()


def _dictionary(profile: ET.Element, od: odm.ObjectDictionary) -> None:
    d = _sub(profile, "Dictionary")
    types = _sub(d, "DataTypes")
    used: dict[str, int] = {}
    for o in od.objects.values():
        for e in o.entries.values():
            used.setdefault(_type_name(e), e.bits)
    for name, bits in sorted(used.items()):
        t = _sub(types, "DataType")
        _sub(t, "Name", name)
        _sub(t, "BitSize", bits)
    objs = _sub(d, "Objects")
    for o in od.objects.values():
        x = _sub(objs, "Object")
        _sub(x, "Index", _hex(o.index))
        _sub(x, "Name", o.name)
        if o.code == odm.OC_VAR:
            e = o.entries[0]
            _sub(x, "Type", _type_name(e))
            _sub(x, "BitSize", e.bits)
            info = _sub(x, "Info")
            _sub(info, "DefaultData", _default(e))
            flags = _sub(x, "Flags")
            _sub(flags, "Access", _access(e))
            if e.access & odm.ACC_RXPDO:
                _sub(flags, "PdoMapping", "R")
            elif e.access & odm.ACC_TXPDO:
                _sub(flags, "PdoMapping", "T")
            continue
        dt = f"DT{o.index:04X}"
        _sub(x, "Type", dt)
        # DT of a record or array: subindex 0 (8 bits, padded to 16) then the entries
        size = 16 + sum(e.bits for s, e in o.entries.items() if s)
        _sub(x, "BitSize", size)
        t = _sub(types, "DataType")
        _sub(t, "Name", dt)
        _sub(t, "BitSize", size)
        offs = 0
        info = _sub(x, "Info")
        for s, e in sorted(o.entries.items()):
            si = _sub(t, "SubItem")
            _sub(si, "SubIdx", s)
            _sub(si, "Name", e.name)
            _sub(si, "Type", _type_name(e))
            _sub(si, "BitSize", e.bits)
            _sub(si, "BitOffs", offs)
            _sub(_sub(si, "Flags"), "Access", _access(e))
            offs += 16 if s == 0 else e.bits
            sub = _sub(info, "SubItem")
            _sub(sub, "Name", e.name)
            _sub(_sub(sub, "Info"), "DefaultData", _default(e))
        _sub(_sub(x, "Flags"), "Access", "ro")


def _pdo(dev: ET.Element, tag: str, index: int, sm: int, name: str, entries) -> None:
    p = _sub(dev, tag, Fixed=0, Mandatory=1, Sm=sm)
    _sub(p, "Index", _hex(index))
    _sub(p, "Name", name)
    for e in entries:
        _, bits, tname = COE_TYPES[e.type]
        x = _sub(p, "Entry")
        _sub(x, "Index", _hex(e.index))
        _sub(x, "SubIndex", e.subindex)
        _sub(x, "BitLen", bits)
        _sub(x, "Name", e.name)
        _sub(x, "DataType", tname)


def _device(devices: ET.Element, desc: SlaveDescription) -> None:
    dev = _sub(devices, "Device", Physics="YY")
    _sub(dev, "Type", desc.kind, ProductCode=_hex(desc.product_code, 8), RevisionNo=_hex(desc.revision, 8))
    _sub(dev, "Name", desc.name, LcId="1033")
    _sub(dev, "GroupType", desc.group)
    profile = _sub(dev, "Profile")
    _sub(profile, "ProfileNo", desc.device_type & 0xFFFF)
    _sub(profile, "AddInfo", desc.device_type >> 16)
    _dictionary(profile, odm.ObjectDictionary(desc))
    for f in ("Outputs", "Inputs", "MBoxState"):
        _sub(dev, "Fmmu", f)
    (mo, ms), (mi, mis) = desc.mailbox_out, desc.mailbox_in
    img = desc.image
    for text, start, size, ctrl in (
        ("MBoxOut", mo, ms, SM_MBX_OUT_CTRL),
        ("MBoxIn", mi, mis, SM_MBX_IN_CTRL),
        ("Outputs", desc.sm2_start, img.out_size, SM_OUTPUTS_CTRL),
        ("Inputs", desc.sm3_start, img.in_size, SM_INPUTS_CTRL),
    ):
        _sub(dev, "Sm", text, DefaultSize=size, StartAddress=_hex(start), ControlByte=_hex(ctrl, 2), Enable=1)
    _pdo(dev, "RxPdo", 0x1600, 2, "Outputs", img.outputs)
    _pdo(dev, "TxPdo", 0x1A00, 3, "Inputs", img.inputs)
    mbx = _sub(dev, "Mailbox", DataLinkLayer="true")
    _sub(mbx, "CoE", SdoInfo="true", PdoAssign="true", PdoConfig="true", CompleteAccess="false")
    eep = _sub(dev, "Eeprom")
    sii = build_sii(desc)
    _sub(eep, "ByteSize", len(sii))
    _sub(eep, "ConfigData", sii[:14].hex().upper())


def build_esi(descs: dict[str, SlaveDescription] | None = None) -> str:
    descs = descs if descs is not None else load_descriptions()
    first = next(iter(descs.values()))
    root = ET.Element("EtherCATInfo", {"Version": "1.6"})
    vendor = _sub(root, "Vendor")
    _sub(vendor, "Id", _hex(first.vendor_id, 8))
    _sub(vendor, "Name", first.vendor_name)
    d = _sub(root, "Descriptions")
    groups = _sub(d, "Groups")
    for g in sorted({x.group for x in descs.values()}):
        ge = _sub(groups, "Group")
        _sub(ge, "Type", g)
        _sub(ge, "Name", g, LcId="1033")
    devices = _sub(d, "Devices")
    for desc in descs.values():
        _device(devices, desc)
    ET.indent(root, space="  ")
    head = (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        "<!-- Generated by `python -m grc_hil.bus.esc.esi --write` from drivers/esc.yaml and the "
        "process images; do not edit. -->\n"
    )
    return head + ET.tostring(root, encoding="unicode") + "\n"


def main(argv: list[str]) -> int:
    text = build_esi()
    path = os.path.join(drivers_dir(), ESI_FILE)
    if "--write" in argv:
        with open(path, "w", encoding="utf-8") as f:
            f.write(text)
        return 0
    if "--check" in argv:
        try:
            with open(path, encoding="utf-8") as f:
                same = f.read() == text
        except OSError:
            same = False
        if not same:
            print(f"{path} is out of date: python -m grc_hil.bus.esc.esi --write", file=sys.stderr)
        return 0 if same else 1
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
