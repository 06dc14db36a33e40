"""The CiA 402 power state machine as a drive implements it (no ROS, no bus).

The host side of the same machine is canopen's :class:`canopen.profiles.p402.BaseNode402`;
this is the device side: the controlword (0x6040) commands of CiA 402 (IEC 61800-7-201,
figure "State machine") move the state, and :func:`statusword` gives the bits the host
reads back (the masks of ``canopen.profiles.p402.State402.SW_MASK``).

Statusword bits 8 and 14 are manufacturer-specific in CiA 402; this drive uses them for the
command it applied over the last cycle: bit 8 *held* (no new RPDO since the previous SYNC),
bit 14 *RPDO deadline* (no RPDO for the drive's watchdog time: torque 0).
"""
from __future__ import annotations

__all__ = ["State", "next_state", "statusword", "SW_HELD", "SW_DEADLINE", "CW_FAULT_RESET"]


class State:
    NOT_READY = "NOT READY TO SWITCH ON"
    SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
    READY = "READY TO SWITCH ON"
    SWITCHED_ON = "SWITCHED ON"
    ENABLED = "OPERATION ENABLED"
    QUICK_STOP = "QUICK STOP ACTIVE"
    FAULT_REACTION = "FAULT REACTION ACTIVE"
    FAULT = "FAULT"


#: statusword of each state (bits 0-6; 0x6F/0x4F masks as CiA 402 table 30)
_SW = {State.NOT_READY: 0x00, State.SWITCH_ON_DISABLED: 0x40, State.READY: 0x21,
       State.SWITCHED_ON: 0x23, State.ENABLED: 0x27, State.QUICK_STOP: 0x07,
       State.FAULT_REACTION: 0x0F, State.FAULT: 0x08}
SW_VOLTAGE = 0x0010
SW_REMOTE = 0x0200
SW_TARGET_FOLLOWED = 0x1000   # CST: the drive follows the target torque
SW_HELD = 0x0100              # manufacturer-specific: no new command this cycle
SW_DEADLINE = 0x4000          # manufacturer-specific: RPDO deadline expired, torque 0
CW_FAULT_RESET = 0x0080


def next_state(state: str, cw: int, prev_cw: int) -> str:
    """The state after controlword ``cw`` (``prev_cw``: the one before, for the fault
    reset's rising edge). Commands not allowed in ``state`` leave it unchanged."""
    if state == State.FAULT:
        if cw & CW_FAULT_RESET and not prev_cw & CW_FAULT_RESET:
            return State.SWITCH_ON_DISABLED           # transition 15
        return state
    if state in (State.NOT_READY, State.FAULT_REACTION):
        return state
    low = cw & 0x0F
    if not cw & 0x02:                                  # disable voltage: 7, 9, 10, 12
        return State.SWITCH_ON_DISABLED
    if cw & 0x06 == 0x02:                              # quick stop: 11 (7, 10 from lower)
        return State.QUICK_STOP if state in (State.ENABLED, State.QUICK_STOP) \
            else State.SWITCH_ON_DISABLED
    if state == State.QUICK_STOP:
        return State.ENABLED if low == 0x0F else state    # 16 (quick stop option 5-8)
    if low & 0x07 == 0x06:                             # shutdown: 2, 6, 8
        return State.READY if state != State.QUICK_STOP else state
    if low == 0x07:                                    # switch on: 3; disable operation: 5
        return State.SWITCHED_ON if state in (State.READY, State.SWITCHED_ON,
                                              State.ENABLED) else state
    if low == 0x0F:                                    # enable operation: 4 (3+4 at once)
        return State.ENABLED if state in (State.SWITCHED_ON, State.ENABLED, State.READY) \
            else state
    return state


def statusword(state: str, cst: bool = True, extra: int = 0) -> int:
    """The statusword of ``state`` (voltage and remote bits set; bit 12 in CST while
    enabled) with ``extra`` manufacturer bits."""
    sw = _SW[state] | SW_REMOTE | extra
    if state not in (State.NOT_READY, State.SWITCH_ON_DISABLED, State.FAULT):
        sw |= SW_VOLTAGE
    if cst and state == State.ENABLED:
        sw |= SW_TARGET_FOLLOWED
    return sw
