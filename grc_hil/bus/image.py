"""Process images of EtherCAT slaves, described in ``drivers/*.yaml``.

An image lists the output objects (RxPDO, master -> slave) and the input objects (TxPDO,
slave -> master) in wire order, each with an object index, a type and, for entries that
carry a canonical signal, ``scale``/``offset`` (physical = raw * scale + offset) and an
optional ``min``/``max``. The outputs come first in the logical address window, the inputs
right after them; one LRW datagram covers both.

For integer inputs the most negative raw value (signed types) or the all-ones value
(unsigned types) is reserved as *not available*: a slave puts it for a missing or
non-finite sensor value, the master never takes it as a value.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from grc_hil.errors import ConfigError
from grc_hil.files import read_yaml

TYPES = {  # name: (struct code, bits, raw min, raw max)
    "u8": ("B", 8, 0, 0xFF),
    "i8": ("b", 8, -0x80, 0x7F),
    "u16": ("H", 16, 0, 0xFFFF),
    "i16": ("h", 16, -0x8000, 0x7FFF),
    "u32": ("I", 32, 0, 0xFFFFFFFF),
    "i32": ("i", 32, -0x80000000, 0x7FFFFFFF),
    "f32": ("f", 32, -math.inf, math.inf),
}


@dataclass(frozen=True)
class Entry:
    """One mapped object. ``signal`` is a canonical signal name, else ``name`` an object name."""

    index: int
    subindex: int
    name: str
    type: str
    signal: bool
    scale: float = 1.0
    offset: float = 0.0
    lo: float = -math.inf
    hi: float = math.inf
    safe: float = 0.0
    period: float = 0.0
    na_raw: int | None = None
    #: a multi-turn position: the slave wraps it within [lo, hi), the master unwraps it
    multiturn: bool = False

    @property
    def bits(self) -> int:
        return TYPES[self.type][1]

    def to_raw(self, value: float) -> int | float:
        """Physical value -> raw, clipped to the representable range (callers check ranges)."""
        code, _, rmin, rmax = TYPES[self.type]
        if code == "f":
            return float(value)
        r = round((value - self.offset) / self.scale)
        return int(min(max(r, rmin), rmax))

    def to_value(self, raw) -> float:
        return raw * self.scale + self.offset

    def in_range(self, v: float) -> bool:
        tol = abs(self.scale) / 2 if self.type != "f32" else 0.0
        return self.lo - tol <= v <= self.hi + tol


class ProcessImage:
    """Codec of one slave's process image (outputs then inputs, packed little-endian)."""

    def __init__(
        self,
        outputs: list[Entry],
        inputs: list[Entry],
        *,
        name: str = "image",
        logical_address: int = 0x10000,
        expected_wkc: int = 3,
        mode: int = 0,
        source: str = "image",
        device_kinds: tuple = (),
    ):
        self.name = name
        self.source = source
        self.outputs = outputs
        self.inputs = inputs
        self.logical_address = logical_address
        self.expected_wkc = expected_wkc
        self.mode = mode
        self.device_kinds = device_kinds
        #: struct codes of the output and input objects, in wire order (little-endian)
        self.out_codes = "".join(TYPES[e.type][0] for e in outputs)
        self.in_codes = "".join(TYPES[e.type][0] for e in inputs)
        self._out = struct.Struct("<" + self.out_codes)
        self._in = struct.Struct("<" + self.in_codes)
        self.out_size = self._out.size
        self.in_size = self._in.size
        self.size = self.out_size + self.in_size
        self.out_signals = [e for e in outputs if e.signal]
        self.in_signals = [e for e in inputs if e.signal]
        self._out_pos = {e.name: i for i, e in enumerate(outputs)}
        self._in_pos = {e.name: i for i, e in enumerate(inputs)}

    # raw tuples <-> bytes -----------------------------------------------------------
    def pack_outputs(self, raws) -> bytes:
        return self._out.pack(*raws)

    def unpack_outputs(self, data, offset: int = 0) -> tuple:
        return self._out.unpack_from(data, offset)

    def pack_inputs(self, raws) -> bytes:
        return self._in.pack(*raws)

    def pack_inputs_into(self, buf, offset: int, raws) -> None:
        self._in.pack_into(buf, offset, *raws)

    def unpack_inputs(self, data, offset: int = 0) -> tuple:
        return self._in.unpack_from(data, offset)

    def out_index(self, name: str) -> int | None:
        return self._out_pos.get(name)

    def in_index(self, name: str) -> int | None:
        return self._in_pos.get(name)

    @property
    def commands(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.out_signals)

    @property
    def sensors(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.in_signals)


