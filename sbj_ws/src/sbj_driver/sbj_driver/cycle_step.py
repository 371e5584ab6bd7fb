"""The per-SYNC step of the drive controller: answers in, supervision, the next target out.

`CycleStep` is what the CAN cycle (`sbj_driver.cycle.CanCycle`) runs once a period, through
`DriveController`'s three hooks: `before_sync` sends the RPDO prepared in the previous period;
the TPDO callbacks (canopen's notifier thread) take the drive's and the angle's answers and set
`answered`; `after_sync` turns them into a measurement, supervises the drive and prepares the
next target; `prepare` prepares it anew after skipped SYNCs.

`AxisState` is what the step shares with the control operations of `DriveController`
(bring-up, fault reset, stop, trajectories): the controller's state, the trajectory buffer,
the limiter and the counters, under one lock.

Timing of a target. The RPDO sent just before SYNC k+1 is latched by the drive at that SYNC and
reached `csp_lead_cycles` periods later (CSP with linear interpolation over one period: 1). So
after SYNC k the step samples the active trajectory at t(k+1) + lead * T, with t(k+1) the
deadline of the next SYNC on the wall clock, passes the sample through the paddle limiter
(`sbj_model.limits`) and writes the limited position as the next target.

Watchdog. Where no trajectory covers the reference time the limiter brakes to a hold within
the limits (the planner's normal gaps do the same). Where the drive's TPDO (or the angle's)
is missing for more than `watchdog_silent_cycles` cycles in a row, the step puts the controller
in FAULT, where the controlword is quick stop and no target moves until `reset_fault`. A drive
that leaves OPERATION ENABLED on its own (fault, quick stop, disabled) also puts it in FAULT.
"""

from __future__ import annotations

import math
import threading
import time

from canopen.pdo.base import PdoMap
from sbj_model.encoder import EncoderError, VelocityEstimator
from sbj_model.limits import LimiterState, PaddleLimiter, UnrecoverableStateError
from sbj_model.trajectory import TrajectoryBuffer

from sbj_driver.bring_up import PdoHandles
from sbj_driver.cia402 import CONTROLWORD, DriveState, describe_error, state_of
from sbj_driver.config import DriverConfig
from sbj_driver.records import (
    CONTROLLER_LOGGER,
    Counters,
    DriverState,
    EventSink,
    JointSample,
    SampleSink,
)
from sbj_driver.units import Units

__all__ = ['MAX_SAMPLE_TIMES', 'REST_SPEED_MPS', 'AxisState', 'CycleStep']

logger = CONTROLLER_LOGGER

_DRIVE = 1
_ANGLE = 2
_TIMESTAMP_PLAUSIBLE_S = 1.0
"""A bus time stamp this close to the wall clock is on the wall clock's time base [s]."""
REST_SPEED_MPS = 2e-3
"""Measured paddle speed [m/s] below which the axis counts as at rest."""
_REST_CYCLES = 10
"""Consecutive at-rest cycles before the axis is reported at rest."""
_REST_TOLERANCE_M = 50e-6
"""Largest distance [m] between the held setpoint and the measured position at rest."""
MAX_SAMPLE_TIMES = 8
"""Nominal impacts whose first sample is still to come, at most (the commander schedules one)."""
_MOVING = (DriverState.ENABLED, DriverState.STOPPING)
"""The controller states in which the limiter commands the axis."""


class AxisState:
    """What the cycle step and the controller's control operations share.

    `lock` guards `state`, `buffer`, `limiter`, `covered` and `prepared_state` between the
    cycle and the callers; the other fields have one writer each or are plain counts.
    """

    def __init__(self, on_event: EventSink | None) -> None:
        self.lock = threading.Lock()
        self.state = DriverState.IDLE
        self.fault_reason = ''
        self.error_code = 0
        self.buffer = TrajectoryBuffer()
        self.limiter: PaddleLimiter | None = None
        self.covered = False
        """Whether the last target came from a trajectory (to count expirations)."""
        self.prepared_state: LimiterState | None = None
        """The limiter's state after the last SYNC's preparation: what the drive latches."""
        self.drive_state = DriveState.UNKNOWN
        self.statusword = 0
        self.last_rejection = ''
        self.counters = Counters()
        self._on_event = on_event

    def emit(self, level: str, message: str) -> None:
        """Hand an event to the sink (or the log without one); a failing sink is logged."""
        if self._on_event is None:
            log = {'info': logger.info, 'warn': logger.warning}.get(level, logger.error)
            log('%s', message)
            return
        try:
            self._on_event(level, message)
        except Exception as err:  # a sink must not stop the cycle
            logger.error('sbj_driver: event sink failed: %r (event: %s)', err, message)

    def fault(self, reason: str) -> None:
        """Enter FAULT (unless there or stopped): drop the trajectories, report the reason."""
        with self.lock:
            if self.state in (DriverState.FAULT, DriverState.STOPPED):
                return
            self.state = DriverState.FAULT
            self.fault_reason = reason
            self.buffer.clear()
            self.covered = False
        self.emit('error', f'FAULT: {reason}; no motion until ~/reset_fault')

    def callback_failed(self, what: str, err: BaseException) -> None:
        """Count and log an exception caught in a canopen callback (canopen would drop it)."""
        self.counters.callback_errors += 1
        logger.error('sbj_driver: %s callback failed: %r', what, err)


