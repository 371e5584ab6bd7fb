"""The drive controller's plain records: its states, a measurement, the counters, the report.

Shared by the controller's parts (`controller`, `cycle_step`) and by the hosts that carry
samples and reports across the process boundary; no canopen, no rclpy.
"""

from __future__ import annotations

from collections.abc import Callable
import dataclasses
import enum
import logging
from typing import Any

__all__ = [
    'CONTROLLER_LOGGER',
    'Counters',
    'DriverState',
    'EventSink',
    'FinalReport',
    'JointSample',
    'SampleSink',
]

CONTROLLER_LOGGER = logging.getLogger('sbj_driver.controller')
"""The logger of every part of the drive controller (one name in the cycle process' log)."""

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
class Counters:
    """The cycle, watchdog and fault counts of the diagnostics (`DriveController.counters`)."""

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
