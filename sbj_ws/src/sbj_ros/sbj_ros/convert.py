"""Conversions between messages and the pure packages' types."""

from __future__ import annotations

from collections.abc import Sequence
import math

from builtin_interfaces.msg import Duration, Time
import numpy as np
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from sbj_ros.trajectory_cdr import Knots, decode_paddle_trajectory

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


def plan_trajectory(start_s: float, t_abs: Sequence[float], z: Sequence[float],
                    z_dot: Sequence[float], z_ddot: Sequence[float]) -> JointTrajectory:
    """Return a paddle JointTrajectory of knots at absolute times, stamped start_s."""
    return paddle_trajectory(start_s, [t - start_s for t in t_abs], z, z_dot, z_ddot)


def trajectory_knots(msg: JointTrajectory) -> tuple[float, list[float], list[float],
                                                    list[float], list[float]] | str:
    """Return (start, t relative, z, z', z'') of a paddle trajectory, or why it is unusable."""
    if list(msg.joint_names) != [PADDLE_JOINT]:
        return f'joint_names must be [{PADDLE_JOINT!r}], got {list(msg.joint_names)}'
    t: list[float] = []
    z: list[float] = []
    v: list[float] = []
    a: list[float] = []
    for k, point in enumerate(msg.points):
        if len(point.positions) != 1 or len(point.velocities) != 1:
            return f'point {k} needs one position and one velocity'
        t.append(point.time_from_start.sec + point.time_from_start.nanosec * 1e-9)
        z.append(point.positions[0])
        v.append(point.velocities[0])
        a.append(point.accelerations[0] if len(point.accelerations) == 1 else math.nan)
    if len(t) < 2:
        return f'a trajectory needs at least two points, got {len(t)}'
    return to_seconds(msg.header.stamp), t, z, v, a


def raw_trajectory_knots(raw: bytes) -> tuple[Time, Knots] | str:
    """Return (stamp, (start, t relative, z, z', z'')) of a serialised paddle trajectory.

    The commander's form is read by numpy (sbj_ros.trajectory_cdr); any other is parsed by
    rclpy and checked as trajectory_knots checks it.
    """
    fast = decode_paddle_trajectory(raw)
    if fast is not None:
        names, (sec, nanosec), knots = fast
        if names != [PADDLE_JOINT]:
            return f'joint_names must be [{PADDLE_JOINT!r}], got {names}'
        if knots[1].size < 2:
            return f'a trajectory needs at least two points, got {knots[1].size}'
        return Time(sec=sec, nanosec=nanosec), knots
    try:
        msg = deserialize_message(raw, JointTrajectory)
    except Exception as err:  # rclpy raises several types for bytes it cannot parse
        return f'not a JointTrajectory ({type(err).__name__}: {err})'
    parsed = trajectory_knots(msg)
    if isinstance(parsed, str):
        return parsed
    start, t, z, v, a = parsed
    as_array = [np.asarray(x, dtype=float) for x in (t, z, v, a)]
    return msg.header.stamp, (start, as_array[0], as_array[1], as_array[2], as_array[3])
