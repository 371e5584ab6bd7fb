"""The numpy codec of the paddle trajectory writes and reads exactly the bytes rclpy does."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False)


def _knots(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.0, 2.0, n))
    return t, rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(min_value=0, max_value=300), seed=st.integers(0, 2**16),
       start=st.floats(min_value=0.0, max_value=2.0e9, allow_nan=False))
def test_encoded_bytes_are_the_message_rclpy_writes(n: int, seed: int, start: float) -> None:
    from rclpy.serialization import deserialize_message, serialize_message
    from sbj_ros.convert import plan_trajectory
    from sbj_ros.trajectory_cdr import decode_paddle_trajectory, encode_paddle_trajectory
    from trajectory_msgs.msg import JointTrajectory

    t, z, v, a = _knots(n, seed)
    expected = plan_trajectory(start, (start + t).tolist(), z.tolist(), v.tolist(), a.tolist())
    raw = encode_paddle_trajectory(start, (start + t) - start, z, v, a)
    # (Not the bytes themselves: rclpy leaves its padding bytes uninitialised.)
    assert deserialize_message(raw, JointTrajectory) == expected
    decoded = decode_paddle_trajectory(serialize_message(expected))
    assert decoded is not None
    names, (sec, nanosec), (start_s, t_back, z_back, v_back, a_back) = decoded
    assert names == ['paddle_joint']
    assert (sec, nanosec) == (expected.header.stamp.sec, expected.header.stamp.nanosec)
    assert start_s == sec + nanosec * 1e-9
    assert [p.positions[0] for p in expected.points] == z_back.tolist()
    assert [p.velocities[0] for p in expected.points] == v_back.tolist()
    assert [p.accelerations[0] for p in expected.points] == a_back.tolist()
    assert [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9
            for p in expected.points] == t_back.tolist()


def _message(joints: list[str], with_acc: bool = True, effort: bool = False,
             frame: str = '') -> object:
    from sbj_ros.convert import to_duration, to_time
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory(joint_names=joints)
    msg.header.stamp = to_time(12.5)
    msg.header.frame_id = frame
    for k in range(3):
        point = JointTrajectoryPoint(positions=[0.1 * k] * len(joints),
                                     velocities=[0.2 * k] * len(joints),
                                     time_from_start=to_duration(0.1 * k))
        if with_acc:
            point.accelerations = [0.3 * k] * len(joints)
        if effort:
            point.effort = [1.0] * len(joints)
        msg.points.append(point)
    return msg


@pytest.mark.parametrize(('kwargs', 'fast'), [
    ({'joints': ['paddle_joint']}, True),
    ({'joints': ['paddle_joint'], 'with_acc': False}, False),
    ({'joints': ['paddle_joint'], 'effort': True}, False),
    ({'joints': ['paddle_joint', 'other']}, False),
    ({'joints': ['paddle_joint'], 'frame': 'world'}, False),
    ({'joints': ['elbow_joint1']}, True),
    ({'joints': ['other_joint']}, False),
])
def test_other_layouts_are_left_to_rclpy_and_read_the_same(kwargs: dict[str, object],
                                                           fast: bool) -> None:
    from rclpy.serialization import serialize_message
    from sbj_ros.convert import raw_trajectory_knots, trajectory_knots
    from sbj_ros.trajectory_cdr import decode_paddle_trajectory

    msg = _message(**kwargs)  # type: ignore[arg-type]
    raw = serialize_message(msg)
    assert (decode_paddle_trajectory(raw) is not None) is fast
    parsed = raw_trajectory_knots(raw)
    expected = trajectory_knots(msg)  # type: ignore[arg-type]
    if isinstance(expected, str):
        assert parsed == expected
        return
    assert not isinstance(parsed, str)
    _stamp, (start, t, z, v, a) = parsed
    assert start == expected[0]
    for got, want in zip((t, z, v), expected[1:4], strict=True):
        assert got.tolist() == want
    assert np.array_equal(a, np.asarray(expected[4]), equal_nan=True)


@pytest.mark.parametrize('cut', [0, 3, 10, 40, 60, 200])
def test_cut_or_foreign_bytes_give_a_reason_not_an_exception(cut: int) -> None:
    from sbj_ros.convert import raw_trajectory_knots
    from sbj_ros.trajectory_cdr import encode_paddle_trajectory

    raw = encode_paddle_trajectory(1.0, np.linspace(0, 1, 5), np.zeros(5), np.zeros(5),
                                   np.zeros(5))
    parsed = raw_trajectory_knots(raw[:cut])
    assert isinstance(parsed, str) and parsed
    assert isinstance(raw_trajectory_knots(b'\x00\x01\x00\x00' + b'\xff' * 64), str)


def test_a_trajectory_of_one_point_is_refused_as_trajectory_knots_refuses_it() -> None:
    from sbj_ros.convert import raw_trajectory_knots
    from sbj_ros.trajectory_cdr import encode_paddle_trajectory

    raw = encode_paddle_trajectory(1.0, np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1))
    assert raw_trajectory_knots(raw) == 'a trajectory needs at least two points, got 1'


def test_the_encoder_refuses_what_it_cannot_write() -> None:
    from sbj_ros.trajectory_cdr import encode_paddle_trajectory

    with pytest.raises(ValueError, match='3 values each'):
        encode_paddle_trajectory(1.0, np.zeros(3), np.zeros(2), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match='negative'):
        encode_paddle_trajectory(1.0, np.array([-1.0, 0.0]), np.zeros(2), np.zeros(2),
                                 np.zeros(2))
    with pytest.raises(ValueError, match='another alignment'):
        encode_paddle_trajectory(1.0, np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2),
                                 joint='arm')
