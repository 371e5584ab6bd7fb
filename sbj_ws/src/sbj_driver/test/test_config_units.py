"""Settings, unit conversions, the CiA 402 vocabulary and the shipped EDS files."""

from __future__ import annotations

import math

import canopen
import pytest
from sbj_driver.cia402 import (
    CONTROLWORD,
    RESUMABLE_IN_QUICK_STOP,
    TRANSITIONS,
    DeviceCommand,
    DriveState,
    command_of,
    describe_error,
    state_of,
    statusword_of,
)
from sbj_driver.config import EDS_DRIVE, EDS_ENCODER, DriverConfig, EncoderSource, eds_path
from sbj_driver.errors import DriverConfigError
from sbj_driver.units import Units


@pytest.mark.parametrize('state', [s for s in DriveState if s is not DriveState.UNKNOWN])
def test_statusword_and_state_agree(state: DriveState) -> None:
    word = statusword_of(state)
    assert state_of(word) is state
    assert state_of(word | 0x3200) is state  # remote, target followed, following error


@pytest.mark.parametrize(('name', 'command'), [
    ('shutdown', DeviceCommand.SHUTDOWN), ('switch_on', DeviceCommand.SWITCH_ON),
    ('enable_operation', DeviceCommand.ENABLE_OPERATION),
    ('disable_voltage', DeviceCommand.DISABLE_VOLTAGE), ('quick_stop', DeviceCommand.QUICK_STOP),
])
def test_the_drivers_controlwords_decode_to_their_commands(name: str,
                                                           command: DeviceCommand) -> None:
    assert command_of(CONTROLWORD[name]) is command
    assert command_of(CONTROLWORD[name] | 0xFFF0) is command  # bits 4-15 do not matter


_S = DriveState
_C = DeviceCommand


@pytest.mark.parametrize(('state', 'command', 'expected'), [
    (_S.SWITCH_ON_DISABLED, _C.SHUTDOWN, _S.READY_TO_SWITCH_ON),
    (_S.SWITCH_ON_DISABLED, _C.ENABLE_OPERATION, _S.SWITCH_ON_DISABLED),  # no such transition
    (_S.READY_TO_SWITCH_ON, _C.ENABLE_OPERATION, _S.OPERATION_ENABLED),
    (_S.READY_TO_SWITCH_ON, _C.QUICK_STOP, _S.SWITCH_ON_DISABLED),
    (_S.SWITCHED_ON, _C.SHUTDOWN, _S.READY_TO_SWITCH_ON),
    (_S.OPERATION_ENABLED, _C.QUICK_STOP, _S.QUICK_STOP_ACTIVE),
    (_S.OPERATION_ENABLED, _C.SWITCH_ON, _S.SWITCHED_ON),
    (_S.OPERATION_ENABLED, _C.ENABLE_OPERATION, _S.OPERATION_ENABLED),
    (_S.QUICK_STOP_ACTIVE, _C.SHUTDOWN, _S.QUICK_STOP_ACTIVE),
    (_S.QUICK_STOP_ACTIVE, _C.DISABLE_VOLTAGE, _S.SWITCH_ON_DISABLED),
    (_S.FAULT, _C.ENABLE_OPERATION, _S.FAULT),  # only the fault reset leaves FAULT
])
def test_the_power_state_machine_table(state: DriveState, command: DeviceCommand,
                                       expected: DriveState) -> None:
    assert TRANSITIONS.get((state, command), state) is expected


def test_every_controlword_is_one_command_and_only_quick_stop_resumes_conditionally() -> None:
    assert {command_of(word) for word in range(16)} == set(DeviceCommand)
    assert {(_S.QUICK_STOP_ACTIVE, _C.ENABLE_OPERATION)} == RESUMABLE_IN_QUICK_STOP
    assert TRANSITIONS.keys() >= RESUMABLE_IN_QUICK_STOP


def test_error_codes_are_named() -> None:
    assert describe_error(0x2310) == '0x2310 (continuous over-current)'
    assert 'monitoring' in describe_error(0x8F00)


@pytest.mark.parametrize(('cpr', 'offset', 'phi'), [
    (2**16, 0, 0.35), (2**16, 0, -0.35), (2**16, 100, -0.3), (2**16, 65_000, 0.2),
    (4096, 4000, -1.0), (2**20, 12_345, 3.0),
])
def test_single_turn_angle_round_trip(cpr: int, offset: int, phi: float) -> None:
    units = Units(DriverConfig(encoder_counts_per_rev=cpr, encoder_zero_offset_counts=offset))
    counts = units.encoder_counts_of(phi)
    assert 0 <= counts < cpr
    assert units.angle_of(counts) == pytest.approx(phi, abs=math.pi / cpr)


def test_paddle_counts_round_trip_with_offset() -> None:
    units = Units(DriverConfig(paddle_counts_per_meter=200_000, paddle_zero_offset_counts=-5000))
    assert units.counts_of(0.1) == 15_000
    assert units.paddle_of(15_000) == pytest.approx(0.1)


@pytest.mark.parametrize(('kwargs', 'message'), [
    ({'cycle_rate_hz': 50}, 'cycle_rate_hz=50'),
    ({'publish_rate_hz': 5000.0}, 'publish_rate_hz'),
    ({'encoder_node_id': 1}, 'equals drive_node_id'),
    ({'drive_node_id': 128}, 'drive_node_id=128'),
    ({'paddle_counts_per_meter': 10**9, 'paddle_zero_offset_counts': 2**31 - 1}, '32-bit'),
    ({'eds_drive': '/nonexistent.eds'}, 'is not a file'),
    ({'watchdog_silent_cycles': 0}, 'watchdog_silent_cycles'),
])
def test_bad_settings_say_what_is_wrong(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(DriverConfigError, match=message):
        DriverConfig(**kwargs)  # type: ignore[arg-type]


def test_encoder_source_names() -> None:
    assert EncoderSource.parse('drive_aux') is EncoderSource.DRIVE_AUX
    with pytest.raises(DriverConfigError, match="'canopen_encoder', 'drive_aux'"):
        EncoderSource.parse('aux')
    assert DriverConfig().publish_every == 5


def test_shipped_eds_files_load_with_the_objects_the_driver_uses() -> None:
    drive = canopen.import_od(str(eds_path(EDS_DRIVE)), 1)
    for index in (0x6040, 0x6041, 0x6060, 0x6061, 0x6064, 0x607A, 0x6502, 0x20A0, 0x603F,
                  0x6065, 0x6066, 0x6085, 0x607D, 0x60C2, 0x1400, 0x1600, 0x1800, 0x1A00):
        assert index in drive, hex(index)
    assert drive[0x1800][1].default == 0x181  # $NODEID+0x180 resolved
    assert drive[0x6502].default & 0x80  # CSP supported (canopen's op_mode reads it)
    encoder = canopen.import_od(str(eds_path(EDS_ENCODER)), 2)
    assert encoder[0x6004].pdo_mappable and encoder[0x1800][1].default == 0x182
