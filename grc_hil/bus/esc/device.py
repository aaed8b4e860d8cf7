"""The device description of an emulated EtherCAT slave: ``drivers/esc.yaml`` + its image.

One :class:`SlaveDescription` feeds the SII EEPROM image (:mod:`.sii`), the CoE object
dictionary (:mod:`.od`) and the ESI file (:mod:`.esi`), so all three name the same vendor,
product, PDOs and objects.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

from grc_hil.bus.image import ProcessImage, load_image
from grc_hil.bus.spec import drivers_dir
from grc_hil.errors import ConfigError
from grc_hil.files import read_yaml

#: image type -> (CoE data type code, ETG.1000.6 table 64, bits, ESI type name)
COE_TYPES = {
    "i8": (0x0002, 8, "SINT"),
    "i16": (0x0003, 16, "INT"),
    "i32": (0x0004, 32, "DINT"),
    "u8": (0x0005, 8, "USINT"),
    "u16": (0x0006, 16, "UINT"),
    "u32": (0x0007, 32, "UDINT"),
    "f32": (0x0008, 32, "REAL"),
}
DT_VISIBLE_STRING = 0x0009

DESCRIPTION_FILE = "esc.yaml"


@dataclass(frozen=True)
class ObjectSpec:
    """One VAR object of the device profile area (CiA 402 or manufacturer-specific)."""

    index: int
    name: str
    type: str  # image type: u8 .. f32
    access: str  # ro | rw
    pdo: str | None  # rx (outputs) | tx (inputs) | None
    default: int | float = 0
    unit: str | None = None


@dataclass
class SlaveDescription:
    kind: str
    vendor_id: int
    vendor_name: str
    product_code: int
    revision: int
    name: str
    group: str
    device_type: int
    image: ProcessImage
    esc: dict
    mailbox_out: tuple[int, int]  # (start, size)
    mailbox_in: tuple[int, int]
    sm2_start: int
    sm3_start: int
    wd_divider: int
    wd_process_data: int
    objects: list[ObjectSpec] = field(default_factory=list)

    @property
    def rx_entries(self):
        return self.image.outputs

    @property
    def tx_entries(self):
        return self.image.inputs


def _int(d: dict, key: str, source: str, where: str, lo=0, hi=0xFFFFFFFF) -> int:
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ConfigError(
            source, f"{where}.{key}" if where else key, f"needs an integer in [{lo:#x}, {hi:#x}], got {v!r}"
        )
    return v


def load_descriptions(path: str | None = None) -> dict[str, SlaveDescription]:
    """Every device of ``drivers/esc.yaml``, keyed by device kind."""
    path = path or os.path.join(drivers_dir(), DESCRIPTION_FILE)
    _, raw = read_yaml(path, "EtherCAT slave description", empty_ok=True)
    if not isinstance(raw, dict):
        raise ConfigError(path, "", "must be a mapping")
    for sec in ("vendor", "esc", "mailbox", "process_data", "watchdog", "devices"):
        if not isinstance(raw.get(sec), dict):
            raise ConfigError(path, sec, "missing section")
    _, kinds = read_yaml(os.path.join(drivers_dir(), "devices.yaml"), "device description")
    mb = raw["mailbox"]
    mbo = (
        _int(mb.get("out", {}), "start", path, "mailbox.out", 0x1000, 0xFFFF),
        _int(mb.get("out", {}), "size", path, "mailbox.out", 0x20, 0x400),
    )
    mbi = (
        _int(mb.get("in", {}), "start", path, "mailbox.in", 0x1000, 0xFFFF),
        _int(mb.get("in", {}), "size", path, "mailbox.in", 0x20, 0x400),
    )
    pd = raw["process_data"]
    common = []
    for i, o in enumerate(raw.get("objects") or []):
        where = f"objects[{i}]"
        if not isinstance(o, dict) or o.get("type") not in COE_TYPES:
            raise ConfigError(path, where, f"needs type one of {sorted(COE_TYPES)}")
        if o.get("access") not in ("ro", "rw") or o.get("pdo") not in ("rx", "tx", None):
            raise ConfigError(path, where, "access is ro|rw, pdo is rx|tx")
        common.append(
            ObjectSpec(
                _int(o, "object", path, where, 0x2000, 0x6FFF),
                str(o["name"]),
                o["type"],
                o["access"],
                o.get("pdo"),
            )
        )
    out = {}
    for kind, d in raw["devices"].items():
        where = f"devices.{kind}"
        if kind not in kinds or "image" not in kinds[kind]:
            raise ConfigError(path, where, "not a device kind with a process image in devices.yaml")
        image = load_image(os.path.join(drivers_dir(), kinds[kind]["image"]))
        named = {o.index: o.name for o in common}
        objs: dict[int, ObjectSpec] = {}
        for e, pdo, acc in [(e, "rx", "rw") for e in image.outputs] + [(e, "tx", "ro") for e in image.inputs]:
            default = e.to_raw(e.safe) if e.signal else 0
            objs[e.index] = ObjectSpec(
                e.index, named.get(e.index, e.name), e.type, acc, pdo, default, e.name if e.signal else None
            )
        for o in common:
            objs.setdefault(o.index, o)
        out[kind] = SlaveDescription(
            kind=kind,
            vendor_id=_int(raw["vendor"], "id", path, "vendor"),
            vendor_name=str(raw["vendor"].get("name", "")),
            product_code=_int(d, "product_code", path, where),
            revision=_int(d, "revision", path, where),
            name=str(d.get("name", kind)),
            group=str(d.get("group", "Drives")),
            device_type=_int(d, "device_type", path, where),
            image=image,
            esc=dict(raw["esc"]),
            mailbox_out=mbo,
            mailbox_in=mbi,
            sm2_start=_int(pd, "outputs", path, "process_data", 0x1000, 0xFFFF),
            sm3_start=_int(pd, "inputs", path, "process_data", 0x1000, 0xFFFF),
            wd_divider=_int(raw["watchdog"], "divider", path, "watchdog", 0, 0xFFFF),
            wd_process_data=_int(raw["watchdog"], "process_data", path, "watchdog", 0, 0xFFFF),
            objects=[objs[k] for k in sorted(objs)],
        )
    return out


def description_for(kind_or_alias: str, path: str | None = None) -> SlaveDescription:
    """The description of a device kind or one of its aliases (``pmsm_linear`` ...)."""
    descs = load_descriptions(path)
    if kind_or_alias in descs:
        return descs[kind_or_alias]
    _, kinds = read_yaml(os.path.join(drivers_dir(), "devices.yaml"), "device description")
    for kind, d in kinds.items():
        if kind_or_alias in (d.get("aliases") or []) and kind in descs:
            return descs[kind]
    raise ConfigError(
        path or DESCRIPTION_FILE,
        "devices",
        f"no EtherCAT slave description for device kind {kind_or_alias!r}",
    )
