"""The bring-up steps on the canopen nodes: NMT reset, PDO mapping, drive objects, CSP.

Each step is a function of the nodes and the settings; `map_pdos` returns the PDO maps and
variables the cycle reads and writes (`PdoHandles`), so the cycle step never looks an object
up by its index. `DriveController.bring_up` runs them in order (docs/driver.md, "Bring-up").
Every step blocks on SDO transfers and raises `BringUpError` with what to check.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time

import canopen
from canopen.pdo.base import PdoMap, PdoVariable
from canopen.profiles.p402 import BaseNode402

from sbj_driver.cia402 import (
    CONTROLWORD,
    MODE_CSP,
    QUICK_STOP_OPTION_DISABLE_AFTER_RAMP,
    SUPPORTED_MODE_CSP,
    ObjectIndex,
)
from sbj_driver.config import DriverConfig, EncoderSource
from sbj_driver.errors import BringUpError
from sbj_driver.units import Units

__all__ = [
    'PdoHandles',
    'configure_drive_objects',
    'hold_actual_position',
    'map_pdos',
    'nmt_boot_waiter',
    'reset_communication',
    'select_csp',
    'setup_402',
]

_MODE_POLL_S = 0.002
"""Interval of the 0x6061 polls while the drive switches to CSP [s]."""


@dataclasses.dataclass(frozen=True)
class PdoHandles:
    """The PDOs of the cycle as mapped at bring-up (docs/driver.md, the PDO table).

    Attributes:
        rpdo: drive RPDO1, sent before every SYNC.
        controlword: its 0x6040 controlword.
        target: its 0x607A target position [counts].
        drive_tpdo: drive TPDO1, the drive's answer to a SYNC.
        statusword: its 0x6041 statusword.
        position: its 0x6064 position actual value [counts].
        angle_tpdo: the TPDO with the pendulum angle: encoder TPDO1, or drive TPDO2.
        angle: the angle's variable in it: encoder 0x6004, or `drive_aux_object` [counts].

    """

    rpdo: PdoMap
    controlword: PdoVariable
    target: PdoVariable
    drive_tpdo: PdoMap
    statusword: PdoVariable
    position: PdoVariable
    angle_tpdo: PdoMap
    angle: PdoVariable


def nmt_boot_waiter(node: canopen.RemoteNode) -> threading.Event:
    """Return an event set on every boot-up (heartbeat state 0) of the node."""
    event = threading.Event()

    def on_heartbeat(state: int) -> None:
        if state == 0:
            event.set()

    node.nmt.add_heartbeat_callback(on_heartbeat)
    return event


def reset_communication(drive: BaseNode402,
                        boot_waits: list[tuple[canopen.RemoteNode, threading.Event]],
                        config: DriverConfig) -> None:
    """Send NMT reset communication to every node and wait for each one's boot-up.

    boot_waits: each node with its `nmt_boot_waiter`, the drive first.
    """
    timeout = config.bringup_timeout_s
    for _, event in boot_waits:
        event.clear()
    for node, _ in boot_waits:
        node.nmt.state = 'RESET COMMUNICATION'
    for node, event in boot_waits:
        if not event.wait(timeout):
            role = 'drive' if node is drive else 'encoder'
            option = 'drive_node_id' if node is drive else 'encoder_node_id'
            raise BringUpError(f'{role} node {node.id} sent no boot-up within {timeout} s '
                               f'of NMT reset communication: check that it is powered, on '
                               f'can_channel={config.can.channel!r} and has node id '
                               f'{node.id} ({option})')


def _map(node: canopen.RemoteNode, pdo_map: PdoMap, entries: tuple[tuple[int, int], ...], *,
         enabled: bool) -> None:
    pdo_map.read(from_od=True)
    pdo_map.clear()
    for index, subindex in entries:
        if pdo_map.add_variable(index, subindex) is None:
            raise BringUpError(f'object 0x{index:04X}:{subindex} is not in the EDS of node '
                               f'{node.id}; use an EDS that has it (docs/driver.md)')
    pdo_map.trans_type = 1  # synchronous: sent on every SYNC, applied at the next
    pdo_map.enabled = enabled
    pdo_map.save()


def _map_drive_pdos(drive: BaseNode402, config: DriverConfig) -> None:
    aux = config.encoder_source is EncoderSource.DRIVE_AUX
    for number in list(drive.rpdo.map)[1:]:
        _map(drive, drive.rpdo[number], (), enabled=False)
    for number in list(drive.tpdo.map)[2:]:
        _map(drive, drive.tpdo[number], (), enabled=False)
    _map(drive, drive.rpdo[1], ((ObjectIndex.CONTROLWORD, 0), (ObjectIndex.TARGET_POSITION, 0)),
         enabled=True)
    _map(drive, drive.tpdo[1], ((ObjectIndex.STATUSWORD, 0), (ObjectIndex.POSITION_ACTUAL, 0)),
         enabled=True)
    _map(drive, drive.tpdo[2], ((config.drive_aux_object, 0),) if aux else (), enabled=aux)


def _map_encoder_pdos(encoder: canopen.RemoteNode) -> None:
    for number in list(encoder.tpdo.map)[1:]:
        _map(encoder, encoder.tpdo[number], (), enabled=False)
    _map(encoder, encoder.tpdo[1], ((ObjectIndex.ENCODER_POSITION, 0),), enabled=True)
    if ObjectIndex.ENCODER_CYCLIC_TIMER in encoder.object_dictionary:
        # No cyclic timer: only the synchronous TPDO.
        encoder.sdo[ObjectIndex.ENCODER_CYCLIC_TIMER].raw = 0


def map_pdos(drive: BaseNode402, encoder: canopen.RemoteNode | None,
             config: DriverConfig) -> PdoHandles:
    """Map the cycle's PDOs by SDO, disable every other one; return the mapped handles."""
    _map_drive_pdos(drive, config)
    if encoder is None:
        angle_tpdo = drive.tpdo[2]
        angle = angle_tpdo[config.drive_aux_object]
    else:
        _map_encoder_pdos(encoder)
        angle_tpdo = encoder.tpdo[1]
        angle = angle_tpdo[ObjectIndex.ENCODER_POSITION]
    rpdo, drive_tpdo = drive.rpdo[1], drive.tpdo[1]
    return PdoHandles(rpdo=rpdo, controlword=rpdo[ObjectIndex.CONTROLWORD],
                      target=rpdo[ObjectIndex.TARGET_POSITION], drive_tpdo=drive_tpdo,
                      statusword=drive_tpdo[ObjectIndex.STATUSWORD],
                      position=drive_tpdo[ObjectIndex.POSITION_ACTUAL],
                      angle_tpdo=angle_tpdo, angle=angle)


