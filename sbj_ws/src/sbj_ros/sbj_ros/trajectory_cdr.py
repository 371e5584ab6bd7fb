"""The paddle's JointTrajectory in its CDR wire form, written and read with numpy.

rclpy builds, serialises and parses a trajectory as one Python object per point: about 2 ms
for the 130 knots of a transition, on the path from an impact to the plant. This codec writes
and reads the same bytes in one numpy operation for the trajectories the commander sends (one
joint, every point with one position, velocity and acceleration, no effort), so the topic stays
a plain trajectory_msgs/JointTrajectory for every other subscriber, bag and viewer.
`decode_paddle_trajectory` returns None for any other layout; the caller then lets rclpy parse
the message (sbj_ros.convert.trajectory_knots).

The layout (ROS 2's XCDR1, little endian; alignment counted from the end of the 4-byte
encapsulation header): header (stamp, frame_id), joint_names, then the points; a point of that
form is 56 bytes when it starts 4 bytes past an 8-byte boundary, and so is every point after it.
"""

from __future__ import annotations

import struct

import numpy as np
from numpy.typing import NDArray

#: CDR, little endian, no options.
ENCAPSULATION = b'\x00\x01\x00\x00'

#: One point: positions[1], velocities[1], accelerations[1], effort[0], time_from_start.
POINT = np.dtype({
    'names': ['n_pos', 'pos', 'n_vel', 'vel', 'n_acc', 'acc', 'n_eff', 'sec', 'nanosec'],
    'formats': ['<u4', '<f8', '<u4', '<f8', '<u4', '<f8', '<u4', '<i4', '<u4'],
    'offsets': [0, 4, 12, 20, 28, 36, 44, 48, 52],
    'itemsize': 56,
})

FloatArray = NDArray[np.float64]
Knots = tuple[float, FloatArray, FloatArray, FloatArray, FloatArray]


def _string(text: str) -> bytes:
    data = text.encode() + b'\x00'
    return struct.pack('<I', len(data)) + data


def _pad_to_4(body: bytes) -> bytes:
    return body + b'\x00' * (-len(body) % 4)


def encode_paddle_trajectory(start_s: float, t: FloatArray, z: FloatArray, z_dot: FloatArray,
                             z_ddot: FloatArray, joint: str = 'paddle_joint') -> bytes:
    """Return the CDR bytes of a one-joint JointTrajectory stamped start_s (t relative to it).

    Nanoseconds are rounded as sbj_ros.convert.to_time rounds them.
    """
    times = np.asarray(t, dtype=np.float64)
    n = times.size
    columns = [np.asarray(c, dtype=np.float64) for c in (z, z_dot, z_ddot)]
    if any(c.shape != (n,) for c in columns):
        raise ValueError(f'positions, velocities and accelerations need {n} values each (one '
                         'per time)')
    if n and times.min() < 0.0:
        raise ValueError('times from the start must not be negative')
    total = round(start_s * 1e9)
    body = struct.pack('<iI', total // 1_000_000_000, total % 1_000_000_000)
    body = _pad_to_4(body + _string(''))  # frame_id
    body = _pad_to_4(body + struct.pack('<I', 1) + _string(joint))
    body += struct.pack('<I', n)
    if len(body) % 8 != 4:
        raise ValueError(f'the joint name {joint!r} puts the points on another alignment than '
                         'this codec writes; serialise the message with rclpy')
    points = np.zeros(n, dtype=POINT)
    points['n_pos'] = points['n_vel'] = points['n_acc'] = 1
    points['pos'], points['vel'], points['acc'] = columns
    ns = np.rint(times * 1e9).astype(np.int64)
    points['sec'] = ns // 1_000_000_000
    points['nanosec'] = ns % 1_000_000_000
    return ENCAPSULATION + body + points.tobytes()


def _read_string(raw: bytes, pos: int) -> tuple[str, int]:
    (length,) = struct.unpack_from('<I', raw, pos)
    end = pos + 4 + length
    if length == 0 or end > len(raw):
        raise ValueError('string runs past the message')
    return raw[pos + 4:end - 1].decode(), end


def _align_4(pos: int) -> int:
    return pos + (-(pos - 4) % 4)


def decode_paddle_trajectory(raw: bytes) -> tuple[list[str], tuple[int, int], Knots] | None:
    """Return (joint_names, (sec, nanosec), (start, t, z, z', z'')) of the commander's form.

    None: the bytes are not of that form (another encoding, points with other fields); let
    rclpy parse them.
    """
    if len(raw) < 16 or raw[:4] != ENCAPSULATION:
        return None
    try:
        sec, nanosec = struct.unpack_from('<iI', raw, 4)
        _frame, pos = _read_string(raw, 12)
        pos = _align_4(pos)
        (n_joints,) = struct.unpack_from('<I', raw, pos)
        pos += 4
        if n_joints > 64:
            return None
        names = []
        for _ in range(n_joints):
            name, pos = _read_string(raw, pos)
            names.append(name)
            pos = _align_4(pos)
        (n_points,) = struct.unpack_from('<I', raw, pos)
        pos += 4
    except (struct.error, ValueError, UnicodeDecodeError):
        return None
    if (pos - 4) % 8 != 4 or pos + n_points * POINT.itemsize > len(raw):
        return None
    points = np.frombuffer(raw, dtype=POINT, count=n_points, offset=pos)
    if not ((points['n_pos'] == 1).all() and (points['n_vel'] == 1).all()
            and (points['n_acc'] == 1).all() and (points['n_eff'] == 0).all()):
        return None
    t = points['sec'].astype(np.float64) + points['nanosec'] * 1e-9
    start = sec + nanosec * 1e-9
    knots = (start, t, points['pos'].copy(), points['vel'].copy(), points['acc'].copy())
    return names, (sec, nanosec), knots
