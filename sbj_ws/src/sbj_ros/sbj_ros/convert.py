"""Conversions between messages and the pure packages' types."""

from __future__ import annotations

from collections.abc import Sequence
import math

from builtin_interfaces.msg import Duration, Time
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

PENDULUM_JOINT = 'pendulum_joint'
PADDLE_JOINT = 'paddle_joint'


def to_seconds(stamp: Time) -> float:
    """Return a Time message as seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def to_time(seconds: float) -> Time:
    """Return seconds as a Time message (nanoseconds rounded)."""
    total = round(seconds * 1e9)
    return Time(sec=total // 1_000_000_000, nanosec=total % 1_000_000_000)


def to_duration(seconds: float) -> Duration:
    """Return non-negative seconds as a Duration message."""
    total = round(seconds * 1e9)
    return Duration(sec=total // 1_000_000_000, nanosec=total % 1_000_000_000)


def joint_state(stamp_s: float, phi: float, phi_dot: float, z_p: float,
                z_p_dot: float) -> JointState:
    """Return the /sbj/joint_states message of one measurement."""
    msg = JointState()
    msg.header.stamp = to_time(stamp_s)
    msg.name = [PENDULUM_JOINT, PADDLE_JOINT]
    msg.position = [phi, z_p]
    msg.velocity = [phi_dot, z_p_dot]
    return msg


def pendulum_of(msg: JointState) -> tuple[float, float, float] | None:
    """Return (t, phi, phi') of a JointState, or None if it has no usable pendulum joint."""
    try:
        i = list(msg.name).index(PENDULUM_JOINT)
        t, phi, phi_dot = to_seconds(msg.header.stamp), msg.position[i], msg.velocity[i]
    except (ValueError, IndexError):
        return None
    if not all(math.isfinite(v) for v in (phi, phi_dot)):
        return None
    return t, phi, phi_dot


def paddle_trajectory(start_s: float, t: Sequence[float], positions: Sequence[float],
                      velocities: Sequence[float],
                      accelerations: Sequence[float] | None) -> JointTrajectory:
    """Return a paddle JointTrajectory; t relative to start_s, the header stamp."""
    msg = JointTrajectory()
    msg.header.stamp = to_time(start_s)
    msg.joint_names = [PADDLE_JOINT]
    points = []
    for k, tk in enumerate(t):
        point = JointTrajectoryPoint(positions=[float(positions[k])],
                                     velocities=[float(velocities[k])],
                                     time_from_start=to_duration(float(tk)))
        if accelerations is not None:
            point.accelerations = [float(accelerations[k])]
        points.append(point)
    msg.points = points
    return msg
