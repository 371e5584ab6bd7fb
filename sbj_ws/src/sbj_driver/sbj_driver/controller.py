"""The drive controller: bring-up, one step per SYNC, watchdog, faults and the stop on shutdown.

`DriveController` owns the drive (canopen `BaseNode402`) and the pendulum encoder
(`RemoteNode`) on a canopen `Network`; it imports neither rclpy nor message types. Two kinds of
callers use it:

* the CAN cycle (`sbj_driver.cycle.CanCycle`), once a period and in its own thread:
  `before_sync` sends the RPDO prepared in the previous period, the cycle sends the SYNC and
  waits on `answered` for the TPDOs of that SYNC, then `after_sync` turns them into a
  measurement and prepares the next target;
* a control thread: `bring_up`, `reset_fault`, `stop` block on SDO transfers and on state
  changes of the drive (which need the cycle running), `accept_trajectory` does not.

Timing of a target. The RPDO sent just before SYNC k+1 is latched by the drive at that SYNC and
reached `csp_lead_cycles` periods later (CSP with linear interpolation over one period: 1). So
after SYNC k the controller samples the active trajectory at t(k+1) + lead * T, with t(k+1)
the deadline of the next SYNC on the wall clock, passes the sample through the paddle limiter
(`sbj_model.limits`) and writes the limited position as the next target. Trajectories are
sampled by cubic Hermite of (z, z'): the planner's motions are piecewise quadratic with
accelerations that jump at the knots, which quintic interpolation with the knot
accelerations would not reproduce (sbj_model.trajectory).

Watchdog. Where no trajectory covers the reference time the limiter brakes to a hold within
the limits (the planner's normal gaps do the same). Where the drive's TPDO (or the angle's)
is missing for more than `watchdog_silent_cycles` cycles in a row, the controller commands a
quick stop and enters FAULT: no target moves until `reset_fault`. A drive that leaves
OPERATION ENABLED on its own (fault, quick stop, disabled) also puts the controller in FAULT.
"""

from __future__ import annotations

from collections.abc import Callable
import dataclasses
import enum
import logging
import math
import threading
import time
from typing import Any

import canopen
from canopen.profiles.p402 import BaseNode402
from canopen.sdo import SdoAbortedError, SdoCommunicationError
from sbj_model.encoder import EncoderError, VelocityEstimator
from sbj_model.limits import LimiterState, PaddleLimiter, UnrecoverableStateError
from sbj_model.trajectory import PaddleTrajectory, TrajectoryBuffer, TrajectoryError

from sbj_driver.cia402 import (
    CONTROLWORD,
    MODE_CSP,
    SUPPORTED_MODE_CSP,
    DriveState,
    describe_error,
    state_of,
)
from sbj_driver.config import DriverConfig, EncoderSource
from sbj_driver.errors import BringUpError
from sbj_driver.units import Units

__all__ = [
    'DriveController',
    'DriverState',
    'EventSink',
    'FinalReport',
    'JointSample',
    'SampleSink',
]

logger = logging.getLogger(__name__)

_DRIVE = 1
_ANGLE = 2
_TIMESTAMP_PLAUSIBLE_S = 1.0
"""A bus time stamp this close to the wall clock is on the wall clock's time base [s]."""
_REST_SPEED_MPS = 2e-3
"""Measured paddle speed [m/s] below which the axis counts as at rest."""
_REST_CYCLES = 10
"""Consecutive at-rest cycles before the axis is reported at rest."""
_REST_TOLERANCE_M = 50e-6
#: Nominal impacts whose first sample is still to come, at most (the commander schedules one).
MAX_SAMPLE_TIMES = 8
"""Largest distance [m] between the held setpoint and the measured position at rest."""

EventSink = Callable[[str, str], None]
"""Receives (level, message) with level 'info', 'warn' or 'error'."""


class DriverState(enum.Enum):
    """What the controller does with the axis."""

    IDLE = 'idle'
    BRINGING_UP = 'bringing_up'
    ENABLED = 'enabled'
    FAULT = 'fault'
    RESETTING = 'resetting'
    STOPPING = 'stopping'
    STOPPED = 'stopped'


@dataclasses.dataclass(frozen=True)
class JointSample:
    """One measurement: SYNC time [s, wall clock], phi [rad], phi' [rad/s], z_p [m], z_p' [m/s]."""

    stamp_s: float
    phi: float
    phi_dot: float
    z_p: float
    z_p_dot: float


SampleSink = Callable[[JointSample], None]


