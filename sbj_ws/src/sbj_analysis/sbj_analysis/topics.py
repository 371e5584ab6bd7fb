"""The recorded topics of the SBJ graph as plain arrays and value objects (seconds, SI units).

Times are ROS times in seconds: header stamps where the message has a meaningful one (joint
states: measurement time; deviations: the nominal impact), the bag's receive time otherwise.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sbj_analysis.bagio import BagContents

FloatArray = NDArray[np.float64]

JOINT_STATES = '/sbj/joint_states'
IMPACT_SCHEDULE = '/sbj/impact_schedule'
IMPACT_DEVIATION = '/sbj/impact_deviation'
COMMANDER_STATUS = '/sbj/commander/status'
BALL_STATE = '/sbj/ball_state'
PADDLE_TRAJECTORY = '/sbj/paddle_trajectory'
PUSH = '/sbj/sim/push'
TRACE = '/sbj/trace'

#: The topics the analysis reads, with what is lost without each.
TOPICS: dict[str, str] = {
    JOINT_STATES: 'every measured quantity (deviations, peaks, plots)',
    IMPACT_SCHEDULE: "the scheduled impact times (the deviation node's stamps are used "
                     'instead, if present)',
    IMPACT_DEVIATION: 'the comparison with the deviation node',
    COMMANDER_STATUS: 'the commanded amplitude steps and the fallback count',
    BALL_STATE: 'the ball drops',
    PADDLE_TRAJECTORY: 'the service latency and Fig. 5',
}
OPTIONAL_TOPICS: dict[str, str] = {
    PUSH: 'pushes are detected from the deviations instead',
    TRACE: 'the critical path hop by hop (only the total latency is reported)',
}

PENDULUM_JOINT = 'pendulum_joint'
PADDLE_JOINT = 'paddle_joint'

LEFT = 1
RIGHT = -1

BALL_FLIGHT = 0
BALL_CONTACT = 1
BALL_DROPPED = 2


def stamp_seconds(stamp: Any) -> float:
    """Return a builtin_interfaces Time or Duration as seconds."""
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


def _stamp_or(header_stamp: Any, receive_ns: int) -> float:
    seconds = stamp_seconds(header_stamp)
    return seconds if seconds > 0.0 else receive_ns * 1e-9


@dataclasses.dataclass(frozen=True, eq=False)
class JointStates:
    """Pendulum and paddle samples at their measurement times, strictly increasing t [s]."""

    t: FloatArray
    phi: FloatArray
    phi_dot: FloatArray
    z_p: FloatArray
    z_p_dot: FloatArray
    rejected: int = 0

    def __len__(self) -> int:
        return int(self.t.size)

    def window(self, start: float, end: float) -> JointStates:
        """Return the samples with start <= t <= end."""
        mask = (self.t >= start) & (self.t <= end)
        return JointStates(self.t[mask], self.phi[mask], self.phi_dot[mask], self.z_p[mask],
                           self.z_p_dot[mask])


@dataclasses.dataclass(frozen=True)
class ScheduledImpact:
    """One nominal impact of /sbj/impact_schedule: time [s], side, amplitude [rad]."""

    index: int
    time: float
    side: int
    amplitude: float
    receive_time: float


@dataclasses.dataclass(frozen=True)
class NodeDeviation:
    """One /sbj/impact_deviation as the deviation node published it (SI units)."""

    index: int
    time: float
    side: int
    amplitude: float
    delta_phi: float
    delta_phi_dot: float
    sample_gap: float
    receive_time: float


@dataclasses.dataclass(frozen=True, eq=False)
class StatusSeries:
    """/sbj/commander/status over time; amplitudes in rad."""

    t: FloatArray
    mode: tuple[str, ...]
    active_amplitude: FloatArray
    target_amplitude: FloatArray
    impact_count: NDArray[np.int64]
    fallbacks: NDArray[np.int64]
    last_fallback_reason: tuple[str, ...]


@dataclasses.dataclass(frozen=True, eq=False)
class BallSeries:
    """/sbj/ball_state over time: position [m] in the pivot frame, phase, impact count."""

    t: FloatArray
    x: FloatArray
    y: FloatArray
    phase: NDArray[np.int64]
    impacts: NDArray[np.int64]


@dataclasses.dataclass(frozen=True, eq=False)
class TrajectorySegment:
    """One /sbj/paddle_trajectory: absolute knot times [s], z_p [m], z_p' [m/s], z_p''."""

    receive_time: float
    start: float
    t: FloatArray
    z: FloatArray
    z_dot: FloatArray
    z_ddot: FloatArray


@dataclasses.dataclass(frozen=True)
class PushRecord:
    """A push the simulator recorded: time [s] and, where given, its size (rad, rad/s)."""

    time: float
    delta_phi: float
    delta_phi_dot: float


@dataclasses.dataclass
class Recording:
    """Everything the analysis reads from one bag."""

    joint_states: JointStates | None
    schedule: list[ScheduledImpact]
    deviations: list[NodeDeviation]
    status: StatusSeries | None
    ball: BallSeries | None
    trajectories: list[TrajectorySegment]
    pushes: list[PushRecord]
    notes: list[str]


