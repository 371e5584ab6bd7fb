"""CANopen vocabulary shared by the driver and its emulator: objects, states, words, codes.

Pure: no canopen, no rclpy. Every object dictionary index the driver or the emulator touches
is named here once (`ObjectIndex`), with the CiA 402 power state machine as a table
(`TRANSITIONS`), the statusword patterns, the controlword commands and the error codes. The
state names are canopen's (`canopen.profiles.p402.State402`), so a state read through
`BaseNode402.state` compares equal to `DriveState(...).value`.
"""

from __future__ import annotations

from collections.abc import Mapping
import enum

__all__ = [
    'COMMUNICATION_PROFILE',
    'CONTROLWORD',
    'ERROR_CODES',
    'ERROR_FOLLOWING',
    'ERROR_OVER_CURRENT',
    'ERROR_REGISTER_GENERIC',
    'ERROR_SYNC_LOST',
    'FAULT_RESET_BIT',
    'MODE_CSP',
    'NMT_COB_ID',
    'QUICK_STOP_OPTION_DISABLE_AFTER_RAMP',
    'RESUMABLE_IN_QUICK_STOP',
    'SDO_ABORT_VALUE_RANGE',
    'STATUS_FOLLOWING_ERROR',
    'STATUS_REMOTE',
    'STATUS_TARGET_FOLLOWED',
    'SUPPORTED_MODE_CSP',
    'SYNC_COB_ID',
    'TRANSITIONS',
    'DeviceCommand',
    'DriveState',
    'NmtCommand',
    'ObjectIndex',
    'command_of',
    'describe_error',
    'quick_stop_disables',
    'quick_stop_holds',
    'reports_error',
    'state_of',
    'statusword_of',
]


class ObjectIndex(enum.IntEnum):
    """The object dictionary indices the driver and its emulator use (CiA 301, 402, 406)."""

    # CiA 301, communication profile
    ERROR_REGISTER = 0x1001
    COMMUNICATION_CYCLE_PERIOD = 0x1006
    """SYNC period [us]."""
    # CiA 402-2, drive profile
    ERROR_CODE = 0x603F
    CONTROLWORD = 0x6040
    STATUSWORD = 0x6041
    QUICK_STOP_OPTION = 0x605A
    MODES_OF_OPERATION = 0x6060
    MODES_OF_OPERATION_DISPLAY = 0x6061
    POSITION_DEMAND = 0x6062
    POSITION_ACTUAL = 0x6064
    FOLLOWING_ERROR_WINDOW = 0x6065
    """[counts]."""
    FOLLOWING_ERROR_TIMEOUT = 0x6066
    """[ms]."""
    VELOCITY_ACTUAL = 0x606C
    TARGET_POSITION = 0x607A
    SOFTWARE_POSITION_LIMIT = 0x607D
    """Sub 1: minimum, sub 2: maximum [counts]."""
    QUICK_STOP_DECELERATION = 0x6085
    """[counts/s^2]."""
    INTERPOLATION_TIME_PERIOD = 0x60C2
    """Sub 1: value, sub 2: power of ten of the second."""
    FOLLOWING_ERROR_ACTUAL = 0x60F4
    SUPPORTED_DRIVE_MODES = 0x6502
    # CiA 406, encoder profile
    ENCODER_MEASURING_UNITS_PER_REV = 0x6001
    ENCODER_TOTAL_MEASURING_RANGE = 0x6002
    ENCODER_POSITION = 0x6004
    ENCODER_CYCLIC_TIMER = 0x6200
    ENCODER_SINGLE_TURN_RESOLUTION = 0x6501


NMT_COB_ID = 0x000
"""CAN id of NMT commands (CiA 301)."""
SYNC_COB_ID = 0x080
"""CAN id of the SYNC message (CiA 301, the default of 0x1005)."""
COMMUNICATION_PROFILE = range(0x1000, 0x2000)
"""Indices of the communication profile area (CiA 301): what an NMT reset communication resets."""


class NmtCommand(enum.IntEnum):
    """NMT command specifiers (CiA 301)."""

    START = 0x01
    STOP = 0x02
    ENTER_PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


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
FAULT_RESET_BIT = 0x0080
"""Controlword bit 7: fault reset on its rising edge; while set, no other command acts."""


class DeviceCommand(enum.Enum):
    """The device control command of the controlword's bits 0-3 (CiA 402-2, table 28)."""

    DISABLE_VOLTAGE = 'disable voltage'
    QUICK_STOP = 'quick stop'
    SHUTDOWN = 'shutdown'
    SWITCH_ON = 'switch on'
    ENABLE_OPERATION = 'enable operation'


def command_of(controlword: int) -> DeviceCommand:
    """Return the command of a controlword's bits 0-3 (every value is exactly one of them)."""
    if not controlword & 0x02:
        return DeviceCommand.DISABLE_VOLTAGE
    if not controlword & 0x04:
        return DeviceCommand.QUICK_STOP
    if not controlword & 0x01:
        return DeviceCommand.SHUTDOWN
    return DeviceCommand.ENABLE_OPERATION if controlword & 0x08 else DeviceCommand.SWITCH_ON


