"""Emulated CANopen devices on canopen `LocalNode`s: the CiA 402 drive and the CiA 406 encoder.

canopen's `LocalNode` is an object dictionary with an SDO server and nothing more, so this
module adds what a device does on its own (docs/driver.md describes the drive it emulates):

* NMT: boot-up after a reset, PRE-OPERATIONAL, and PDOs only while OPERATIONAL;
* PDOs from the dictionary's own mapping (whatever the master configured by SDO):
  synchronous RPDOs are applied to the dictionary at the next SYNC (through the write hooks, as
  an SDO download would be), synchronous TPDOs are filled from it and sent on SYNC;
* the drive: the CiA 402 power state machine (fault reset on the rising edge of controlword
  bit 7, quick stop with option code 0x605A), Cyclic Synchronous Position with a following
  error monitor (0x6065 window, 0x6066 time), software position limits (0x607D), the quick
  stop ramp (0x6085), SYNC supervision, EMCY on faults, and fault injection;
* the encoder: 0x6004 position value of the world's pendulum angle, single-turn.

Every hook runs in the emulator network's notifier thread; the `Emulator` (emulator.py) guards
them, because canopen drops a callback that raises.
"""

from __future__ import annotations

import collections
import dataclasses
import enum
import logging
from typing import Any

import canopen
from canopen.sdo import SdoAbortedError

from sbj_driver.cia402 import (
    COMMUNICATION_PROFILE,
    ERROR_FOLLOWING,
    ERROR_OVER_CURRENT,
    ERROR_REGISTER_GENERIC,
    ERROR_SYNC_LOST,
    FAULT_RESET_BIT,
    MODE_CSP,
    RESUMABLE_IN_QUICK_STOP,
    SDO_ABORT_VALUE_RANGE,
    STATUS_FOLLOWING_ERROR,
    STATUS_REMOTE,
    STATUS_TARGET_FOLLOWED,
    TRANSITIONS,
    DriveState,
    NmtCommand,
    ObjectIndex,
    command_of,
    quick_stop_disables,
    quick_stop_holds,
    statusword_of,
)
from sbj_driver.config import AUX_POSITION_INDEX
from sbj_driver.emulator.world import EmulatedAxis
from sbj_driver.units import Units

__all__ = ['DriveEmulator', 'EmulatedNode', 'EncoderEmulator', 'FaultKind', 'TargetRecord']

logger = logging.getLogger(__name__)

_HISTORY = 30
"""Periods of (time, demand, position, velocity) logged with a following-error fault."""


class FaultKind(enum.Enum):
    """Faults the emulator can inject."""

    OVER_CURRENT = 'over_current'
    """The drive trips on over-current (0x2310): fault reaction, then FAULT."""
    FOLLOWING_ERROR = 'following_error'
    """The axis jams where it is; the demand runs on until the following error monitor trips
    (0x8611). The jam clears with the fault reset."""
    LOST_SYNC = 'lost_sync'
    """The drive stops seeing SYNC (and so sends no TPDO); after its SYNC timeout it faults
    (0x8700). Lasts until cleared."""
    DRIVE_SILENT = 'drive_silent'
    """The drive sends no TPDO but keeps following. Lasts until cleared."""
    ENCODER_SILENT = 'encoder_silent'
    """The pendulum encoder sends no TPDO. Lasts until cleared."""