def configure_drive_objects(drive: BaseNode402, config: DriverConfig, units: Units) -> None:
    """Write the cycle period, the stroke and the quick stop ramp the drive supports."""
    od = drive.object_dictionary
    sdo = drive.sdo
    period_us = round(1e6 / config.cycle_rate_hz)
    if ObjectIndex.COMMUNICATION_CYCLE_PERIOD in od:
        sdo[ObjectIndex.COMMUNICATION_CYCLE_PERIOD].raw = period_us
    if ObjectIndex.INTERPOLATION_TIME_PERIOD in od:
        value, index = (period_us // 1000, -3) if period_us % 1000 == 0 \
            else (period_us // 100, -4)
        sdo[ObjectIndex.INTERPOLATION_TIME_PERIOD][1].raw = value
        sdo[ObjectIndex.INTERPOLATION_TIME_PERIOD][2].raw = index
    if ObjectIndex.SOFTWARE_POSITION_LIMIT in od:
        sdo[ObjectIndex.SOFTWARE_POSITION_LIMIT][1].raw = units.counts_of(config.limits.z_min)
        sdo[ObjectIndex.SOFTWARE_POSITION_LIMIT][2].raw = units.counts_of(config.limits.z_max)
    if ObjectIndex.QUICK_STOP_DECELERATION in od:
        sdo[ObjectIndex.QUICK_STOP_DECELERATION].raw = round(
            config.limits.a_max * config.paddle_counts_per_meter)
    if ObjectIndex.QUICK_STOP_OPTION in od:
        sdo[ObjectIndex.QUICK_STOP_OPTION].raw = QUICK_STOP_OPTION_DISABLE_AFTER_RAMP


def select_csp(drive: BaseNode402, config: DriverConfig) -> None:
    """Check that the drive supports CSP, select it and wait until the drive reports it."""
    if ObjectIndex.SUPPORTED_DRIVE_MODES not in drive.object_dictionary:
        raise BringUpError(f'the EDS of drive node {drive.id} has no 0x6502 (supported '
                           'drive modes), which canopen needs: add it to the EDS')
    supported = drive.sdo[ObjectIndex.SUPPORTED_DRIVE_MODES].raw
    if not supported & SUPPORTED_MODE_CSP:
        raise BringUpError(f'drive node {drive.id} does not support Cyclic Synchronous '
                           f'Position (0x6502 = 0x{supported:08X}, bit 7 clear)')
    drive.sdo[ObjectIndex.MODES_OF_OPERATION].raw = MODE_CSP
    deadline = time.monotonic() + config.bringup_timeout_s
    while (mode := drive.sdo[ObjectIndex.MODES_OF_OPERATION_DISPLAY].raw) != MODE_CSP:
        if time.monotonic() > deadline:
            raise BringUpError(f'drive node {drive.id} did not switch to Cyclic Synchronous '
                               f'Position: 0x6061 reads {mode} after '
                               f'{config.bringup_timeout_s} s')
        time.sleep(_MODE_POLL_S)


def hold_actual_position(drive: BaseNode402, pdos: PdoHandles) -> int:
    """Set the target (by SDO and in RPDO1) to the actual position, controlword 0; return it."""
    actual = int(drive.sdo[ObjectIndex.POSITION_ACTUAL].raw)
    drive.sdo[ObjectIndex.TARGET_POSITION].raw = actual
    pdos.target.raw = actual
    pdos.controlword.raw = CONTROLWORD['disable_voltage']
    return actual


def setup_402(drive: BaseNode402) -> None:
    """Let BaseNode402 find the statusword TPDO and the controlword RPDO.

    Its warnings about modes of operation not being in a PDO are expected: the mode is set
    once by SDO (`select_csp`), so they are silenced for this call.
    """
    p402_logger = logging.getLogger('canopen.profiles.p402')
    level = p402_logger.level
    p402_logger.setLevel(logging.ERROR)
    try:
        drive.setup_402_state_machine(read_pdos=False)
    finally:
        p402_logger.setLevel(level)