_S = DriveState
_C = DeviceCommand
TRANSITIONS: Mapping[tuple[DriveState, DeviceCommand], DriveState] = {
    (_S.SWITCH_ON_DISABLED, _C.SHUTDOWN): _S.READY_TO_SWITCH_ON,  # 2
    (_S.READY_TO_SWITCH_ON, _C.DISABLE_VOLTAGE): _S.SWITCH_ON_DISABLED,  # 7
    (_S.READY_TO_SWITCH_ON, _C.QUICK_STOP): _S.SWITCH_ON_DISABLED,  # 7
    (_S.READY_TO_SWITCH_ON, _C.SWITCH_ON): _S.SWITCHED_ON,  # 3
    (_S.READY_TO_SWITCH_ON, _C.ENABLE_OPERATION): _S.OPERATION_ENABLED,  # 3 and 4 at once
    (_S.SWITCHED_ON, _C.DISABLE_VOLTAGE): _S.SWITCH_ON_DISABLED,  # 10
    (_S.SWITCHED_ON, _C.QUICK_STOP): _S.SWITCH_ON_DISABLED,  # 10
    (_S.SWITCHED_ON, _C.SHUTDOWN): _S.READY_TO_SWITCH_ON,  # 6
    (_S.SWITCHED_ON, _C.ENABLE_OPERATION): _S.OPERATION_ENABLED,  # 4
    (_S.OPERATION_ENABLED, _C.DISABLE_VOLTAGE): _S.SWITCH_ON_DISABLED,  # 9
    (_S.OPERATION_ENABLED, _C.QUICK_STOP): _S.QUICK_STOP_ACTIVE,  # 11
    (_S.OPERATION_ENABLED, _C.SHUTDOWN): _S.READY_TO_SWITCH_ON,  # 8
    (_S.OPERATION_ENABLED, _C.SWITCH_ON): _S.SWITCHED_ON,  # 5
    (_S.QUICK_STOP_ACTIVE, _C.DISABLE_VOLTAGE): _S.SWITCH_ON_DISABLED,  # 12
    (_S.QUICK_STOP_ACTIVE, _C.ENABLE_OPERATION): _S.OPERATION_ENABLED,  # 16: see below
}
"""The commanded transitions of the power state machine (CiA 402-2; the comments give the
standard's transition numbers). A (state, command) pair not in the table leaves the state as
it is; the transitions the drive takes on its own (faults, the end of a quick stop or fault
reaction) and the fault reset (bit 7, only from FAULT) are not commands of bits 0-3."""
RESUMABLE_IN_QUICK_STOP = frozenset({(_S.QUICK_STOP_ACTIVE, _C.ENABLE_OPERATION)})
"""Transitions taken only when the quick stop option code holds the drive (`quick_stop_holds`)."""
del _S, _C

QUICK_STOP_OPTION_DISABLE_AFTER_RAMP = 2
"""Quick stop option code (0x605A): brake on the quick stop ramp, then SWITCH ON DISABLED."""


def quick_stop_disables(option: int) -> bool:
    """Return whether a quick stop option code ends the stop in SWITCH ON DISABLED (1 to 4)."""
    return option in (1, 2, 3, 4)


def quick_stop_holds(option: int) -> bool:
    """Return whether a quick stop option code stays in QUICK STOP ACTIVE after the stop (5+)."""
    return option >= 5


MODE_CSP = 8
"""Modes of operation (0x6060) value of Cyclic Synchronous Position."""
SUPPORTED_MODE_CSP = 0x0080
"""Bit of Cyclic Synchronous Position in the supported drive modes (0x6502)."""

ERROR_OVER_CURRENT = 0x2310
ERROR_FOLLOWING = 0x8611
ERROR_SYNC_LOST = 0x8700
SDO_ABORT_VALUE_RANGE = 0x06090030
"""SDO abort code (CiA 301): value of the parameter written out of range."""
ERROR_REGISTER_GENERIC = 0x01
"""Error register (0x1001) bit 0: generic error, set with every fault."""

ERROR_CODES: dict[int, str] = {
    0x0000: 'no error',
    ERROR_OVER_CURRENT: 'continuous over-current',
    ERROR_FOLLOWING: 'following error',
    ERROR_SYNC_LOST: 'sync controller: SYNC lost',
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


def reports_error(emcy_code: int) -> bool:
    """Return whether an EMCY error code reports an error (0x00xx: error reset or no error)."""
    return bool(emcy_code & 0xFF00)


def describe_error(code: int) -> str:
    """Return 0xCODE and its meaning, as far as the driver knows it."""
    meaning = ERROR_CODES.get(code)
    if meaning is None:
        group = {0x2: 'current', 0x3: 'voltage', 0x4: 'temperature', 0x5: 'device hardware',
                 0x6: 'device software', 0x7: 'additional modules', 0x8: 'monitoring',
                 0x9: 'external', 0xF: 'additional functions'}.get(code >> 12, 'unknown')
        meaning = f'{group} error (see the drive manual)'
    return f'0x{code:04X} ({meaning})'
