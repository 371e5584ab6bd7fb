"""CiA 402 vocabulary shared by the driver and its emulator: states, words, error codes.

Pure: no canopen, no rclpy. The state names are canopen's (`canopen.profiles.p402.State402`),
so a state read through `BaseNode402.state` compares equal to `DriveState(...).value`.
"""

from __future__ import annotations

import enum

__all__ = [
    'CONTROLWORD',
    'ERROR_CODES',
    'MODE_CSP',
    'STATUS_FOLLOWING_ERROR',
    'STATUS_REMOTE',
    'STATUS_TARGET_FOLLOWED',
    'SUPPORTED_MODE_CSP',
    'DriveState',
    'describe_error',
    'state_of',
    'statusword_of',
]


class DriveState(enum.Enum):
    """The states of the CiA 402 power state machine."""

    NOT_READY_TO_SWITCH_ON = 'NOT READY TO SWITCH ON'
    SWITCH_ON_DISABLED = 'SWITCH ON DISABLED'
    READY_TO_SWITCH_ON = 'READY TO SWITCH ON'
    SWITCHED_ON = 'SWITCHED ON'
    OPERATION_ENABLED = 'OPERATION ENABLED'
    QUICK_STOP_ACTIVE = 'QUICK STOP ACTIVE'
    FAULT_REACTION_ACTIVE = 'FAULT REACTION ACTIVE'
    FAULT = 'FAULT'
    UNKNOWN = 'UNKNOWN'

    @property
    def faulted(self) -> bool:
        """Return whether the state is FAULT or FAULT REACTION ACTIVE."""
        return self in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE)


# (mask, value) of the statusword bits 0-3, 5, 6 per state (CiA 402-2, table 30).
_STATUS_PATTERNS: tuple[tuple[DriveState, int, int], ...] = (
    (DriveState.NOT_READY_TO_SWITCH_ON, 0x4F, 0x00),
    (DriveState.SWITCH_ON_DISABLED, 0x4F, 0x40),
    (DriveState.READY_TO_SWITCH_ON, 0x6F, 0x21),
    (DriveState.SWITCHED_ON, 0x6F, 0x23),
    (DriveState.OPERATION_ENABLED, 0x6F, 0x27),
    (DriveState.QUICK_STOP_ACTIVE, 0x6F, 0x07),
    (DriveState.FAULT_REACTION_ACTIVE, 0x4F, 0x0F),
    (DriveState.FAULT, 0x4F, 0x08),
)
_STATUS_BITS: dict[DriveState, int] = {
    DriveState.NOT_READY_TO_SWITCH_ON: 0x0000,
    DriveState.SWITCH_ON_DISABLED: 0x0040,
    DriveState.READY_TO_SWITCH_ON: 0x0021,
    DriveState.SWITCHED_ON: 0x0023 | 0x0010,  # voltage enabled
    DriveState.OPERATION_ENABLED: 0x0027 | 0x0010,
    DriveState.QUICK_STOP_ACTIVE: 0x0007 | 0x0010,
    DriveState.FAULT_REACTION_ACTIVE: 0x000F,
    DriveState.FAULT: 0x0008,
}

STATUS_REMOTE = 0x0200
"""Statusword bit 9: the drive takes commands from the bus."""
STATUS_TARGET_FOLLOWED = 0x1000
"""Statusword bit 12 in CSP: the drive follows the target position."""
STATUS_FOLLOWING_ERROR = 0x2000
"""Statusword bit 13 in CSP: following error."""

CONTROLWORD = {
    'shutdown': 0x0006,
    'switch_on': 0x0007,
    'enable_operation': 0x000F,
    'disable_voltage': 0x0000,
    'quick_stop': 0x0002,
    'fault_reset': 0x0080,
}
"""Controlword commands (CiA 402-2, table 28); fault reset acts on the rising edge of bit 7."""

MODE_CSP = 8
"""Modes of operation (0x6060) value of Cyclic Synchronous Position."""
SUPPORTED_MODE_CSP = 0x0080
"""Bit of Cyclic Synchronous Position in the supported drive modes (0x6502)."""

ERROR_CODES: dict[int, str] = {
    0x0000: 'no error',
    0x2310: 'continuous over-current',
    0x8611: 'following error',
    0x8700: 'sync controller: SYNC lost',
    0x8130: 'life guard or heartbeat error',
    0xFF01: 'emulator: injected fault',
}
"""Error codes (0x603F, EMCY) the driver names; CiA 402-2 table 20 and CiA 301."""


def state_of(statusword: int) -> DriveState:
    """Return the power state a statusword reports."""
    for state, mask, value in _STATUS_PATTERNS:
        if statusword & mask == value:
            return state
    return DriveState.UNKNOWN


def statusword_of(state: DriveState) -> int:
    """Return the statusword bits 0-6 of a state (the emulator adds bits 9, 12, 13)."""
    return _STATUS_BITS.get(state, 0)


def describe_error(code: int) -> str:
    """Return 0xCODE and its meaning, as far as the driver knows it."""
    meaning = ERROR_CODES.get(code)
    if meaning is None:
        group = {0x2: 'current', 0x3: 'voltage', 0x4: 'temperature', 0x5: 'device hardware',
                 0x6: 'device software', 0x7: 'additional modules', 0x8: 'monitoring',
                 0x9: 'external', 0xF: 'additional functions'}.get(code >> 12, 'unknown')
        meaning = f'{group} error (see the drive manual)'
    return f'0x{code:04X} ({meaning})'