def _entry(d, where: str, source: str, direction: str) -> Entry:
    if not isinstance(d, dict):
        raise ConfigError(source, where, "each entry must be a mapping {object, type, name|signal, ...}")
    unknown = set(d) - {
        "object",
        "subindex",
        "name",
        "signal",
        "type",
        "scale",
        "offset",
        "min",
        "max",
        "unit",
        "safe",
        "period",
        "value",
        "multiturn",
    }
    if unknown:
        raise ConfigError(source, where, f"unknown keys {sorted(unknown)}")
    if "object" not in d or not isinstance(d["object"], int) or not 0 <= d["object"] <= 0xFFFF:
        raise ConfigError(source, where + ".object", "needs a 16-bit object index, e.g. 0x6064")
    t = d.get("type")
    if t not in TYPES:
        raise ConfigError(source, where + ".type", f"unknown type {t!r}; expected one of {sorted(TYPES)}")
    if ("name" in d) == ("signal" in d):
        raise ConfigError(
            source, where, "give exactly one of name (an object) or signal (a canonical signal)"
        )
    sig = "signal" in d
    nm = d["signal"] if sig else d["name"]
    if not isinstance(nm, str) or not nm:
        raise ConfigError(source, where, "name/signal must be a non-empty string")
    try:
        scale = float(d.get("scale", 1.0))
        offset = float(d.get("offset", 0.0))
    except (TypeError, ValueError):
        raise ConfigError(source, where, "scale and offset must be numbers") from None
    if not math.isfinite(scale) or scale == 0 or not math.isfinite(offset):
        raise ConfigError(source, where + ".scale", "must be finite and non-zero")
    code, _bits, rmin, rmax = TYPES[t]
    na: int | None = None
    if code != "f":
        na = int(rmin if rmin < 0 else rmax)  # integer types only
        # representable range without the not-available code
        lo_raw, hi_raw = (rmin + 1, rmax) if rmin < 0 else (rmin, rmax - 1)
        a, b = lo_raw * scale + offset, hi_raw * scale + offset
        lo, hi = min(a, b), max(a, b)
    else:
        lo, hi = -math.inf, math.inf
    try:
        lo = float(d.get("min", lo))
        hi = float(d.get("max", hi))
        safe = float(d["safe"] if "safe" in d else d.get("value", 0.0))
        period = float(d.get("period", 0.0))
    except (TypeError, ValueError):
        raise ConfigError(source, where, "min, max, safe and period must be numbers") from None
    if not lo <= hi:
        raise ConfigError(source, where, f"min {lo} > max {hi}")
    multiturn = d.get("multiturn", False)
    if not isinstance(multiturn, bool):
        raise ConfigError(source, where + ".multiturn", f"must be true or false, got {multiturn!r}")
    if multiturn:
        if direction != "in" or not math.isfinite(hi - lo):
            raise ConfigError(source, where + ".multiturn", "only for bounded integer inputs")
        period = hi - lo
    return Entry(
        int(d["object"]),
        int(d.get("subindex", 0)),
        nm,
        t,
        sig,
        scale,
        offset,
        lo,
        hi,
        safe,
        period,
        na,
        multiturn,
    )


def image_from_dict(raw: dict, source: str = "image") -> ProcessImage:
    if not isinstance(raw, dict):
        raise ConfigError(source, "", "a process image must be a mapping")
    for sec in ("outputs", "inputs"):
        if not isinstance(raw.get(sec), list) or not raw[sec]:
            raise ConfigError(source, sec, "missing or empty list of objects")
    outs = [_entry(d, f"outputs[{i}]", source, "out") for i, d in enumerate(raw["outputs"])]
    ins = [_entry(d, f"inputs[{i}]", source, "in") for i, d in enumerate(raw["inputs"])]
    for sec, lst in (("outputs", outs), ("inputs", ins)):
        seen = set()
        for e in lst:
            if e.name in seen:
                raise ConfigError(source, sec, f"{e.name!r} mapped twice")
            seen.add(e.name)
    for req, lst, sec in (("controlword", outs, "outputs"), ("statusword", ins, "inputs")):
        if not any(e.name == req and not e.signal for e in lst):
            raise ConfigError(source, sec, f"a CiA 402 image needs the {req} object")
    la = raw.get("logical_address", 0x10000)
    wkc = raw.get("expected_wkc", 3)
    mode = raw.get("mode_of_operation", 0)
    for key, v, lim in (
        ("logical_address", la, 0xFFFFFFFF),
        ("expected_wkc", wkc, 0xFFFF),
        ("mode_of_operation", mode, 127),
    ):
        if isinstance(v, bool) or not isinstance(v, int) or not -128 <= v <= lim:
            raise ConfigError(source, key, f"must be an integer, got {v!r}")
    img = ProcessImage(
        outs,
        ins,
        name=str(raw.get("name", source)),
        logical_address=la,
        expected_wkc=wkc,
        mode=mode,
        source=source,
        device_kinds=tuple(raw.get("device_kinds", ())),
    )
    if img.size + 12 > 1498:
        raise ConfigError(source, "", f"image of {img.size} bytes does not fit one EtherCAT frame")
    return img


def load_image(path: str) -> ProcessImage:
    _, raw = read_yaml(path, "process image file", empty_ok=True)
    return image_from_dict(raw, path)
