"""CiA 402 (IEC 61800-7-201) power drive state machine: the drive side and the master side.

Controlword bits: 0 switch on, 1 enable voltage, 2 quick stop (active low), 3 enable
operation, 7 fault reset (rising edge). Statusword bits: 0 ready to switch on, 1 switched on,
2 operation enabled, 3 fault, 4 voltage enabled, 5 quick stop (active low), 6 switch on
disabled, 7 warning, 9 remote, 10 target reached, 11 internal limit active.
"""

from __future__ import annotations

NOT_READY = "not_ready_to_switch_on"
SWITCH_ON_DISABLED = "switch_on_disabled"
READY = "ready_to_switch_on"
SWITCHED_ON = "switched_on"
OPERATION_ENABLED = "operation_enabled"
QUICK_STOP = "quick_stop_active"
FAULT_REACTION = "fault_reaction_active"
FAULT = "fault"

# controlword commands (the bits that matter per CiA 402 table of device control commands)
CW_SHUTDOWN = 0x06
CW_SWITCH_ON = 0x07
CW_ENABLE_OPERATION = 0x0F
CW_DISABLE_VOLTAGE = 0x00
CW_QUICK_STOP = 0x02
CW_FAULT_RESET = 0x80

SW_READY, SW_SWITCHED_ON, SW_OP_ENABLED, SW_FAULT = 0x01, 0x02, 0x04, 0x08
SW_VOLTAGE, SW_QUICK_STOP, SW_SOD, SW_WARNING = 0x10, 0x20, 0x40, 0x80
SW_REMOTE, SW_TARGET_REACHED, SW_LIMIT = 0x200, 0x400, 0x800

#: statusword value of each state (bits 0-3, 5, 6); bit 4, 7, 9-11 are added separately
_STATE_BITS = {
    NOT_READY: 0x00,
    SWITCH_ON_DISABLED: SW_SOD,
    READY: SW_QUICK_STOP | SW_READY,
    SWITCHED_ON: SW_QUICK_STOP | SW_READY | SW_SWITCHED_ON,
    OPERATION_ENABLED: SW_QUICK_STOP | SW_READY | SW_SWITCHED_ON | SW_OP_ENABLED,
    QUICK_STOP: SW_READY | SW_SWITCHED_ON | SW_OP_ENABLED,
    FAULT_REACTION: SW_READY | SW_SWITCHED_ON | SW_OP_ENABLED | SW_FAULT,
    FAULT: SW_FAULT,
}

ERR_NONE = 0x0000
ERR_FIELDBUS = 0x8130  # EMCY: life guard / heartbeat (fieldbus) error
ERR_GENERIC = 0x1000


#: (mask, value, state): the CiA 402 table of statusword state coding
_STATUSWORD_STATES = (
    (0x4F, 0x00, NOT_READY),
    (0x4F, 0x40, SWITCH_ON_DISABLED),
    (0x6F, 0x21, READY),
    (0x6F, 0x23, SWITCHED_ON),
    (0x6F, 0x27, OPERATION_ENABLED),
    (0x6F, 0x07, QUICK_STOP),
    (0x4F, 0x0F, FAULT_REACTION),
    (0x4F, 0x08, FAULT),
)


def decode_statusword(sw: int) -> str:
    """Drive state from a statusword (CiA 402 table of statusword state coding)."""
    for mask, value, state in _STATUSWORD_STATES:
        if sw & mask == value:
            return state
    return "unknown"


def _command(cw: int) -> str:
    """Device control command of a controlword (fault reset handled separately)."""
    if cw & 0x02 == 0:
        return "disable_voltage"
    if cw & 0x06 == 0x02:
        return "quick_stop"
    if cw & 0x07 == 0x06:
        return "shutdown"
    if cw & 0x0F == 0x07:
        return "switch_on"  # also "disable operation" from Operation enabled
    if cw & 0x0F == 0x0F:
        return "enable_operation"
    return "none"


