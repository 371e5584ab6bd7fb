"""Cost of one paddle trajectory on the critical path: rclpy's message objects against numpy.

For a transition of --knots knots (130: a table answer with its strike and fallback half-swing),
times in one process, side by side: building the JointTrajectory from arrays and serialising
it (the commander, before), writing the same bytes with sbj_ros.trajectory_cdr (now); parsing
them with rclpy and reading the knots out (the plant, before), reading them with numpy (now);
a table answer built, serialised, parsed and made a plan, with trajectory points (before) and
with the flat knot arrays (now).
Run: source sbj_ws/setup.bash && python benchmarks/bench_trajectory_codec.py
"""

from __future__ import annotations

import argparse
import sys
import timeit

import numpy as np


def main() -> int:
    """Time both paths and print the figures and their ratios."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--knots', type=int, default=130)
    parser.add_argument('--repeat', type=int, default=300)
    args = parser.parse_args()
    from rclpy.serialization import deserialize_message, serialize_message
    from sbj_ros.convert import plan_trajectory, raw_trajectory_knots, trajectory_knots
    from sbj_ros.trajectory_cdr import encode_paddle_trajectory
    from trajectory_msgs.msg import JointTrajectory

    start = 1_797_000_000.0
    t = start + np.linspace(0.0, 0.95, args.knots)
    z, v, a = 0.1 + 0.01 * np.sin(t), np.cos(t), -np.sin(t)

    def write_rclpy() -> bytes:
        return serialize_message(plan_trajectory(start, t.tolist(), z.tolist(), v.tolist(),
                                                 a.tolist()))

    def write_numpy() -> bytes:
        return encode_paddle_trajectory(start, t - start, z, v, a)

    raw = write_rclpy()

    def read_rclpy() -> object:
        return trajectory_knots(deserialize_message(raw, JointTrajectory))

    def read_numpy() -> object:
        return raw_trajectory_knots(raw)

    def best_us(fn: object) -> float:
        runs = timeit.repeat(fn, number=args.repeat, repeat=5)  # type: ignore[arg-type]
        return min(runs) / args.repeat * 1e6

    from sbj_interfaces.srv import GetPaddleTrajectory
    from sbj_planner.commander_node import answer_plan
    from sbj_ros.convert import paddle_trajectory, to_time

    response_type = GetPaddleTrajectory.Response
    rel = t - start

    def answer_points() -> object:
        response = response_type(success=True)
        response.trajectory = paddle_trajectory(start, rel.tolist(), z.tolist(), v.tolist(),
                                                a.tolist())
        return answer_plan(deserialize_message(serialize_message(response), response_type))

    def answer_flat() -> object:
        response = response_type(success=True, knot_time_from_start=rel.tolist(),
                                 knot_positions=z.tolist(), knot_velocities=v.tolist(),
                                 knot_accelerations=a.tolist())
        response.trajectory.header.stamp = to_time(start)
        response.trajectory.joint_names = ['paddle_joint']
        return answer_plan(deserialize_message(serialize_message(response), response_type))

    rows = [('write (commander)', best_us(write_rclpy), best_us(write_numpy)),
            ('read (plant)', best_us(read_rclpy), best_us(read_numpy)),
            ('table answer', best_us(answer_points), best_us(answer_flat))]
    print(f'{args.knots} knots, best of 5 x {args.repeat}')
    print(f'{"":18s} {"before [us]":>11s} {"now [us]":>11s} {"ratio":>7s}')
    for name, old, new in rows:
        print(f'{name:18s} {old:11.1f} {new:11.1f} {old / new:7.1f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
