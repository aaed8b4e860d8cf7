"""J1939 Basic Joystick Message 1 (BJM1, PGN 0xFDD6) over CAN, through python-can.

The bit layout lives in `drivers/j1939_joystick.dbc` (decoded with cantools); this
module only applies the SAE J1939-71 semantics: each axis is a magnitude (0..100 % of
travel from neutral) plus 2-bit neutral / negative / positive status fields that give
the direction. Status 10 or position 0x3FE mean error, 11 or 0x3FF not available; the
axis then reports that status and the shaping layer's deadman ramps the reference to
zero. Axis 0 is X, axis 1 is Y; button index i is J1939 button i+1.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import cast

from grc_hil.data import data_dir
from grc_hil.errors import ConfigError, InputError
from grc_hil.files import read_text
from grc_hil.inputs.base import ERROR, NOT_AVAILABLE, OK, InputHealth, JoystickSource, JoystickState

PGN_BJM1 = 0xFDD6
DEFAULT_DBC = Path(data_dir("drivers")) / "j1939_joystick.dbc"
POS_FULL = 1000  # raw counts at 100 % travel
POS_ERROR = 0x3FE
POS_NA = 0x3FF
ST_OFF, ST_ON, ST_ERROR, ST_NA = 0, 1, 2, 3
N_BUTTONS = 12
_AXES = (  # (prefix, negative-status signal, positive-status signal)
    ("X", "X_Lever_Left_Neg_Pos_Status", "X_Lever_Right_Pos_Pos_Status"),
    ("Y", "Y_Lever_Back_Neg_Pos_Status", "Y_Lever_Forward_Pos_Pos_Status"),
)


def pgn_of(arbitration_id: int) -> int:
    """PGN of a 29-bit J1939 identifier (PDU1 formats carry a destination, not a PGN part)."""
    pf = (arbitration_id >> 16) & 0xFF
    pgn = (arbitration_id >> 8) & 0x3FFFF
    return pgn & 0x3FF00 if pf < 240 else pgn


def can_id(pgn: int = PGN_BJM1, source_address: int = 0x13, priority: int = 3) -> int:
    return ((priority & 7) << 26) | (pgn << 8) | (source_address & 0xFF)


@dataclass(slots=True, frozen=True)
class Bjm1:
    """Decoded BJM1: signed axes (-1..1; 0.0 where not OK), their status, 12 buttons."""

    axes: tuple[float, float]
    axis_status: tuple[str, str]
    buttons: tuple[bool | None, ...]
    out_of_range: int = 0  # reserved position codes seen in this frame


class Bjm1Codec:
    """BJM1 payload <-> values, with the layout from the DBC."""

    def __init__(self, dbc: str | Path | None = None):
        import cantools

        path = Path(dbc) if dbc else DEFAULT_DBC
        text = read_text(path, "DBC file")
        try:
            db = cantools.database.load_string(text, database_format="dbc")
            if not isinstance(db, cantools.database.can.Database):
                raise ConfigError(str(path), "", "not a CAN database")
            self.message = db.get_message_by_name("BJM1")
        except KeyError:
            raise ConfigError(str(path), "BJM1", "the DBC has no message BJM1") from None
        except Exception as exc:  # cantools raises several parse error types
            raise ConfigError(str(path), "", f"cannot parse DBC: {exc}") from None
        self.path = path

    def decode(self, data: bytes) -> Bjm1:
        """Eight payload bytes → Bjm1. Raises ValueError on a short payload."""
        if len(data) < 8:
            raise ValueError(f"BJM1 needs 8 bytes, got {len(data)}")
        raw = cast(
            "dict[str, int]", self.message.decode(bytes(data[:8]), decode_choices=False, scaling=False)
        )
        axes, status, oor = [], [], 0
        for prefix, neg_name, pos_name in _AXES:
            v, st, bad = _axis(
                raw[f"{prefix}_Axis_Neutral_Pos_Status"],
                raw[neg_name],
                raw[pos_name],
                raw[f"{prefix}_Axis_Position"],
            )
            axes.append(v)
            status.append(st)
            oor += bad
        buttons = tuple(_button(raw[f"Button_{i}_Pressed_Status"]) for i in range(1, N_BUTTONS + 1))
        return Bjm1((axes[0], axes[1]), (status[0], status[1]), buttons, oor)

    def encode(
        self, x: float = 0.0, y: float = 0.0, buttons: tuple | list = (), *, raw: dict | None = None
    ) -> bytes:
        """Values → payload (for simulators and tests). Axes -1..1 (direction bits set from
        the sign); buttons True/False/None (None = not available); `raw` overrides any
        signal with a raw value (e.g. {"X_Axis_Position": 0x3FE})."""
        sig: dict[str, int] = {}
        for (prefix, neg_name, pos_name), v in zip(_AXES, (x, y)):
            counts = min(POS_FULL, round(abs(v) * POS_FULL))
            sig[f"{prefix}_Axis_Position"] = counts
            sig[f"{prefix}_Axis_Neutral_Pos_Status"] = ST_ON if counts == 0 else ST_OFF
            sig[neg_name] = ST_ON if counts and v < 0 else ST_OFF
            sig[pos_name] = ST_ON if counts and v > 0 else ST_OFF
        sig["X_Axis_Detent_Pos_Status"] = ST_NA
        sig["Y_Axis_Detent_Pos_Status"] = ST_NA
        for i in range(1, N_BUTTONS + 1):
            b = buttons[i - 1] if i - 1 < len(buttons) else None
            sig[f"Button_{i}_Pressed_Status"] = ST_NA if b is None else (ST_ON if b else ST_OFF)
        sig.update(raw or {})
        data = bytearray(self.message.encode(sig, scaling=False, strict=False))
        data[4] |= 0x0F  # reserved bits are sent as 1 (J1939-71)
        return bytes(data)


def _axis(neutral: int, neg: int, pos: int, position: int) -> tuple[float, str, int]:
    """J1939-71 axis semantics → (value in -1..1, status, reserved-code count)."""
    fields = (neutral, neg, pos)
    if ST_ERROR in fields or position == POS_ERROR:
        return 0.0, ERROR, 0
    if ST_NA in fields or position == POS_NA:
        return 0.0, NOT_AVAILABLE, 0
    if position > POS_FULL:  # 1001..1021: reserved, not a position
        return 0.0, ERROR, 1
    p = position / POS_FULL
    if neg == ST_ON and pos == ST_ON:
        return 0.0, ERROR, 0  # both sides at once: the device is inconsistent
    if neutral == ST_ON and (neg == ST_ON or pos == ST_ON):
        return 0.0, ERROR, 0
    if neg == ST_ON:
        return -p, OK, 0
    if pos == ST_ON:
        return p, OK, 0
    if neutral == ST_ON or position == 0:
        return 0.0, OK, 0  # neutral wins: a small reported travel stays zero
    return 0.0, ERROR, 0  # deflected but no side given: direction unknown


def _button(code: int) -> bool | None:
    return {ST_OFF: False, ST_ON: True}.get(code)


def parse_bus_spec(spec, source: str = "config", keypath: str = "bus") -> dict:
    """ "virtual:channel=joy,bitrate=250000" or {"interface": ..., ...} → can.Bus kwargs."""
    if isinstance(spec, dict):
        kw = dict(spec)
    elif isinstance(spec, str) and spec:
        iface, _, rest = spec.partition(":")
        kw = {"interface": iface}
        for item in filter(None, rest.split(",")):
            k, eq, v = item.partition("=")
            if not eq or not k:
                raise ConfigError(source, keypath, f"expected key=value in {spec!r}, got {item!r}")
            kw[k.strip()] = _auto(v.strip())
    else:
        raise ConfigError(source, keypath, "expected 'interface:channel=...' or a mapping")
    if not kw.get("interface"):
        raise ConfigError(source, keypath, "no CAN interface given (e.g. 'socketcan:channel=can0')")
    if kw["interface"] == "udp_multicast":
        raise ConfigError(source, keypath, "udp_multicast is not supported; use socketcan or virtual")
    return kw


def _auto(v: str):
    try:
        return int(v, 0)
    except ValueError:
        return v


class J1939JoystickSource(JoystickSource):
    """BJM1 frames from a python-can bus (any interface), optionally from one source address.

    Every valid BJM1 frame refreshes the stamp (J1939 joysticks send BJM1 cyclically, so
    silence means the joystick or the bus is gone and the deadman trips).
    """

    name = "j1939"

    def __init__(self, bus=None, *, source_address: int | None = None, dbc=None, max_frames: int = 256):
        import can

        self.codec = Bjm1Codec(dbc)
        self.health = InputHealth()
        self.health.extra.update(other_frames=0, other_sources=0)
        self.source_address = source_address
        self.max_frames = max_frames
        self._own = not isinstance(bus, can.BusABC)
        mask = 0x03FFFF00 if source_address is None else 0x03FFFFFF
        filt = [{"can_id": can_id(PGN_BJM1, source_address or 0, 0), "can_mask": mask, "extended": True}]
        if self._own:
            kw = parse_bus_spec(bus)
            # Only kernel filters (SocketCAN) are safe here: python-can's software filter
            # makes recv(timeout=0) return None after one rejected frame, which would
            # leave frames queued. _handle() checks PGN and address in any case.
            if kw["interface"] == "socketcan":
                kw["can_filters"] = filt
            try:
                self.bus = can.Bus(**kw)
            except ConfigError:
                raise
            except Exception as exc:  # python-can raises OSError, CanError, ValueError...
                raise InputError(f"cannot open CAN bus {bus!r}: {exc}") from None
        else:
            self.bus = bus  # shared with others: its filters are left alone
        self._state: JoystickState | None = None

    def poll(self, now: float) -> JoystickState | None:
        for _ in range(self.max_frames):
            try:
                msg = self.bus.recv(timeout=0)
            except Exception:  # a bus error must not stop the loop: count it, keep going
                self.health.errors += 1
                break
            if msg is None:
                break
            self._handle(msg, now)
        return self._state

    def _handle(self, msg, now: float) -> None:
        h = self.health
        if msg.is_error_frame:
            h.errors += 1
            return
        # filters are a hint on some interfaces (virtual ignores them): check again
        if not msg.is_extended_id or pgn_of(msg.arbitration_id) != PGN_BJM1:
            h.extra["other_frames"] += 1
            return
        if self.source_address is not None and (msg.arbitration_id & 0xFF) != self.source_address:
            h.extra["other_sources"] += 1
            return
        try:
            d = self.codec.decode(bytes(msg.data))
        except Exception:
            h.garbage += 1
            return
        h.events += 1
        h.out_of_range += d.out_of_range
        self._state = JoystickState(d.axes, d.buttons, now, d.axis_status)

    def close(self) -> None:
        if self._own:
            self.bus.shutdown()


__all__ = ["OK", "PGN_BJM1", "Bjm1", "Bjm1Codec", "J1939JoystickSource", "can_id", "parse_bus_spec", "pgn_of"]