class DriveStateMachine:
    """The drive side. ``process(cw)`` once per valid frame; ``fault(code)`` from anywhere."""

    def __init__(self):
        self.state = NOT_READY
        self.error_code = ERR_NONE
        self.warning = False
        self.transitions = 0
        self._last_cw = 0
        self._fault_pending = False

    @property
    def enabled(self) -> bool:
        return self.state == OPERATION_ENABLED

    def _go(self, state: str) -> None:
        if state != self.state:
            self.state = state
            self.transitions += 1

    def fault(self, code: int = ERR_GENERIC) -> None:
        """Transition 13: any state -> Fault reaction active (-> Fault on the next step)."""
        if self.state not in (FAULT, FAULT_REACTION):
            self.error_code = code
            self._go(FAULT_REACTION)

    def step(self) -> None:
        """Internal progress without a controlword: 0/1 after power-on, 14 after a fault."""
        if self.state == NOT_READY:
            self._go(SWITCH_ON_DISABLED)  # transition 1: self-test done
        elif self.state == FAULT_REACTION:
            self._go(FAULT)  # transition 14: reaction complete

    def process(self, cw: int) -> None:
        rising_reset = bool(cw & CW_FAULT_RESET) and not (self._last_cw & CW_FAULT_RESET)
        self._last_cw = cw
        before = self.state
        self.step()
        s = self.state
        if s == FAULT:
            # an edge seen while the fault reaction was still running does not count
            if rising_reset and before == FAULT:
                self.error_code = ERR_NONE
                self._go(SWITCH_ON_DISABLED)  # transition 15
            return
        if s == FAULT_REACTION or s == NOT_READY:
            return
        c = _command(cw)
        if s == SWITCH_ON_DISABLED:
            if c == "shutdown":
                self._go(READY)  # 2
        elif s == READY:
            if c == "switch_on":
                self._go(SWITCHED_ON)  # 3
            elif c == "enable_operation":
                self._go(SWITCHED_ON)  # 3, then 4 on the next frame
            elif c in ("disable_voltage", "quick_stop"):
                self._go(SWITCH_ON_DISABLED)  # 7
        elif s == SWITCHED_ON:
            if c == "enable_operation":
                self._go(OPERATION_ENABLED)  # 4
            elif c == "shutdown":
                self._go(READY)  # 6
            elif c in ("disable_voltage", "quick_stop"):
                self._go(SWITCH_ON_DISABLED)  # 10
        elif s == OPERATION_ENABLED:
            if c == "switch_on":
                self._go(SWITCHED_ON)  # 5: disable operation
            elif c == "shutdown":
                self._go(READY)  # 8
            elif c == "disable_voltage":
                self._go(SWITCH_ON_DISABLED)  # 9
            elif c == "quick_stop":
                self._go(QUICK_STOP)  # 11
        elif s == QUICK_STOP:
            if c == "disable_voltage":
                self._go(SWITCH_ON_DISABLED)  # 12
            elif c == "enable_operation":
                self._go(OPERATION_ENABLED)  # 16 (quick stop option codes 5..8)

    def statusword(self) -> int:
        sw = _STATE_BITS[self.state] | SW_REMOTE
        if self.state in (READY, SWITCHED_ON, OPERATION_ENABLED, QUICK_STOP, FAULT_REACTION):
            sw |= SW_VOLTAGE
        if self.warning:
            sw |= SW_WARNING
        if self.state == OPERATION_ENABLED:
            sw |= SW_TARGET_REACHED
        return sw


class MasterSequencer:
    """The master side: picks the next controlword from the last statusword.

    With ``auto_enable`` it walks Switch on disabled -> Ready -> Switched on -> Operation
    enabled. A fault is only reset on request (:meth:`request_fault_reset`): resetting a
    drive fault is the operator's or the loop's decision, not the driver's.
    """

    def __init__(self, auto_enable: bool = True):
        self.auto_enable = auto_enable
        self.want_enabled = auto_enable
        self._reset_phase = 0
        self.state = "unknown"
        self.statusword: int | None = None

    def request_fault_reset(self) -> None:
        self._reset_phase = 1

    @property
    def resetting(self) -> bool:
        """A requested fault reset is still being sequenced."""
        return self._reset_phase != 0

    def enable(self) -> None:
        self.want_enabled = True

    def disable(self) -> None:
        self.want_enabled = False

    def update(self, statusword: int) -> str:
        self.statusword = statusword
        self.state = decode_statusword(statusword)
        return self.state

    def controlword(self) -> int:
        s = self.state
        if s in (FAULT, FAULT_REACTION):
            if self._reset_phase == 1:
                self._reset_phase = 2
                return CW_DISABLE_VOLTAGE  # bit 7 low first: the reset needs an edge
            if self._reset_phase == 2:
                self._reset_phase = 0
                return CW_FAULT_RESET
            return CW_DISABLE_VOLTAGE
        if s != "unknown":
            self._reset_phase = 0  # no fault (any more): nothing to reset
        if not self.want_enabled:
            return CW_SHUTDOWN if s in (READY, SWITCHED_ON, OPERATION_ENABLED) else CW_DISABLE_VOLTAGE
        if s in (SWITCH_ON_DISABLED, NOT_READY, "unknown"):
            return CW_SHUTDOWN
        if s == READY:
            return CW_SWITCH_ON
        if s in (SWITCHED_ON, OPERATION_ENABLED):
            return CW_ENABLE_OPERATION
        if s == QUICK_STOP:
            return CW_QUICK_STOP  # stay until someone disables voltage
        return CW_SHUTDOWN