def joint_states_of(records: list[tuple[int, Any]]) -> tuple[JointStates | None, list[str]]:
    """Return the pendulum/paddle samples of /sbj/joint_states records, sorted and unique."""
    notes: list[str] = []
    rows: list[tuple[float, float, float, float, float]] = []
    rejected = 0
    for _, msg in records:
        names = list(msg.name)
        try:
            i = names.index(PENDULUM_JOINT)
            t = stamp_seconds(msg.header.stamp)
            phi, phi_dot = float(msg.position[i]), float(msg.velocity[i])
        except (ValueError, IndexError):
            rejected += 1
            continue
        z_p = z_p_dot = math.nan
        if PADDLE_JOINT in names:
            j = names.index(PADDLE_JOINT)
            if j < len(msg.position):
                z_p = float(msg.position[j])
            if j < len(msg.velocity):
                z_p_dot = float(msg.velocity[j])
        if not (math.isfinite(t) and math.isfinite(phi) and math.isfinite(phi_dot)):
            rejected += 1
            continue
        rows.append((t, phi, phi_dot, z_p, z_p_dot))
    if rejected:
        notes.append(f'{rejected} joint state(s) without a finite {PENDULUM_JOINT} position '
                     'and velocity were skipped')
    if not rows:
        return None, notes
    data = np.array(rows, dtype=float)
    data = data[np.argsort(data[:, 0], kind='stable')]
    keep = np.concatenate([[True], np.diff(data[:, 0]) > 0.0])
    if not np.all(keep):
        notes.append(f'{int(np.sum(~keep))} joint state(s) with a repeated stamp were dropped')
        rejected += int(np.sum(~keep))
    data = data[keep]
    return JointStates(data[:, 0].copy(), data[:, 1].copy(), data[:, 2].copy(),
                       data[:, 3].copy(), data[:, 4].copy(), rejected), notes


def extract(contents: BagContents) -> Recording:
    """Convert the decoded messages of a bag into a Recording."""
    joint_states, notes = joint_states_of(contents.topic(JOINT_STATES))

    schedule: dict[int, ScheduledImpact] = {}
    for receive, msg in contents.topic(IMPACT_SCHEDULE):
        if int(msg.side) not in (LEFT, RIGHT):
            notes.append(f'impact {msg.impact_index}: schedule side {msg.side} is not LEFT (1) '
                         'or RIGHT (-1); ignored')
            continue
        # A repeated index replaces the earlier one, as in the deviation node.
        schedule[int(msg.impact_index)] = ScheduledImpact(
            int(msg.impact_index), stamp_seconds(msg.impact_time), int(msg.side),
            float(msg.amplitude), receive * 1e-9)

    deviations: dict[int, NodeDeviation] = {}
    for receive, msg in contents.topic(IMPACT_DEVIATION):
        deviations[int(msg.impact_index)] = NodeDeviation(
            int(msg.impact_index), stamp_seconds(msg.header.stamp), int(msg.side),
            float(msg.amplitude), float(msg.delta_phi), float(msg.delta_phi_dot),
            float(msg.sample_gap), receive * 1e-9)

    status = None
    records = contents.topic(COMMANDER_STATUS)
    if records:
        status = StatusSeries(
            np.array([_stamp_or(m.header.stamp, r) for r, m in records]),
            tuple(str(m.mode) for _, m in records),
            np.radians([float(m.active_amplitude_deg) for _, m in records]),
            np.radians([float(m.target_amplitude_deg) for _, m in records]),
            np.array([int(m.impact_count) for _, m in records], dtype=np.int64),
            np.array([int(m.fallbacks) for _, m in records], dtype=np.int64),
            tuple(str(m.last_fallback_reason) for _, m in records))

    ball = None
    records = contents.topic(BALL_STATE)
    if records:
        ball = BallSeries(
            np.array([_stamp_or(m.header.stamp, r) for r, m in records]),
            np.array([float(m.position.x) for _, m in records]),
            np.array([float(m.position.y) for _, m in records]),
            np.array([int(m.phase) for _, m in records], dtype=np.int64),
            np.array([int(m.impacts) for _, m in records], dtype=np.int64))

    trajectories: list[TrajectorySegment] = []
    skipped = 0
    for receive, msg in contents.topic(PADDLE_TRAJECTORY):
        names = list(msg.joint_names)
        if PADDLE_JOINT not in names or len(msg.points) < 2:
            skipped += 1
            continue
        j = names.index(PADDLE_JOINT)
        start = stamp_seconds(msg.header.stamp)
        try:
            t = np.array([start + stamp_seconds(p.time_from_start) for p in msg.points])
            z = np.array([float(p.positions[j]) for p in msg.points])
            v = np.array([float(p.velocities[j]) if len(p.velocities) > j else math.nan
                          for p in msg.points])
            a = np.array([float(p.accelerations[j]) if len(p.accelerations) > j else math.nan
                          for p in msg.points])
        except IndexError:
            skipped += 1
            continue
        trajectories.append(TrajectorySegment(receive * 1e-9, start, t, z, v, a))
    if skipped:
        notes.append(f'{skipped} paddle trajectory message(s) without two {PADDLE_JOINT} '
                     'points were skipped')

    pushes = []
    for receive, msg in contents.topic(PUSH):
        header = getattr(msg, 'header', None)
        time = _stamp_or(header.stamp, receive) if header is not None else receive * 1e-9
        pushes.append(PushRecord(time, float(getattr(msg, 'delta_phi', math.nan)),
                                 float(getattr(msg, 'delta_phi_dot', math.nan))))

    return Recording(joint_states, sorted(schedule.values(), key=lambda s: s.index),
                     sorted(deviations.values(), key=lambda d: d.index), status, ball,
                     trajectories, pushes, notes)