class CycleStep:
    """The per-SYNC work of the controller: measure, supervise, prepare the next target.

    Args:
        axis: the state shared with the control operations.
        config: the driver settings.
        units: counts <-> SI.
        drive_id: the drive's node id (for messages).
        encoder_id: the encoder's node id, None with the drive's auxiliary input.
        on_sample: receives the decimated measurements, in the cycle thread.

    """

    def __init__(self, axis: AxisState, config: DriverConfig, units: Units, *, drive_id: int,
                 encoder_id: int | None, on_sample: SampleSink | None) -> None:
        self.axis = axis
        self.config = config
        self.units = units
        self._drive_id = drive_id
        self._encoder_id = encoder_id
        self._on_sample = on_sample
        self.pdos: PdoHandles | None = None
        self.pdo_active = False
        """Set once the PDOs are mapped and the nodes OPERATIONAL: the RPDO goes out."""

        self.answered = threading.Event()
        self.answer_time = math.nan
        self._got = 0
        self._sync_wall = -math.inf
        self._expected = _DRIVE | _ANGLE
        self.actual_counts: int | None = None
        self._angle_counts: int | None = None

        self._phi_velocity = VelocityEstimator(config.velocity_window, 2)
        self._z_velocity = VelocityEstimator(config.paddle_velocity_window, 2)
        self._last_stamp = -math.inf
        self.measured: JointSample | None = None
        self.first_answer = threading.Event()
        """Set by every complete answer (the waits of bring-up and enable clear it first)."""
        self.setpoint_m = math.nan
        self.rest_cycles = 0
        self.at_rest = threading.Event()
        self.publish_every = config.publish_every
        self._last_published = -math.inf  # the stamp of the last decimated sample [s]
        self.sample_times: list[float] = []
        """Nominal impact times whose first sample goes out at once; replaced whole, never
        changed in place (any thread sets it)."""

    def attach(self, pdos: PdoHandles) -> None:
        """Take the PDOs mapped at bring-up and listen to their TPDOs."""
        self.pdos = pdos
        for tpdo, callback in ((pdos.drive_tpdo, self._on_drive_tpdo),
                               (pdos.angle_tpdo, self._on_angle_tpdo)):
            if callback not in tpdo.callbacks:
                tpdo.add_callback(callback)

    # ---- the cycle's hooks

    def before_sync(self) -> None:
        """Clear the answer flags and send the prepared RPDO (cycle thread, before SYNC)."""
        self._sync_wall = time.time()  # first: a TPDO handled from here on is checked against it
        self._got = 0
        self.answered.clear()
        if self.pdo_active and self.pdos is not None:
            self.pdos.rpdo.transmit()

    def after_sync(self, stamp_s: float, reference_s: float, dt_s: float) -> None:
        """Process the TPDOs of the SYNC sent at stamp_s; prepare the target for reference_s."""
        counters = self.axis.counters
        counters.cycles += 1
        try:
            self._measure(stamp_s)
            self._supervise()
            self._prepare_target(reference_s, dt_s)
            limiter = self.axis.limiter
            self.axis.prepared_state = None if limiter is None else limiter.state
        except Exception as err:  # the cycle must keep sending SYNC
            counters.cycle_errors += 1
            logger.exception('sbj_driver: cycle step failed')
            self.axis.fault(f'internal error in the cycle step: {err!r}')

    def prepare(self, reference_s: float, dt_s: float) -> None:
        """Prepare the target anew for reference_s, dt_s after the last (skipped SYNCs).

        The drive saw no target for the skipped periods: it bridged them (`csp_bridging_cycles`
        at its last velocity, then holding), and it interpolates the next target over one
        period from there. So the limiter continues from that bridged demand with one period's
        step: the targets the drive receives stay a sequence within the limits, whatever the
        stall, and the trajectory is rejoined within them.
        """
        try:
            period = self.config.period_s
            self._bridge(max(round(dt_s / period), 0), period)
            self._prepare_target(reference_s, period)
        except Exception as err:  # the cycle must keep sending SYNC
            self.axis.counters.cycle_errors += 1
            logger.exception('sbj_driver: preparing the target failed')
            self.axis.fault(f'internal error preparing the target: {err!r}')

    # ---- the steps

    def _bridge(self, skipped: int, period: float) -> None:
        # The state prepared after the last SYNC is one period past the drive's last target
        # (it was for the first skipped SYNC, never sent); the drive has bridged `skipped`
        # periods since. From that state, not the limiter's now: a second preparation (a stall
        # while sending the first) must not bridge from a target the drive never latched.
        axis = self.axis
        counters = axis.counters
        with axis.lock:
            limiter = axis.limiter
            if skipped <= 0 or limiter is None or axis.state not in _MOVING:
                return
            counters.skipped_syncs += skipped
            bridging = self.config.csp_bridging_cycles
            last = axis.prepared_state or limiter.state
            limits = limiter.limits
            position = last.position + last.velocity * period * (min(skipped, bridging) - 1)
            velocity = last.velocity
            if skipped > bridging:
                counters.stalls_beyond_bridging += 1
                velocity = 0.0
            position = min(max(position, limits.z_min), limits.z_max)
            try:
                limiter.reset(LimiterState(position, velocity))
            except UnrecoverableStateError:
                limiter.reset(LimiterState(position, 0.0))  # the drive's limit stop holds it

    def _measure(self, stamp_s: float) -> None:
        got = self._got
        axis = self.axis
        counters = axis.counters
        if got & _DRIVE:
            counters.missing_drive = 0
            axis.drive_state = state_of(axis.statusword)
        else:
            counters.missing_drive += 1
        if got & _ANGLE:
            counters.missing_angle = 0
        else:
            counters.missing_angle += 1
        if got != self._expected or self.actual_counts is None or self._angle_counts is None:
            return
        counters.complete_answers += 1
        self.first_answer.set()
        z_p = self.units.paddle_of(self.actual_counts)
        phi = self.units.angle_of(self._angle_counts)
        if not stamp_s > self._last_stamp:
            # The wall clock stepped back: the fits and the decimation restart.
            self._phi_velocity.reset()
            self._z_velocity.reset()
            self._last_published = -math.inf
            counters.estimator_resets += 1
        self._last_stamp = stamp_s
        try:
            phi_dot = self._phi_velocity.update(stamp_s, phi)
            z_dot = self._z_velocity.update(stamp_s, z_p)
        except EncoderError:
            self._phi_velocity.reset()
            self._z_velocity.reset()
            counters.estimator_resets += 1
            return
        sample = JointSample(stamp_s, phi, phi_dot, z_p, z_dot)
        self.measured = sample
        self._hand_out(sample)

    def _hand_out(self, sample: JointSample) -> None:
        stamp_s = sample.stamp_s
        sample_times = self.sample_times
        due = bool(sample_times) and stamp_s >= sample_times[0]
        if due:
            # The first sample after a nominal impact goes out at once: the deviation there
            # waits for it (sbj_planner.deviation), so it need not wait for the decimation.
            self.sample_times = [t for t in sample_times if t > stamp_s]
        # Decimated by time, not by counting answers: a SYNC without a complete answer (or
        # one the cycle skipped) must not stretch the publish period (the next answer goes).
        period = self.publish_every * self.config.period_s
        decimated = not stamp_s - self._last_published < period - 0.5 * self.config.period_s
        if decimated:
            self._last_published = stamp_s
        if self._on_sample is not None and (due or decimated):
            try:
                self._on_sample(sample)
            except Exception as err:  # the sink is the host's: it must not stop the cycle
                self.axis.counters.callback_errors += 1
                logger.error('sbj_driver: sample sink failed: %r', err)

    def _supervise(self) -> None:
        axis = self.axis
        if axis.state not in _MOVING:
            return
        counters = axis.counters
        limit = self.config.watchdog_silent_cycles
        if counters.missing_drive > limit:
            counters.drive_silent_faults += 1
            axis.fault(f'drive node {self._drive_id} silent for {counters.missing_drive} cycles '
                       f'(watchdog_silent_cycles={limit}): quick stop sent')
        elif counters.missing_angle > limit:
            counters.encoder_silent_faults += 1
            source = ('drive auxiliary encoder' if self._encoder_id is None
                      else f'encoder node {self._encoder_id}')
            axis.fault(f'{source} silent for {counters.missing_angle} cycles '
                       f'(watchdog_silent_cycles={limit}): quick stop sent')
        elif axis.drive_state is not DriveState.OPERATION_ENABLED and counters.missing_drive == 0:
            counters.drive_faults += 1
            axis.fault(f'drive left OPERATION ENABLED: now {axis.drive_state.value} '
                       f'(statusword 0x{axis.statusword:04X}, last error '
                       f'{describe_error(axis.error_code)})')

    def _prepare_target(self, reference_s: float, dt_s: float) -> None:
        pdos = self.pdos
        if not self.pdo_active or pdos is None:
            return
        axis = self.axis
        with axis.lock:
            state = axis.state
            limiter = axis.limiter
            if state in _MOVING and limiter is not None:
                setpoint = axis.buffer.sample(reference_s) if state is DriverState.ENABLED \
                    else None
                if setpoint is None:
                    if axis.covered:
                        axis.counters.trajectory_expirations += 1
                    axis.covered = False
                    if state is DriverState.ENABLED:
                        axis.counters.no_trajectory_cycles += 1
                    limited = limiter.step(None, dt_s)
                else:
                    axis.covered = True
                    limited = limiter.step(setpoint.position, dt_s, setpoint.velocity)
                self.setpoint_m = limited.position
                pdos.target.raw = self.units.counts_of(limited.position)
                pdos.controlword.raw = CONTROLWORD['enable_operation']
                self._track_rest(limited.velocity)
                return
        # Not moving: hold the target on the measured position (no jump when enabled).
        if self.actual_counts is not None:
            pdos.target.raw = self.actual_counts
        if state is DriverState.FAULT:
            pdos.controlword.raw = CONTROLWORD['quick_stop']

    def _track_rest(self, setpoint_velocity: float) -> None:
        measured = self.measured
        if (setpoint_velocity == 0.0 and measured is not None
                and abs(measured.z_p_dot) < REST_SPEED_MPS
                and abs(measured.z_p - self.setpoint_m) < _REST_TOLERANCE_M):
            self.rest_cycles += 1
            if self.rest_cycles >= _REST_CYCLES:
                self.at_rest.set()
        else:
            self.rest_cycles = 0
            self.at_rest.clear()

    # ---- callbacks from the notifier thread (guarded: canopen drops raising callbacks)

    def _stale(self, pdo_map: PdoMap) -> bool:
        # A TPDO sent before this cycle's SYNC answers an earlier one that came too late for
        # its cycle: taken for this SYNC it would be stamped a period or more off, which
        # spoils the velocity fits. Bus time stamps are wall clock on socketcan and the
        # virtual bus; an interface with another time base (far from it) is not checked.
        stamp = pdo_map.timestamp
        sync_wall = self._sync_wall
        if stamp is None or not abs(stamp - sync_wall) < _TIMESTAMP_PLAUSIBLE_S:
            return False
        if stamp < sync_wall:
            self.axis.counters.stale_answers += 1
            return True
        return False

    def _on_drive_tpdo(self, pdo_map: PdoMap) -> None:
        try:
            pdos = self.pdos
            if pdos is None or self._stale(pdo_map):
                return
            self.axis.statusword = int(pdos.statusword.raw)
            self.actual_counts = int(pdos.position.raw)
            self._mark(_DRIVE)
        except Exception as err:  # must not reach canopen
            self.axis.callback_failed('drive TPDO', err)

    def _on_angle_tpdo(self, pdo_map: PdoMap) -> None:
        try:
            pdos = self.pdos
            if pdos is None or self._stale(pdo_map):
                return
            self._angle_counts = int(pdos.angle.raw)
            self._mark(_ANGLE)
        except Exception as err:  # must not reach canopen
            self.axis.callback_failed('angle TPDO', err)

    def _mark(self, bit: int) -> None:
        self._got |= bit
        if self._got == self._expected:
            self.answer_time = time.perf_counter()
            self.answered.set()