class EmulatedNode:
    """NMT and PDO behaviour of a device on a `LocalNode` (subclasses add the application)."""

    def __init__(self, network: canopen.Network, node_id: int, eds: str) -> None:
        self.node: canopen.LocalNode = network.create_node(node_id, eds)
        self.node.add_read_callback(self._read_hook)
        self.node.add_write_callback(self._write_hook)
        self.operational = False
        self.silent = False
        self._pending: list[Any] = []  # synchronous RPDO maps received since the last SYNC
        self._sync_counts: dict[int, int] = {}
        self._tpdos: list[Any] = []

    @property
    def node_id(self) -> int:
        """Return the node id."""
        return int(self.node.id)

    # ---- NMT

    def boot(self) -> None:
        """Send the boot-up message and enter PRE-OPERATIONAL (after power-on or a reset)."""
        self.operational = False
        self._pending.clear()
        # canopen's NMT state INITIALISING: sends the boot-up message.
        self.node.nmt.send_command(NmtCommand.RESET_COMMUNICATION)
        self.node.nmt.send_command(NmtCommand.ENTER_PRE_OPERATIONAL)

    def on_nmt(self, command: int) -> None:
        """React to an NMT command addressed to this node (after canopen's own handling)."""
        if command in (NmtCommand.RESET_NODE, NmtCommand.RESET_COMMUNICATION):
            if command == NmtCommand.RESET_NODE:
                self.reset_application()
            self._reset_communication()
            self.boot()
        elif command == NmtCommand.START:
            self._load_pdos()
            self.operational = True
        elif command in (NmtCommand.STOP, NmtCommand.ENTER_PRE_OPERATIONAL):
            self.operational = False

    def reset_application(self) -> None:
        """Reset the application objects (NMT reset node)."""
        self.node.data_store.clear()

    def _reset_communication(self) -> None:
        for index in [i for i in self.node.data_store if i in COMMUNICATION_PROFILE]:
            del self.node.data_store[index]

    def _load_pdos(self) -> None:
        """Read the PDO configuration the master left in the dictionary."""
        node = self.node
        node.rpdo.read()
        node.tpdo.read()
        for pdo_map in node.rpdo.map.values():
            if self._on_rpdo not in pdo_map.callbacks:
                pdo_map.add_callback(self._on_rpdo)
        self._tpdos = [m for m in node.tpdo.map.values()
                       if m.enabled and m.trans_type is not None and 1 <= m.trans_type <= 240]
        self._sync_counts = {id(m): 0 for m in self._tpdos}

    def _on_rpdo(self, pdo_map: Any) -> None:
        """Take an RPDO: synchronous ones wait for the SYNC, others apply at once."""
        try:
            if not (self.operational and pdo_map.enabled):
                return
            if pdo_map.trans_type is not None and pdo_map.trans_type <= 240:
                if pdo_map not in self._pending:
                    self._pending.append(pdo_map)
            else:
                self._apply(pdo_map)
        except Exception:  # canopen would drop this callback for good
            logger.exception('emulator: RPDO of node %d failed', self.node_id)

    def _apply(self, pdo_map: Any) -> None:
        for var in pdo_map.map:
            if var.length:
                try:
                    self.node.set_data(var.index, var.subindex, var.get_data())
                except SdoAbortedError as err:
                    logger.warning('emulator: node %d refused RPDO object 0x%04X: %s',
                                   self.node_id, var.index, err)

    def apply_pending(self) -> None:
        """Apply the synchronous RPDOs received before this SYNC."""
        pending, self._pending = self._pending, []
        for pdo_map in pending:
            self._apply(pdo_map)

    def send_tpdos(self, transmit: bool = True) -> None:
        """Fill the synchronous TPDOs from the dictionary and send the ones due at this SYNC.

        transmit: False counts the SYNC without sending (an answer the emulator is too late
        for).
        """
        if not self.operational or self.silent:
            return
        node = self.node
        for pdo_map in self._tpdos:
            key = id(pdo_map)
            count = self._sync_counts[key] + 1
            if count < pdo_map.trans_type:
                self._sync_counts[key] = count
                continue
            self._sync_counts[key] = 0
            if not transmit:
                continue
            for var in pdo_map.map:
                if var.length:
                    var.set_data(node.get_data(var.index, var.subindex))
            pdo_map.transmit()

    # ---- dictionary hooks (subclasses)

    def _read_hook(self, index: int, subindex: int, od: Any) -> Any:
        return None

    def _write_hook(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        return None


class EncoderEmulator(EmulatedNode):
    """A CiA 406 single-turn encoder reading the world's pendulum angle."""

    def __init__(self, network: canopen.Network, node_id: int, eds: str, units: Units) -> None:
        super().__init__(network, node_id, eds)
        self.units = units
        self.angle_rad = 0.0

    def _read_hook(self, index: int, subindex: int, od: Any) -> Any:
        if index == ObjectIndex.ENCODER_POSITION:
            return self.units.encoder_counts_of(self.angle_rad)
        if index in (ObjectIndex.ENCODER_MEASURING_UNITS_PER_REV,
                     ObjectIndex.ENCODER_TOTAL_MEASURING_RANGE,
                     ObjectIndex.ENCODER_SINGLE_TURN_RESOLUTION):
            return self.units.counts_per_rev
        return None


@dataclasses.dataclass(frozen=True)
class TargetRecord:
    """What the drive did at one SYNC: wall time [s], latched target [counts], state, axis.

    demand_m is the CSP demand the interpolation to the target starts from [m].
    """

    t: float
    target_counts: int
    state: str
    z: float
    v: float
    demand_m: float


class DriveEmulator(EmulatedNode):
    """A CiA 402 servo drive in CSP driving an `EmulatedAxis`.

    Args:
        network: the emulator's network.
        node_id: the drive's node id.
        eds: its EDS file.
        units: position and angle scaling (the driver's configuration).
        axis: the motor.
        sync_timeout_cycles: SYNC periods without a SYNC (while enabled) that fault the drive.
        bridging_cycles: periods without a SYNC the CSP demand goes on at its last velocity
            before it holds (the driver's `csp_bridging_cycles`).
        record_targets: how many SYNCs of `TargetRecord` to keep (0: none).

    """

    def __init__(self, network: canopen.Network, node_id: int, eds: str, units: Units,
                 axis: EmulatedAxis, *, sync_timeout_cycles: int = 10,
                 bridging_cycles: int = 10, record_targets: int = 0) -> None:
        super().__init__(network, node_id, eds)
        self.units = units
        self.axis = axis
        self.sync_timeout_cycles = sync_timeout_cycles
        self.bridging_cycles = bridging_cycles
        self.state = DriveState.NOT_READY_TO_SWITCH_ON
        self.mode = 0
        self.error_code = 0
        self.aux_angle_rad = 0.0
        self.latch_delay_s = 0.0
        """How long after the axis' last period end the SYNC latched its position [s]."""
        self._controlword = 0
        self._target = units.counts_of(axis.z)
        self._demand_m = axis.z
        self._clock = 0.0
        self._segment = (0.0, axis.z, axis.z)
        self._over_window = 0
        self._following = False
        self._jammed = False
        self.lost_sync = False
        self._last_sync_step: int | None = None
        self.records: collections.deque[TargetRecord] = collections.deque(
            maxlen=max(record_targets, 1))
        self._record = record_targets > 0
        self.injected: list[str] = []
        self._values: dict[tuple[int, int], int] = {}
        self._history: collections.deque[tuple[float, float, float, float]] = \
            collections.deque(maxlen=_HISTORY)
        self._latches: collections.deque[tuple[float, float]] = collections.deque(maxlen=_HISTORY)

    # ---- the state machine

    def power_on(self) -> None:
        """Enter SWITCH ON DISABLED (automatic after NOT READY TO SWITCH ON) and boot."""
        self.state = DriveState.SWITCH_ON_DISABLED
        self.boot()

    def reset_application(self) -> None:
        """Reset the application (NMT reset node): faults without a cause clear."""
        super().reset_application()
        self._values.clear()
        self._jammed = False
        self.mode = 0
        if not self.lost_sync:
            self.error_code = 0
            self.state = DriveState.SWITCH_ON_DISABLED

    def _command(self, cw: int) -> None:
        """Apply a controlword: the fault reset from FAULT, else the table's transition."""
        rising = bool(cw & FAULT_RESET_BIT) and not self._controlword & FAULT_RESET_BIT
        self._controlword = cw
        state = self.state
        if state is DriveState.FAULT:
            if rising and not self.lost_sync:
                self.error_code = 0
                self._jammed = False
                self._following = False
                self.state = DriveState.SWITCH_ON_DISABLED
                if self.operational:
                    self.node.emcy.reset()
            return
        if state is DriveState.FAULT_REACTION_ACTIVE or cw & FAULT_RESET_BIT:
            return
        transition = (state, command_of(cw))
        new = TRANSITIONS.get(transition, state)
        if transition in RESUMABLE_IN_QUICK_STOP and not quick_stop_holds(
                self._quick_stop_option()):
            new = state
        if new is DriveState.OPERATION_ENABLED and state is not new:
            self._demand_m = target = self.units.paddle_of(self._target)
            self._segment = (self._clock, target, target)
            self.axis.reset_reference()
            self._over_window = 0
        self.state = new

    def _quick_stop_option(self) -> int:
        return int(self._od_value(ObjectIndex.QUICK_STOP_OPTION, 2))

    def _od_value(self, index: int, default: int, subindex: int = 0) -> int:
        """Return a parameter object's value (cached until the next write)."""
        key = (index, subindex)
        value = self._values.get(key)
        if value is None:
            try:
                od = self.node.object_dictionary[index]
                if subindex:
                    od = od[subindex]
                value = int(od.decode_raw(self.node.get_data(index, subindex)))
            except (KeyError, SdoAbortedError):
                value = default
            self._values[key] = value
        return value

    def fault(self, code: int) -> None:
        """Trip with an error code: fault reaction while powered, FAULT otherwise; EMCY."""
        if self.state.faulted:
            return
        self.error_code = code
        powered = self.state in (DriveState.OPERATION_ENABLED, DriveState.QUICK_STOP_ACTIVE)
        self.state = DriveState.FAULT_REACTION_ACTIVE if powered else DriveState.FAULT
        if self.operational:
            self.node.emcy.send(code, ERROR_REGISTER_GENERIC)

    def inject(self, kind: FaultKind) -> None:
        """Inject a fault (see `FaultKind`)."""
        self.injected.append(kind.value)
        if kind is FaultKind.OVER_CURRENT:
            self.fault(ERROR_OVER_CURRENT)
        elif kind is FaultKind.FOLLOWING_ERROR:
            self._jammed = True
        elif kind is FaultKind.LOST_SYNC:
            self.lost_sync = True
        elif kind is FaultKind.DRIVE_SILENT:
            self.silent = True

    def clear(self, kind: FaultKind) -> None:
        """End a lasting injected fault (the drive stays in FAULT until reset)."""
        if kind is FaultKind.LOST_SYNC:
            self.lost_sync = False
        elif kind is FaultKind.DRIVE_SILENT:
            self.silent = False
        elif kind is FaultKind.FOLLOWING_ERROR:
            self._jammed = False

    # ---- SYNC

    def on_sync(self, step: int, now: float | None = None, answer: bool = True) -> bool:
        """Take the SYNC of world step `step`; return False if the drive did not see it.

        now: the start of the SYNC's period on the drive's clock [s] (the interpolation starts
        there); None: the end of the last period moved.
        answer: send the synchronous TPDOs (False: the emulator is too late for them).
        """
        if not self.operational:
            return False
        if self.lost_sync:
            last = self._last_sync_step
            if (self.state is DriveState.OPERATION_ENABLED and last is not None
                    and step - last > self.sync_timeout_cycles):
                self.fault(ERROR_SYNC_LOST)
            return False
        self._last_sync_step = step
        self.send_tpdos(answer)
        self.apply_pending()
        self.latch(now)
        return True

    def latch(self, now: float | None = None) -> None:
        """Latch the target at a SYNC: interpolate to it over one period from `now` [s].

        CSP with linear interpolation on the drive's clock: from the demand at `now` (so the
        demand never jumps) to the target, reached one period later; past that (periods
        without a SYNC), the demand goes on at the segment's velocity for up to
        `bridging_cycles` periods, then holds, as CSP drives bridge a late target; always
        within the software position limits.
        """
        # Never before the last period moved: a grid that moved back (a SYNC a period late
        # taken for the next period) must not make the demand jump back.
        t = self._clock if now is None else max(now, self._clock)
        self._segment = (t, self.demand_at(t), self.units.paddle_of(self._clamped_target()))
        self._latches.append((t, self._segment[2]))

    def demand_at(self, t: float) -> float:
        """Return the CSP demand at wall time t [s] [m]."""
        t0, start, end = self._segment
        u = (t - t0) / self.axis.dt
        if u <= 1.0:
            return start + (end - start) * max(u, 0.0)
        demand = end + (end - start) * min(u - 1.0, self.bridging_cycles)
        limits = self._software_limits()
        if limits is not None:
            paddle_of = self.units.paddle_of
            demand = min(max(demand, paddle_of(limits[0])), paddle_of(limits[1]))
        return demand

    def record(self, t: float) -> None:
        """Keep what the drive latched at this SYNC (for tests and the limiter check)."""
        if self._record:
            self.records.append(TargetRecord(t, self._target, self.state.value, self.axis.z,
                                             self.axis.v, self._segment[1]))

    def move(self, t_end: float | None = None) -> tuple[float, float]:
        """Advance the axis one period in the current state; return its (z, z') at the end.

        t_end: wall time at the period's end [s] (the world's grid); None: one period after
        the last. The CSP demand there is the interpolation of `latch`.
        """
        axis = self.axis
        self._clock = t = self._clock + axis.dt if t_end is None else t_end
        state = self.state
        if state is DriveState.OPERATION_ENABLED and self.mode == MODE_CSP:
            self._demand_m = demand = self.demand_at(t)
            self._history.append((t, demand, axis.z, axis.v))
            if self._jammed:
                axis.brake(axis.limits.a_max)
            else:
                axis.follow(demand)
            self._check_following(demand)
        elif state in (DriveState.QUICK_STOP_ACTIVE, DriveState.FAULT_REACTION_ACTIVE):
            decel = (self._od_value(ObjectIndex.QUICK_STOP_DECELERATION, 0)
                     / self.units.paddle.counts_per_meter)
            axis.brake(decel)
            if axis.v == 0.0:
                if state is DriveState.FAULT_REACTION_ACTIVE:
                    self.state = DriveState.FAULT
                elif quick_stop_disables(self._quick_stop_option()):
                    self.state = DriveState.SWITCH_ON_DISABLED
        else:
            # Not in CSP or not powered: the axis is held (it is at rest in every normal case).
            axis.brake(axis.limits.a_max)
        return axis.z, axis.v

    def _software_limits(self) -> tuple[int, int] | None:
        """Return the software position limits 0x607D [counts], or None if unset."""
        low = self._od_value(ObjectIndex.SOFTWARE_POSITION_LIMIT, -(2**31), 1)
        high = self._od_value(ObjectIndex.SOFTWARE_POSITION_LIMIT, 2**31 - 1, 2)
        return (low, high) if low < high else None

    def _clamped_target(self) -> int:
        limits = self._software_limits()
        return self._target if limits is None else min(max(self._target, limits[0]), limits[1])

    def _check_following(self, demand_m: float) -> None:
        error = self.units.counts_of(demand_m) - self.units.counts_of(self.axis.z)
        window = self._od_value(ObjectIndex.FOLLOWING_ERROR_WINDOW, 0)
        if window and abs(error) > window:
            self._over_window += 1
            timeout_ms = self._od_value(ObjectIndex.FOLLOWING_ERROR_TIMEOUT, 0)
            if self._over_window * self.axis.dt * 1000.0 > timeout_ms:
                self._following = True
                if not self._jammed:
                    self._log_following_error()
                self.fault(ERROR_FOLLOWING)
        else:
            self._over_window = 0

    def _log_following_error(self) -> None:
        rows = list(self._history)
        t_last = rows[-1][0] if rows else 0.0
        logger.warning(
            'emulator: following error beyond the window (0x6065 %d counts for 0x6066 %d ms); '
            'the last periods as (t - now [ms], demand, position [mm], velocity [m/s]): %s',
            self._od_value(ObjectIndex.FOLLOWING_ERROR_WINDOW, 0),
            self._od_value(ObjectIndex.FOLLOWING_ERROR_TIMEOUT, 0),
            ' '.join(f'({(t - t_last) * 1e3:.2f}, {d * 1e3:.3f}, {z * 1e3:.3f}, {v:.3f})'
                     for t, d, z, v in rows))
        logger.warning('emulator: the targets latched as (t - now [ms], target [mm]): %s',
                       ' '.join(f'({(t - t_last) * 1e3:.2f}, {target * 1e3:.3f})'
                                for t, target in self._latches))

    # ---- dictionary hooks

    def _read_hook(self, index: int, subindex: int, od: Any) -> Any:
        if index == ObjectIndex.STATUSWORD:
            word = statusword_of(self.state) | STATUS_REMOTE
            if self.state is DriveState.OPERATION_ENABLED and self.mode == MODE_CSP:
                word |= STATUS_TARGET_FOLLOWED
            if self._following:
                word |= STATUS_FOLLOWING_ERROR
            return word
        if index == ObjectIndex.POSITION_ACTUAL:
            return self.units.counts_of(self.axis.z + self.axis.v * self.latch_delay_s)
        if index == ObjectIndex.VELOCITY_ACTUAL:
            return round(self.axis.v * self.units.paddle.counts_per_meter)
        if index == ObjectIndex.POSITION_DEMAND:
            return self.units.counts_of(self._demand_m)
        if index == ObjectIndex.FOLLOWING_ERROR_ACTUAL:
            return self.units.counts_of(self._demand_m) - self.units.counts_of(self.axis.z)
        if index == ObjectIndex.MODES_OF_OPERATION_DISPLAY:
            return self.mode
        if index == ObjectIndex.ERROR_CODE:
            return self.error_code
        if index == ObjectIndex.ERROR_REGISTER:
            return ERROR_REGISTER_GENERIC if self.error_code else 0x00
        if index == AUX_POSITION_INDEX:
            return self.units.encoder_counts_of(self.aux_angle_rad)
        return None

    def _write_hook(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        if index == ObjectIndex.CONTROLWORD:
            self._command(int(od.decode_raw(data)))
        elif index == ObjectIndex.MODES_OF_OPERATION:
            mode = int(od.decode_raw(data))
            if mode not in (0, MODE_CSP):
                raise SdoAbortedError(SDO_ABORT_VALUE_RANGE)
            self.mode = mode
        elif index == ObjectIndex.TARGET_POSITION:
            self._target = int(od.decode_raw(data))
        self._values.clear()