@dataclasses.dataclass(frozen=True)
class FinalReport:
    """How the axis was left on shutdown.

    Attributes:
        at_rest: the axis was measured at rest before the drive was disabled.
        position_m: last measured paddle position [m] (nan if the drive was silent).
        velocity_mps: last estimated paddle velocity [m/s].
        speed_at_request_mps: commanded paddle speed when the stop was requested [m/s].
        braking_s: from the stop request to rest [s] (nan if not at rest).
        drive_state: the drive's CiA 402 state at the end.
        driver_state: the controller's state when the stop was requested.
        message: one line for the log.

    """

    at_rest: bool
    position_m: float
    velocity_mps: float
    speed_at_request_mps: float
    braking_s: float
    drive_state: str
    driver_state: str
    message: str

    def as_dict(self) -> dict[str, Any]:
        """Return the report as a JSON-friendly mapping."""
        return dataclasses.asdict(self)


@dataclasses.dataclass
class _Counters:
    cycles: int = 0
    complete_answers: int = 0
    missing_drive: int = 0
    missing_angle: int = 0
    no_trajectory_cycles: int = 0
    trajectory_expirations: int = 0
    trajectories_accepted: int = 0
    trajectories_rejected: int = 0
    late_trajectories: int = 0
    drive_silent_faults: int = 0
    encoder_silent_faults: int = 0
    drive_faults: int = 0
    fault_resets: int = 0
    callback_errors: int = 0
    cycle_errors: int = 0
    estimator_resets: int = 0
    skipped_syncs: int = 0
    stale_answers: int = 0
    stalls_beyond_bridging: int = 0


