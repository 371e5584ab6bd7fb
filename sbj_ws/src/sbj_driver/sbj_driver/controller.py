"""The drive controller: bring-up, the per-SYNC step, faults and the stop on shutdown.

`DriveController` owns the drive (canopen `BaseNode402`) and the pendulum encoder
(`RemoteNode`) on a canopen `Network`; it imports neither rclpy nor message types. Two kinds of
callers use it:

* the CAN cycle (`sbj_driver.cycle.CanCycle`), once a period and in its own thread:
  `before_sync` sends the RPDO prepared in the previous period, the cycle sends the SYNC and
  waits on `answered` for the TPDOs of that SYNC, then `after_sync` turns them into a
  measurement and prepares the next target (the work is `sbj_driver.cycle_step.CycleStep`'s,
  which also describes the timing of a target and the watchdog);
* a control thread: `bring_up` (its steps are `sbj_driver.bring_up`'s), `reset_fault`, `stop`
  block on SDO transfers and on state changes of the drive (which need the cycle running),
  `accept_trajectory` does not.

Trajectories are sampled by cubic Hermite of (z, z'): the planner's motions are piecewise
quadratic with accelerations that jump at the knots, which quintic interpolation with the knot
accelerations would not reproduce (sbj_model.trajectory).
"""

from __future__ import annotations

from collections.abc import Callable
import dataclasses
import math
import threading
import time
from typing import Any

import can
import canopen
from canopen.emcy import EmcyError
from canopen.profiles.p402 import BaseNode402
from canopen.sdo import SdoAbortedError, SdoCommunicationError
from sbj_model.limits import LimiterState, PaddleLimiter, UnrecoverableStateError
from sbj_model.trajectory import PaddleTrajectory, TrajectoryError

from sbj_driver import bring_up as steps
from sbj_driver.cia402 import DriveState, ObjectIndex, describe_error, reports_error
from sbj_driver.config import DriverConfig, EncoderSource
from sbj_driver.cycle_step import MAX_SAMPLE_TIMES, REST_SPEED_MPS, AxisState, CycleStep
from sbj_driver.errors import BringUpError, DriverConfigError
from sbj_driver.records import (
    DriverState,
    EventSink,
    FinalReport,
    JointSample,
    SampleSink,
)
from sbj_driver.units import Units

__all__ = [
    'MAX_SAMPLE_TIMES',
    'DriveController',
    'DriverState',
    'EventSink',
    'FinalReport',
    'JointSample',
    'SampleSink',
]

_STILL_SAMPLES = 3
"""Consecutive slow measurements that count as still after the drive's own stop."""


