"""The CiA 402 drive state machine (device control, CiA 402 part 2, figure "state machine").

Pure logic: ``next_state(state, controlword, previous_controlword)``. Transition numbers in
the comments are those of the standard. Quick stop here means: force to zero and stay in
"quick stop active" until "enable operation" (16) or "disable voltage" (12).
"""

from __future__ import annotations

from drivers.protocol.profile import (FAULT, FAULT_REACTION_ACTIVE, NOT_READY, OPERATION_ENABLED,
                                    QUICK_STOP_ACTIVE, READY_TO_SWITCH_ON, SWITCH_ON_DISABLED,
                                    SWITCHED_ON)


def _shutdown(cw):          # xxxx x110
    return cw & 0x87 == 0x06


def _switch_on(cw):         # xxxx 0111
    return cw & 0x8F == 0x07


def _enable(cw):            # xxxx 1111
    return cw & 0x8F == 0x0F


def _disable_voltage(cw):   # xxxx xx0x
    return cw & 0x82 == 0x00


def _quick_stop(cw):        # xxxx x01x
    return cw & 0x86 == 0x02


def next_state(state: str, cw: int, prev_cw: int) -> str:
    """The state after the controlword ``cw`` (fault reset acts on the 0->1 edge of bit 7)."""
    if state in (FAULT, FAULT_REACTION_ACTIVE):
        if state == FAULT and cw & 0x80 and not prev_cw & 0x80:
            return SWITCH_ON_DISABLED                       # 15
        return state
    if cw & 0x80:                                           # fault reset bit outside fault: no command
        return state
    if state == NOT_READY:
        return state
    if state == SWITCH_ON_DISABLED:
        return READY_TO_SWITCH_ON if _shutdown(cw) else state                # 2
    if state == READY_TO_SWITCH_ON:
        if _switch_on(cw):
            return SWITCHED_ON                                               # 3
        if _enable(cw):
            return OPERATION_ENABLED                                         # 3 + 4
        if _disable_voltage(cw) or _quick_stop(cw):
            return SWITCH_ON_DISABLED                                        # 7
        return state
    if state == SWITCHED_ON:
        if _enable(cw):
            return OPERATION_ENABLED                                         # 4
        if _shutdown(cw):
            return READY_TO_SWITCH_ON                                        # 6
        if _disable_voltage(cw) or _quick_stop(cw):
            return SWITCH_ON_DISABLED                                        # 10
        return state
    if state == OPERATION_ENABLED:
        if _switch_on(cw):
            return SWITCHED_ON                                               # 5
        if _shutdown(cw):
            return READY_TO_SWITCH_ON                                        # 8
        if _disable_voltage(cw):
            return SWITCH_ON_DISABLED                                        # 9
        if _quick_stop(cw):
            return QUICK_STOP_ACTIVE                                         # 11
        return state
    if state == QUICK_STOP_ACTIVE:
        if _disable_voltage(cw):
            return SWITCH_ON_DISABLED                                        # 12
        if _enable(cw):
            return OPERATION_ENABLED                                         # 16
        return state
    return state