def _nmt_boot_waiter(node: canopen.RemoteNode) -> threading.Event:
    """Return an event set on every boot-up (heartbeat state 0) of the node."""
    event = threading.Event()

    def on_heartbeat(state: int) -> None:
        if state == 0:
            event.set()

    node.nmt.add_heartbeat_callback(on_heartbeat)
    return event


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
        self._on_sample = on_sample
        self._on_event = on_event
        self._wall = wall_clock
        self.drive = BaseNode402(config.drive_node_id, str(config.drive_eds))
        network.add_node(self.drive)
        self.encoder: canopen.RemoteNode | None = None
        if config.encoder_source is EncoderSource.CANOPEN_ENCODER:
            self.encoder = canopen.RemoteNode(config.encoder_node_id, str(config.encoder_eds))
            network.add_node(self.encoder)
        self._boot_events = {self.drive.id: _nmt_boot_waiter(self.drive)}
        if self.encoder is not None:
            self._boot_events[self.encoder.id] = _nmt_boot_waiter(self.encoder)
        self.drive.emcy.add_callback(self._on_emcy)

        self.answered = threading.Event()
        self.answer_time = math.nan
        self._got = 0
        self._sync_wall = -math.inf
        self._prepared_state: LimiterState | None = None
        self._expected = _DRIVE | _ANGLE
        self._statusword = 0
        self._actual_counts: int | None = None
        self._angle_counts: int | None = None
        self._rpdo: Any = None
        self._cw_var: Any = None
        self._target_var: Any = None
        self._sw_var: Any = None
        self._pos_var: Any = None
        self._angle_var: Any = None
        self._pdo_active = False

        self._lock = threading.Lock()  # state, buffer, limiter: cycle <-> callers
        self._control = threading.RLock()  # one control operation (SDO, state changes) at once
        self._state = DriverState.IDLE
        self._fault_reason = ''
        self._error_code = 0
        self._buffer = TrajectoryBuffer()
        self._limiter: PaddleLimiter | None = None
        self._covered = False
        self._last_rejection = ''
        self._drive_state = DriveState.UNKNOWN
        self._counters = _Counters()
        self._phi_velocity = VelocityEstimator(config.velocity_window, 2)
        self._z_velocity = VelocityEstimator(config.paddle_velocity_window, 2)
        self._last_stamp = -math.inf
        self._measured: JointSample | None = None
        self._setpoint_m = math.nan
        self._rest_cycles = 0
        self._at_rest = threading.Event()
        self._first_answer = threading.Event()
        self._publish_every = config.publish_every
        self._last_published = -math.inf  # the stamp of the last decimated sample [s]
        self._sample_times: list[float] = []

    # ---- read-only views (any thread)

    @property
    def state(self) -> DriverState:
        """Return the controller's state."""
        return self._state

    @property
    def drive_state(self) -> DriveState:
        """Return the drive's CiA 402 state from the last statusword."""
        return self._drive_state

    @property
    def fault_reason(self) -> str:
        """Return why the controller is (or last was) in FAULT, '' if never."""
        return self._fault_reason

    @property
    def measurement(self) -> JointSample | None:
        """Return the latest complete measurement."""
        return self._measured

    @property
    def limiter_stats(self) -> dict[str, int]:
        """Return the limiter's counts by reason (empty before the first enable)."""
        return {} if self._limiter is None else self._limiter.stats.as_dict()

    def counters(self) -> dict[str, int]:
        """Return the cycle, watchdog and fault counters."""
        return dataclasses.asdict(self._counters)

    def status(self) -> dict[str, Any]:
        """Return a snapshot for diagnostics (plain values only)."""
        measured = self._measured
        return {
            'state': self._state.value,
            'drive_state': self._drive_state.value,
            'statusword': self._statusword,
            'fault_reason': self._fault_reason,
            'error_code': self._error_code,
            'last_rejection': self._last_rejection,
            'limiter': self.limiter_stats,
            'counters': self.counters(),
            'z_p': math.nan if measured is None else measured.z_p,
            'phi': math.nan if measured is None else measured.phi,
            'setpoint_m': self._setpoint_m,
        }

    def sample_after(self, time_s: float) -> None:
        """Publish the first sample at or after time_s [s, wall clock] besides the decimated ones.

        Called from any thread: the list is replaced whole, never changed in place.
        """
        if math.isfinite(time_s):
            self._sample_times = sorted([*self._sample_times, time_s])[-MAX_SAMPLE_TIMES:]

    def set_publish_rate(self, rate_hz: float) -> int:
        """Set the rate of the joint states [Hz]; return the cycles per sample it gives."""
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f'publish rate {rate_hz} Hz must be positive')
        self._publish_every = max(1, round(self.config.cycle_rate_hz / rate_hz))
        return self._publish_every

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
        reason: str | None = None
        if trajectory.begin_time_s < now:
            try:
                trajectory = trajectory.from_time(now)
            except TrajectoryError as err:
                reason = f'stale trajectory refused: {err}'
            else:
                self._counters.late_trajectories += 1
        with self._lock:
            state = self._state
            if reason is not None:
                pass
            elif state is not DriverState.ENABLED:
                reason = self._refusal(state)
            else:
                try:
                    self._buffer.accept(trajectory, now)
                except TrajectoryError as err:
                    reason = str(err)
            if reason is None:
                self._counters.trajectories_accepted += 1
            else:
                self._count_rejection(reason)
        return reason

    def record_rejection(self, reason: str) -> None:
        """Count a trajectory refused before it reached the controller (it did not parse)."""
        with self._lock:
            self._count_rejection(reason)

    def _count_rejection(self, reason: str) -> None:
        self._counters.trajectories_rejected += 1
        self._last_rejection = reason

    def _refusal(self, state: DriverState) -> str:
        if state is DriverState.FAULT:
            return (f'trajectory refused: the driver is in FAULT ({self._fault_reason}); call '
                    '~/reset_fault once the cause is gone')
        return f'trajectory refused: the drive is not enabled (driver state {state.value})'

    # ---- callbacks from the notifier thread (guarded: canopen drops raising callbacks)

    def _stale(self, pdo_map: Any) -> bool:
        # A TPDO sent before this cycle's SYNC answers an earlier one that came too late for
        # its cycle: taken for this SYNC it would be stamped a period or more off, which
        # spoils the velocity fits. Bus time stamps are wall clock on socketcan and the
        # virtual bus; an interface with another time base (far from it) is not checked.
        stamp = pdo_map.timestamp
        sync_wall = self._sync_wall
        if stamp is None or not abs(stamp - sync_wall) < _TIMESTAMP_PLAUSIBLE_S:
            return False
        if stamp < sync_wall:
            self._counters.stale_answers += 1
            return True
        return False

    def _on_drive_tpdo(self, pdo_map: Any) -> None:
        try:
            if self._stale(pdo_map):
                return
            self._statusword = self._sw_var.raw
            self._actual_counts = self._pos_var.raw
            self._mark(_DRIVE)
        except Exception as err:  # must not reach canopen
            self._callback_failed('drive TPDO', err)

    def _on_angle_tpdo(self, pdo_map: Any) -> None:
        try:
            if self._stale(pdo_map):
                return
            self._angle_counts = self._angle_var.raw
            self._mark(_ANGLE)
        except Exception as err:
            self._callback_failed('angle TPDO', err)

    def _mark(self, bit: int) -> None:
        self._got |= bit
        if self._got == self._expected:
            self.answer_time = time.perf_counter()
            self.answered.set()

    def _on_emcy(self, entry: Any) -> None:
        try:
            code = int(entry.code)
            if code & 0xFF00:
                self._error_code = code
                self._emit('warn', f'EMCY from drive node {self.drive.id}: '
                                   f'{describe_error(code)}')
        except Exception as err:
            self._callback_failed('EMCY', err)

    def _callback_failed(self, what: str, err: BaseException) -> None:
        self._counters.callback_errors += 1
        logger.error('sbj_driver: %s callback failed: %r', what, err)

    def _emit(self, level: str, message: str) -> None:
        if self._on_event is None:
            log = {'info': logger.info, 'warn': logger.warning}.get(level, logger.error)
            log('%s', message)
            return
        try:
            self._on_event(level, message)
        except Exception as err:  # a sink must not stop the cycle
            logger.error('sbj_driver: event sink failed: %r (event: %s)', err, message)

    # ---- the cycle side

    def before_sync(self) -> None:
        """Clear the answer flags and send the prepared RPDO (cycle thread, before SYNC)."""
        self._sync_wall = time.time()  # first: a TPDO handled from here on is checked against it
        self._got = 0
        self.answered.clear()
        if self._pdo_active:
            self._rpdo.transmit()

    def after_sync(self, stamp_s: float, reference_s: float, dt_s: float) -> None:
        """Process the TPDOs of the SYNC sent at stamp_s; prepare the target for reference_s.

        Args:
            stamp_s: wall time the SYNC was sent [s]: the measurement time.
            reference_s: wall time the next target is to be reached at [s].
            dt_s: time from the previous target's reference time [s].

        """
        counters = self._counters
        counters.cycles += 1
        try:
            self._measure(stamp_s)
            self._supervise()
            self._prepare_target(reference_s, dt_s)
            limiter = self._limiter
            self._prepared_state = None if limiter is None else limiter.state
        except Exception as err:  # the cycle must keep sending SYNC
            counters.cycle_errors += 1
            logger.exception('sbj_driver: cycle step failed')
            self._fault(f'internal error in the cycle step: {err!r}')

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
            self._counters.cycle_errors += 1
            logger.exception('sbj_driver: preparing the target failed')
            self._fault(f'internal error preparing the target: {err!r}')

    def _bridge(self, skipped: int, period: float) -> None:
        # The state prepared after the last SYNC is one period past the drive's last target
        # (it was for the first skipped SYNC, never sent); the drive has bridged `skipped`
        # periods since. From that state, not the limiter's now: a second preparation (a stall
        # while sending the first) must not bridge from a target the drive never latched.
        counters = self._counters
        with self._lock:
            limiter = self._limiter
            if (skipped <= 0 or limiter is None
                    or self._state not in (DriverState.ENABLED, DriverState.STOPPING)):
                return
            counters.skipped_syncs += skipped
            bridging = self.config.csp_bridging_cycles
            last = self._prepared_state or limiter.state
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
        counters = self._counters
        if got & _DRIVE:
            counters.missing_drive = 0
            self._drive_state = state_of(self._statusword)
        else:
            counters.missing_drive += 1
        if got & _ANGLE:
            counters.missing_angle = 0
        else:
            counters.missing_angle += 1
        if got != self._expected or self._actual_counts is None or self._angle_counts is None:
            return
        counters.complete_answers += 1
        self._first_answer.set()
        z_p = self.units.paddle_of(self._actual_counts)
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
        self._measured = sample
        sample_times = self._sample_times
        due = bool(sample_times) and stamp_s >= sample_times[0]
        if due:
            # The first sample after a nominal impact goes out at once: the deviation there
            # waits for it (sbj_planner.deviation), so it need not wait for the decimation.
            self._sample_times = [t for t in sample_times if t > stamp_s]
        # Decimated by time, not by counting answers: a SYNC without a complete answer (or
        # one the cycle skipped) must not stretch the publish period (the next answer goes).
        period = self._publish_every * self.config.period_s
        decimated = not stamp_s - self._last_published < period - 0.5 * self.config.period_s
        if decimated:
            self._last_published = stamp_s
        if self._on_sample is not None and (due or decimated):
            try:
                self._on_sample(sample)
            except Exception as err:
                counters.callback_errors += 1
                logger.error('sbj_driver: sample sink failed: %r', err)

    def _supervise(self) -> None:
        state = self._state
        if state not in (DriverState.ENABLED, DriverState.STOPPING):
            return
        counters = self._counters
        limit = self.config.watchdog_silent_cycles
        if counters.missing_drive > limit:
            counters.drive_silent_faults += 1
            self._fault(f'drive node {self.drive.id} silent for {counters.missing_drive} cycles '
                        f'(watchdog_silent_cycles={limit}): quick stop sent')
        elif counters.missing_angle > limit:
            counters.encoder_silent_faults += 1
            source = ('drive auxiliary encoder' if self.encoder is None
                      else f'encoder node {self.encoder.id}')
            self._fault(f'{source} silent for {counters.missing_angle} cycles '
                        f'(watchdog_silent_cycles={limit}): quick stop sent')
        elif self._drive_state is not DriveState.OPERATION_ENABLED and counters.missing_drive == 0:
            counters.drive_faults += 1
            self._fault(f'drive left OPERATION ENABLED: now {self._drive_state.value} '
                        f'(statusword 0x{self._statusword:04X}, last error '
                        f'{describe_error(self._error_code)})')

    def _fault(self, reason: str) -> None:
        with self._lock:
            if self._state in (DriverState.FAULT, DriverState.STOPPED):
                return
            self._state = DriverState.FAULT
            self._fault_reason = reason
            self._buffer.clear()
            self._covered = False
        self._emit('error', f'FAULT: {reason}; no motion until ~/reset_fault')

    def _prepare_target(self, reference_s: float, dt_s: float) -> None:
        if not self._pdo_active:
            return
        with self._lock:
            state = self._state
            limiter = self._limiter
            if state in (DriverState.ENABLED, DriverState.STOPPING) and limiter is not None:
                setpoint = self._buffer.sample(reference_s) if state is DriverState.ENABLED \
                    else None
                if setpoint is None:
                    if self._covered:
                        self._counters.trajectory_expirations += 1
                    self._covered = False
                    if state is DriverState.ENABLED:
                        self._counters.no_trajectory_cycles += 1
                    limited = limiter.step(None, dt_s)
                else:
                    self._covered = True
                    limited = limiter.step(setpoint.position, dt_s, setpoint.velocity)
                self._setpoint_m = limited.position
                self._target_var.raw = self.units.counts_of(limited.position)
                self._cw_var.raw = CONTROLWORD['enable_operation']
                self._track_rest(limited.velocity)
                return
        # Not moving: hold the target on the measured position (no jump when enabled).
        if self._actual_counts is not None:
            self._target_var.raw = self._actual_counts
        if state is DriverState.FAULT:
            self._cw_var.raw = CONTROLWORD['quick_stop']

    def _track_rest(self, setpoint_velocity: float) -> None:
        measured = self._measured
        if (setpoint_velocity == 0.0 and measured is not None
                and abs(measured.z_p_dot) < _REST_SPEED_MPS
                and abs(measured.z_p - self._setpoint_m) < _REST_TOLERANCE_M):
            self._rest_cycles += 1
            if self._rest_cycles >= _REST_CYCLES:
                self._at_rest.set()
        else:
            self._rest_cycles = 0
            self._at_rest.clear()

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
            self._state = DriverState.BRINGING_UP
            cfg = self.config
            self._pdo_active = False
            self._reset_communication()
            try:
                self._configure_drive_pdos()
                self._configure_encoder_pdos()
                self._configure_drive_objects()
                self._select_csp()
                self._hold_actual_position()
                self._setup_402()
            except (SdoAbortedError, SdoCommunicationError) as err:
                raise BringUpError(f'SDO set-up of the drive (node {cfg.drive_node_id}) or the '
                                   f'encoder failed: {err}; check the EDS files against the '
                                   'devices and that both are in PRE-OPERATIONAL') from err
            for node in self._nodes():
                node.nmt.state = 'OPERATIONAL'
            self._first_answer.clear()
            self._pdo_active = True
            if not self._first_answer.wait(cfg.bringup_timeout_s):
                self._pdo_active = False
                counters = self._counters
                missing = 'drive' if counters.missing_drive else 'encoder'
                raise BringUpError(f'no synchronous TPDO from the {missing} within '
                                   f'{cfg.bringup_timeout_s} s of NMT start: check the PDO '
                                   'mapping (docs/driver.md) and that the cycle sends SYNC')
            if self._drive_state.faulted:
                code = self._read_error_code()
                self._enter_fault_at_start(code)
                return
            self._enable('bring-up')

    def _nodes(self) -> list[canopen.RemoteNode]:
        return [self.drive] if self.encoder is None else [self.drive, self.encoder]

    def _reset_communication(self) -> None:
        timeout = self.config.bringup_timeout_s
        for event in self._boot_events.values():
            event.clear()
        for node in self._nodes():
            node.nmt.state = 'RESET COMMUNICATION'
        for node in self._nodes():
            if not self._boot_events[node.id].wait(timeout):
                role = 'drive' if node is self.drive else 'encoder'
                option = 'drive_node_id' if node is self.drive else 'encoder_node_id'
                raise BringUpError(f'{role} node {node.id} sent no boot-up within {timeout} s '
                                   f'of NMT reset communication: check that it is powered, on '
                                   f'can_channel={self.config.can.channel!r} and has node id '
                                   f'{node.id} ({option})')

    def _map(self, node: canopen.RemoteNode, pdo_map: Any,
             entries: tuple[tuple[int, int], ...], *, enabled: bool) -> None:
        pdo_map.read(from_od=True)
        pdo_map.clear()
        for index, subindex in entries:
            if pdo_map.add_variable(index, subindex) is None:
                raise BringUpError(f'object 0x{index:04X}:{subindex} is not in the EDS of node '
                                   f'{node.id}; use an EDS that has it (docs/driver.md)')
        pdo_map.trans_type = 1  # synchronous: sent on every SYNC, applied at the next
        pdo_map.enabled = enabled
        pdo_map.save()

    def _configure_drive_pdos(self) -> None:
        drive = self.drive
        aux = self.config.encoder_source is EncoderSource.DRIVE_AUX
        for number in list(drive.rpdo.map)[1:]:
            self._map(drive, drive.rpdo[number], (), enabled=False)
        for number in list(drive.tpdo.map)[2:]:
            self._map(drive, drive.tpdo[number], (), enabled=False)
        self._map(drive, drive.rpdo[1], ((0x6040, 0), (0x607A, 0)), enabled=True)
        self._map(drive, drive.tpdo[1], ((0x6041, 0), (0x6064, 0)), enabled=True)
        self._map(drive, drive.tpdo[2], ((self.config.drive_aux_object, 0),) if aux else (),
                  enabled=aux)
        self._rpdo = drive.rpdo[1]
        self._cw_var = self._rpdo[0x6040]
        self._target_var = self._rpdo[0x607A]
        tpdo = drive.tpdo[1]
        self._sw_var = tpdo[0x6041]
        self._pos_var = tpdo[0x6064]
        if self._on_drive_tpdo not in tpdo.callbacks:
            tpdo.add_callback(self._on_drive_tpdo)
        if aux:
            angle_pdo = drive.tpdo[2]
            self._angle_var = angle_pdo[self.config.drive_aux_object]
            if self._on_angle_tpdo not in angle_pdo.callbacks:
                angle_pdo.add_callback(self._on_angle_tpdo)

    def _configure_encoder_pdos(self) -> None:
        encoder = self.encoder
        if encoder is None:
            return
        for number in list(encoder.tpdo.map)[1:]:
            self._map(encoder, encoder.tpdo[number], (), enabled=False)
        self._map(encoder, encoder.tpdo[1], ((0x6004, 0),), enabled=True)
        if 0x6200 in encoder.object_dictionary:
            encoder.sdo[0x6200].raw = 0  # no cyclic timer: only the synchronous TPDO
        tpdo = encoder.tpdo[1]
        self._angle_var = tpdo[0x6004]
        if self._on_angle_tpdo not in tpdo.callbacks:
            tpdo.add_callback(self._on_angle_tpdo)

    def _configure_drive_objects(self) -> None:
        """Write the cycle period, the stroke and the quick stop ramp the drive supports."""
        cfg = self.config
        od = self.drive.object_dictionary
        sdo = self.drive.sdo
        period_us = round(1e6 / cfg.cycle_rate_hz)
        if 0x1006 in od:
            sdo[0x1006].raw = period_us
        if 0x60C2 in od:
            value, index = (period_us // 1000, -3) if period_us % 1000 == 0 \
                else (period_us // 100, -4)
            sdo[0x60C2][1].raw = value
            sdo[0x60C2][2].raw = index
        if 0x607D in od:
            sdo[0x607D][1].raw = self.units.counts_of(cfg.limits.z_min)
            sdo[0x607D][2].raw = self.units.counts_of(cfg.limits.z_max)
        if 0x6085 in od:
            sdo[0x6085].raw = round(cfg.limits.a_max * cfg.paddle_counts_per_meter)
        if 0x605A in od:
            sdo[0x605A].raw = 2  # quick stop: brake on the quick stop ramp, then disable

    def _select_csp(self) -> None:
        drive = self.drive
        if 0x6502 not in drive.object_dictionary:
            raise BringUpError(f'the EDS of drive node {drive.id} has no 0x6502 (supported '
                               'drive modes), which canopen needs: add it to the EDS')
        supported = drive.sdo[0x6502].raw
        if not supported & SUPPORTED_MODE_CSP:
            raise BringUpError(f'drive node {drive.id} does not support Cyclic Synchronous '
                               f'Position (0x6502 = 0x{supported:08X}, bit 7 clear)')
        drive.sdo[0x6060].raw = MODE_CSP
        deadline = time.monotonic() + self.config.bringup_timeout_s
        while (mode := drive.sdo[0x6061].raw) != MODE_CSP:
            if time.monotonic() > deadline:
                raise BringUpError(f'drive node {drive.id} did not switch to Cyclic Synchronous '
                                   f'Position: 0x6061 reads {mode} after '
                                   f'{self.config.bringup_timeout_s} s')
            time.sleep(0.002)

    def _setup_402(self) -> None:
        """Let BaseNode402 find the statusword TPDO and the controlword RPDO.

        Its warnings about modes of operation not being in a PDO are expected: the mode is set
        once by SDO (`_select_csp`), so they are silenced for this call.
        """
        p402_logger = logging.getLogger('canopen.profiles.p402')
        level = p402_logger.level
        p402_logger.setLevel(logging.ERROR)
        try:
            self.drive.setup_402_state_machine(read_pdos=False)
        finally:
            p402_logger.setLevel(level)

    def _hold_actual_position(self) -> None:
        actual = int(self.drive.sdo[0x6064].raw)
        self._actual_counts = actual
        self.drive.sdo[0x607A].raw = actual
        self._target_var.raw = actual
        self._cw_var.raw = CONTROLWORD['disable_voltage']

    def _read_error_code(self) -> int:
        try:
            code = int(self.drive.sdo[0x603F].raw)
        except (SdoAbortedError, SdoCommunicationError, KeyError):
            return self._error_code
        self._error_code = code
        return code

    def _enter_fault_at_start(self, code: int) -> None:
        with self._lock:
            self._state = DriverState.FAULT
            self._fault_reason = (f'drive node {self.drive.id} was in '
                                  f'{self._drive_state.value} at start-up, error '
                                  f'{describe_error(code)}')
        self._emit('error', f'FAULT: {self._fault_reason}; call ~/reset_fault once the cause '
                            'is gone')

    def _enable(self, why: str) -> None:
        """Switch the drive to OPERATION ENABLED and start holding the measured position."""
        try:
            self.drive.state = DriveState.OPERATION_ENABLED.value
        except (RuntimeError, ValueError) as err:
            raise BringUpError(f'{why}: drive node {self.drive.id} did not reach OPERATION '
                               f'ENABLED ({err}); it is in {self._drive_state.value}, error '
                               f'{describe_error(self._read_error_code())}') from err
        # The statusword of the SYNC after the last transition; wait for a fresh measurement.
        self._first_answer.clear()
        if not self._first_answer.wait(self.config.bringup_timeout_s):
            raise BringUpError(f'{why}: no measurement after enabling drive node '
                               f'{self.drive.id}')
        counts = self._actual_counts
        assert counts is not None  # set by the first answer
        position = self.units.paddle_of(counts)
        with self._lock:
            try:
                state = LimiterState(position, 0.0)
                if self._limiter is None:
                    self._limiter = PaddleLimiter(self.config.limits, state)
                else:
                    self._limiter.reset(state)
                self._prepared_state = None
            except UnrecoverableStateError as err:
                self._state = DriverState.FAULT
                self._fault_reason = (f'paddle at {position:.6f} m is outside the stroke '
                                      f'[{self.config.limits.z_min}, {self.config.limits.z_max}]'
                                      ' m')
                raise BringUpError(f'{why}: {self._fault_reason}: check '
                                   'paddle_counts_per_meter and paddle_zero_offset_counts, or '
                                   'move the paddle into the stroke') from err
            self._buffer.clear()
            self._covered = False
            self._setpoint_m = position
            self._rest_cycles = 0
            self._state = DriverState.ENABLED
        self._emit('info', f'drive node {self.drive.id} in OPERATION ENABLED (CSP), holding '
                           f'z_p = {position:.6f} m ({why})')

    def reset_fault(self) -> tuple[bool, str]:
        """Leave FAULT: reset the drive's fault and enable it again; return (success, message)."""
        with self._control:
            with self._lock:
                state = self._state
                if state is not DriverState.FAULT:
                    return False, f'not in fault (driver state {state.value}): nothing to reset'
                counters = self._counters
                limit = self.config.watchdog_silent_cycles
                if counters.missing_drive > limit:
                    return False, (f'drive node {self.drive.id} is still silent '
                                   f'({counters.missing_drive} cycles): check the cable and '
                                   'its power, then reset again')
                if counters.missing_angle > limit:
                    return False, (f'the pendulum encoder is still silent '
                                   f'({counters.missing_angle} cycles): check it, then reset '
                                   'again')
                self._state = DriverState.RESETTING
            reason = self._fault_reason
            try:
                self._enable('fault reset')
            except BringUpError as err:
                with self._lock:
                    if self._state is DriverState.RESETTING:
                        self._state = DriverState.FAULT
                return False, f'fault reset failed: {err}'
            self._counters.fault_resets += 1
            self._error_code = 0
            return True, f'fault reset ({reason}); drive enabled, holding position'

    def stop(self, timeout_s: float | None = None) -> FinalReport:
        """Brake the axis to rest within the limits, disable the drive, report how it ended."""
        with self._control:
            timeout = self.config.stop_timeout_s if timeout_s is None else timeout_s
            started = time.monotonic()
            with self._lock:
                was = self._state
                speed = 0.0 if self._limiter is None else abs(self._limiter.state.velocity)
                if was is DriverState.ENABLED:
                    self._state = DriverState.STOPPING
                    self._buffer.clear()
                    self._rest_cycles = 0
                    self._at_rest.clear()
            at_rest = False
            braking = math.nan
            if was is DriverState.ENABLED:
                at_rest = self._at_rest.wait(timeout)
                braking = time.monotonic() - started if at_rest else math.nan
            elif was in (DriverState.FAULT, DriverState.RESETTING):
                at_rest = self._wait_still(timeout, started)
            with self._lock:
                interrupted = was is DriverState.ENABLED and self._state is DriverState.FAULT
                # From here the cycle holds the target on the measured position and leaves the
                # controlword to the state changes below.
                self._state = DriverState.STOPPED
            # One missing answer is not a silent drive: under load a TPDO can be late for the
            # cycle just before this, and the drive must still be disabled. (Seen once: the
            # final report said OPERATION ENABLED after a SIGINT on a loaded machine; a missing
            # answer in the last cycle was the one path that skipped the disable.)
            responsive = self._counters.missing_drive <= self.config.watchdog_silent_cycles
            if self._pdo_active and responsive \
                    and self._drive_state is DriveState.OPERATION_ENABLED:
                try:
                    self.drive.state = DriveState.READY_TO_SWITCH_ON.value
                except (RuntimeError, ValueError) as err:
                    self._emit('warn', f'stop: could not disable the drive: {err}')
            # The last measurement before PRE-OPERATIONAL, where the drive stops sending TPDOs.
            # Silent as the watchdog means it: one missing answer is not silence.
            measured = self._measured
            silent = self._counters.missing_drive > self.config.watchdog_silent_cycles
            self._pdo_active = False
            for node in self._nodes():
                try:
                    node.nmt.state = 'PRE-OPERATIONAL'
                except Exception as err:  # the bus may be gone already
                    self._emit('warn', f'stop: NMT pre-operational to node {node.id} failed: '
                                       f'{err}')
            position = math.nan if measured is None or silent else measured.z_p
            velocity = math.nan if measured is None or silent else measured.z_p_dot
            if interrupted:
                message = f'a fault interrupted the stop: {self._fault_reason}'
            elif at_rest:
                message = f'axis at rest at z_p = {position:.6f} m'
            elif was in (DriverState.IDLE, DriverState.BRINGING_UP, DriverState.STOPPED):
                message = f'the drive was never enabled (driver state {was.value})'
            else:
                message = f'the axis did not come to rest within {timeout} s'
            return FinalReport(at_rest, position, velocity, speed, braking, str(self.drive.state),
                               was.value, message)

    def _wait_still(self, timeout_s: float, started: float) -> bool:
        """Wait until the measured paddle speed stays below the rest speed (drive's own stop)."""
        still = 0
        while time.monotonic() - started < timeout_s:
            measured = self._measured
            if self._counters.missing_drive == 0 and measured is not None \
                    and abs(measured.z_p_dot) < _REST_SPEED_MPS:
                still += 1
                if still >= 3:
                    return True
            else:
                still = 0
            time.sleep(2.0 / self.config.cycle_rate_hz)
        return False