class DriveController:
    """Bring-up, per-SYNC step and supervision of the paddle drive and the pendulum encoder.

    Args:
        network: a connected canopen Network (the cycle sends SYNC on it).
        config: the driver settings.
        on_sample: receives the decimated measurements, called in the cycle thread.
        on_event: receives faults, refusals and state changes, called in the thread that
            noticed them.
        wall_clock: the clock of trajectories and stamps [s] (the ROS clock: system time).

    """

    def __init__(self, network: canopen.Network, config: DriverConfig, *,
                 on_sample: SampleSink | None = None, on_event: EventSink | None = None,
                 wall_clock: Callable[[], float] = time.time) -> None:
        self.network = network
        self.config = config
        self.units = Units(config)
        self._wall = wall_clock
        self.drive = BaseNode402(config.drive_node_id, str(config.drive_eds))
        network.add_node(self.drive)
        self.encoder: canopen.RemoteNode | None = None
        if config.encoder_source is EncoderSource.CANOPEN_ENCODER:
            self.encoder = canopen.RemoteNode(config.encoder_node_id, str(config.encoder_eds))
            network.add_node(self.encoder)
        self._boot_waits = [(node, steps.nmt_boot_waiter(node)) for node in self._nodes()]
        self.drive.emcy.add_callback(self._on_emcy)
        self.axis = AxisState(on_event)
        self.step = CycleStep(self.axis, config, self.units, drive_id=config.drive_node_id,
                              encoder_id=None if self.encoder is None
                              else config.encoder_node_id, on_sample=on_sample)
        self.answered = self.step.answered
        self._control = threading.RLock()  # one control operation (SDO, state changes) at once

    # ---- the cycle's hooks (`sbj_driver.cycle.CycleClient`; the work is the step's)

    @property
    def answer_time(self) -> float:
        """Return when the last complete answer came in [s, perf_counter]."""
        return self.step.answer_time

    def before_sync(self) -> None:
        """Clear the answer flags and send the prepared RPDO (cycle thread, before SYNC)."""
        self.step.before_sync()

    def after_sync(self, stamp_s: float, reference_s: float, dt_s: float) -> None:
        """Process the TPDOs of the SYNC sent at stamp_s; prepare the target for reference_s.

        Args:
            stamp_s: wall time the SYNC was sent [s]: the measurement time.
            reference_s: wall time the next target is to be reached at [s].
            dt_s: time from the previous target's reference time [s].

        """
        self.step.after_sync(stamp_s, reference_s, dt_s)

    def prepare(self, reference_s: float, dt_s: float) -> None:
        """Prepare the target anew for reference_s, dt_s after the last (skipped SYNCs)."""
        self.step.prepare(reference_s, dt_s)

    # ---- read-only views (any thread)

    @property
    def state(self) -> DriverState:
        """Return the controller's state."""
        return self.axis.state

    @property
    def drive_state(self) -> DriveState:
        """Return the drive's CiA 402 state from the last statusword."""
        return self.axis.drive_state

    @property
    def fault_reason(self) -> str:
        """Return why the controller is (or last was) in FAULT, '' if never."""
        return self.axis.fault_reason

    @property
    def measurement(self) -> JointSample | None:
        """Return the latest complete measurement."""
        return self.step.measured

    @property
    def limiter_stats(self) -> dict[str, int]:
        """Return the limiter's counts by reason (empty before the first enable)."""
        limiter = self.axis.limiter
        return {} if limiter is None else limiter.stats.as_dict()

    def counters(self) -> dict[str, int]:
        """Return the cycle, watchdog and fault counters."""
        return dataclasses.asdict(self.axis.counters)

    def status(self) -> dict[str, Any]:
        """Return a snapshot for diagnostics (plain values only)."""
        axis = self.axis
        measured = self.step.measured
        return {
            'state': axis.state.value,
            'drive_state': axis.drive_state.value,
            'statusword': axis.statusword,
            'fault_reason': axis.fault_reason,
            'error_code': axis.error_code,
            'last_rejection': axis.last_rejection,
            'limiter': self.limiter_stats,
            'counters': self.counters(),
            'z_p': math.nan if measured is None else measured.z_p,
            'phi': math.nan if measured is None else measured.phi,
            'setpoint_m': self.step.setpoint_m,
        }

    def sample_after(self, time_s: float) -> None:
        """Publish the first sample at or after time_s [s, wall clock] besides the decimated ones.

        Called from any thread: the list is replaced whole, never changed in place.
        """
        if math.isfinite(time_s):
            step = self.step
            step.sample_times = sorted([*step.sample_times, time_s])[-MAX_SAMPLE_TIMES:]

    def set_publish_rate(self, rate_hz: float) -> int:
        """Set the rate of the joint states [Hz]; return the cycles per sample it gives."""
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise DriverConfigError(f'publish rate {rate_hz} Hz must be positive')
        self.step.publish_every = max(1, round(self.config.cycle_rate_hz / rate_hz))
        return self.step.publish_every

    # ---- commands (any thread, non-blocking)

    def accept_trajectory(self, trajectory: PaddleTrajectory) -> str | None:
        """Queue a paddle trajectory; return None if accepted, else why it was refused.

        One that began before now but still runs is obeyed from now on (cut at now, as the
        simulator does: a late arrival is not the commander's fault); one that has ended is
        stale and refused.
        """
        if trajectory.quintic:
            # Cubic Hermite of (z, z') reproduces the planner's piecewise quadratic motions.
            trajectory = PaddleTrajectory(trajectory.start_time_s, trajectory.t,
                                          trajectory.positions, trajectory.velocities)
        now = self._wall()
        axis = self.axis
        reason: str | None = None
        if trajectory.begin_time_s < now:
            try:
                trajectory = trajectory.from_time(now)
            except TrajectoryError as err:
                reason = f'stale trajectory refused: {err}'
            else:
                axis.counters.late_trajectories += 1
        with axis.lock:
            state = axis.state
            if reason is not None:
                pass
            elif state is not DriverState.ENABLED:
                reason = self._refusal(state)
            else:
                try:
                    axis.buffer.accept(trajectory, now)
                except TrajectoryError as err:
                    reason = str(err)
            if reason is None:
                axis.counters.trajectories_accepted += 1
            else:
                self._count_rejection(reason)
        return reason

    def record_rejection(self, reason: str) -> None:
        """Count a trajectory refused before it reached the controller (it did not parse)."""
        with self.axis.lock:
            self._count_rejection(reason)

    def _count_rejection(self, reason: str) -> None:
        self.axis.counters.trajectories_rejected += 1
        self.axis.last_rejection = reason

    def _refusal(self, state: DriverState) -> str:
        if state is DriverState.FAULT:
            return (f'trajectory refused: the driver is in FAULT ({self.axis.fault_reason}); '
                    'call ~/reset_fault once the cause is gone')
        return f'trajectory refused: the drive is not enabled (driver state {state.value})'

    def _on_emcy(self, entry: EmcyError) -> None:
        # From the notifier thread: guarded, canopen drops a raising callback.
        try:
            code = int(entry.code)
            if reports_error(code):
                self.axis.error_code = code
                self.axis.emit('warn', f'EMCY from drive node {self.drive.id}: '
                                       f'{describe_error(code)}')
        except Exception as err:  # must not reach canopen
            self.axis.callback_failed('EMCY', err)

    # ---- control operations (blocking; one at a time)

    def bring_up(self) -> None:
        """Bring drive and encoder from reset to OPERATION ENABLED in CSP (needs the cycle).

        A drive that reports FAULT after the communication set-up leaves the controller in
        FAULT (see `fault_reason`) instead of raising: `reset_fault` recovers it.

        Raises:
            BringUpError: a node did not boot, an object is missing or refused, or the drive
                did not reach OPERATION ENABLED; the message names the step.

        """
        with self._control:
            self.axis.state = DriverState.BRINGING_UP
            cfg = self.config
            step = self.step
            step.pdo_active = False
            steps.reset_communication(self.drive, self._boot_waits, cfg)
            try:
                step.attach(steps.map_pdos(self.drive, self.encoder, cfg))
                steps.configure_drive_objects(self.drive, cfg, self.units)
                steps.select_csp(self.drive, cfg)
                assert step.pdos is not None  # attached above
                step.actual_counts = steps.hold_actual_position(self.drive, step.pdos)
                steps.setup_402(self.drive)
            except (SdoAbortedError, SdoCommunicationError) as err:
                raise BringUpError(f'SDO set-up of the drive (node {cfg.drive_node_id}) or the '
                                   f'encoder failed: {err}; check the EDS files against the '
                                   'devices and that both are in PRE-OPERATIONAL') from err
            for node in self._nodes():
                node.nmt.state = 'OPERATIONAL'
            step.first_answer.clear()
            step.pdo_active = True
            if not step.first_answer.wait(cfg.bringup_timeout_s):
                step.pdo_active = False
                missing = 'drive' if self.axis.counters.missing_drive else 'encoder'
                raise BringUpError(f'no synchronous TPDO from the {missing} within '
                                   f'{cfg.bringup_timeout_s} s of NMT start: check the PDO '
                                   'mapping (docs/driver.md) and that the cycle sends SYNC')
            if self.axis.drive_state.faulted:
                self._enter_fault_at_start(self._read_error_code())
                return
            self._enable('bring-up')

    def _nodes(self) -> list[canopen.RemoteNode]:
        return [self.drive] if self.encoder is None else [self.drive, self.encoder]

    def _read_error_code(self) -> int:
        try:
            code = int(self.drive.sdo[ObjectIndex.ERROR_CODE].raw)
        except (SdoAbortedError, SdoCommunicationError, KeyError):
            return self.axis.error_code
        self.axis.error_code = code
        return code

    def _enter_fault_at_start(self, code: int) -> None:
        axis = self.axis
        with axis.lock:
            axis.state = DriverState.FAULT
            axis.fault_reason = (f'drive node {self.drive.id} was in '
                                 f'{axis.drive_state.value} at start-up, error '
                                 f'{describe_error(code)}')
        axis.emit('error', f'FAULT: {axis.fault_reason}; call ~/reset_fault once the cause '
                           'is gone')

    def _enable(self, why: str) -> None:
        """Switch the drive to OPERATION ENABLED and start holding the measured position."""
        axis, step = self.axis, self.step
        try:
            self.drive.state = DriveState.OPERATION_ENABLED.value
        except (RuntimeError, ValueError) as err:  # canopen's timeout and refused transition
            raise BringUpError(f'{why}: drive node {self.drive.id} did not reach OPERATION '
                               f'ENABLED ({err}); it is in {axis.drive_state.value}, error '
                               f'{describe_error(self._read_error_code())}') from err
        # The statusword of the SYNC after the last transition; wait for a fresh measurement.
        step.first_answer.clear()
        if not step.first_answer.wait(self.config.bringup_timeout_s):
            raise BringUpError(f'{why}: no measurement after enabling drive node '
                               f'{self.drive.id}')
        counts = step.actual_counts
        assert counts is not None  # set by the first answer
        position = self.units.paddle_of(counts)
        with axis.lock:
            try:
                state = LimiterState(position, 0.0)
                if axis.limiter is None:
                    axis.limiter = PaddleLimiter(self.config.limits, state)
                else:
                    axis.limiter.reset(state)
                axis.prepared_state = None
            except UnrecoverableStateError as err:
                axis.state = DriverState.FAULT
                axis.fault_reason = (f'paddle at {position:.6f} m is outside the stroke '
                                     f'[{self.config.limits.z_min}, {self.config.limits.z_max}]'
                                     ' m')
                raise BringUpError(f'{why}: {axis.fault_reason}: check '
                                   'paddle_counts_per_meter and paddle_zero_offset_counts, or '
                                   'move the paddle into the stroke') from err
            axis.buffer.clear()
            axis.covered = False
            step.setpoint_m = position
            step.rest_cycles = 0
            axis.state = DriverState.ENABLED
        axis.emit('info', f'drive node {self.drive.id} in OPERATION ENABLED (CSP), holding '
                          f'z_p = {position:.6f} m ({why})')

    def reset_fault(self) -> tuple[bool, str]:
        """Leave FAULT: reset the drive's fault and enable it again; return (success, message)."""
        axis = self.axis
        with self._control:
            with axis.lock:
                state = axis.state
                if state is not DriverState.FAULT:
                    return False, f'not in fault (driver state {state.value}): nothing to reset'
                counters = axis.counters
                limit = self.config.watchdog_silent_cycles
                if counters.missing_drive > limit:
                    return False, (f'drive node {self.drive.id} is still silent '
                                   f'({counters.missing_drive} cycles): check the cable and '
                                   'its power, then reset again')
                if counters.missing_angle > limit:
                    return False, (f'the pendulum encoder is still silent '
                                   f'({counters.missing_angle} cycles): check it, then reset '
                                   'again')
                axis.state = DriverState.RESETTING
            reason = axis.fault_reason
            try:
                self._enable('fault reset')
            except BringUpError as err:
                with axis.lock:
                    if axis.state is DriverState.RESETTING:
                        axis.state = DriverState.FAULT
                return False, f'fault reset failed: {err}'
            axis.counters.fault_resets += 1
            axis.error_code = 0
            return True, f'fault reset ({reason}); drive enabled, holding position'

    def stop(self, timeout_s: float | None = None) -> FinalReport:
        """Brake the axis to rest within the limits, disable the drive, report how it ended."""
        axis, step = self.axis, self.step
        with self._control:
            timeout = self.config.stop_timeout_s if timeout_s is None else timeout_s
            started = time.monotonic()
            with axis.lock:
                was = axis.state
                speed = 0.0 if axis.limiter is None else abs(axis.limiter.state.velocity)
                if was is DriverState.ENABLED:
                    axis.state = DriverState.STOPPING
                    axis.buffer.clear()
                    step.rest_cycles = 0
                    step.at_rest.clear()
            at_rest = False
            braking = math.nan
            if was is DriverState.ENABLED:
                at_rest = step.at_rest.wait(timeout)
                braking = time.monotonic() - started if at_rest else math.nan
            elif was in (DriverState.FAULT, DriverState.RESETTING):
                at_rest = self._wait_still(timeout, started)
            with axis.lock:
                interrupted = was is DriverState.ENABLED and axis.state is DriverState.FAULT
                # From here the cycle holds the target on the measured position and leaves the
                # controlword to the state changes below.
                axis.state = DriverState.STOPPED
            self._disable_drive()
            # The last measurement before PRE-OPERATIONAL, where the drive stops sending TPDOs.
            # Silent as the watchdog means it: one missing answer is not silence.
            measured = step.measured
            silent = axis.counters.missing_drive > self.config.watchdog_silent_cycles
            step.pdo_active = False
            self._enter_pre_operational()
            position = math.nan if measured is None or silent else measured.z_p
            velocity = math.nan if measured is None or silent else measured.z_p_dot
            if interrupted:
                message = f'a fault interrupted the stop: {axis.fault_reason}'
            elif at_rest:
                message = f'axis at rest at z_p = {position:.6f} m'
            elif was in (DriverState.IDLE, DriverState.BRINGING_UP, DriverState.STOPPED):
                message = f'the drive was never enabled (driver state {was.value})'
            else:
                message = f'the axis did not come to rest within {timeout} s'
            return FinalReport(at_rest, position, velocity, speed, braking, str(self.drive.state),
                               was.value, message)

    def _disable_drive(self) -> None:
        """Take an enabled, answering drive to READY TO SWITCH ON (the stop's last command)."""
        # One missing answer is not a silent drive: under load a TPDO can be late for the
        # cycle just before this, and the drive must still be disabled. (Seen once: the
        # final report said OPERATION ENABLED after a SIGINT on a loaded machine; a missing
        # answer in the last cycle was the one path that skipped the disable.)
        responsive = self.axis.counters.missing_drive <= self.config.watchdog_silent_cycles
        if self.step.pdo_active and responsive \
                and self.axis.drive_state is DriveState.OPERATION_ENABLED:
            try:
                self.drive.state = DriveState.READY_TO_SWITCH_ON.value
            except (RuntimeError, ValueError) as err:  # canopen's timeout, refused transition
                self.axis.emit('warn', f'stop: could not disable the drive: {err}')

    def _enter_pre_operational(self) -> None:
        for node in self._nodes():
            try:
                node.nmt.state = 'PRE-OPERATIONAL'
            except (can.CanError, RuntimeError, OSError) as err:  # the bus may be gone already
                self.axis.emit('warn', f'stop: NMT pre-operational to node {node.id} failed: '
                                       f'{err}')

    def _wait_still(self, timeout_s: float, started: float) -> bool:
        """Wait until the measured paddle speed stays below the rest speed (drive's own stop)."""
        still = 0
        while time.monotonic() - started < timeout_s:
            measured = self.step.measured
            if self.axis.counters.missing_drive == 0 and measured is not None \
                    and abs(measured.z_p_dot) < REST_SPEED_MPS:
                still += 1
                if still >= _STILL_SAMPLES:
                    return True
            else:
                still = 0
            time.sleep(2.0 / self.config.cycle_rate_hz)
        return False
