"""Publish a 1 kHz JointState and a 100 Hz MarkerArray with a precise-rate loop; count them.

Waits until every publisher has --wait-subscribers matched subscriptions, publishes for
--duration seconds, then prints JSON lines: 'start', 'progress' (every 0.5 s) and 'done' with the
counts published. Used by the recorder test and bench_record.py.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from geometry_msgs.msg import Point
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker, MarkerArray

JOINTS = ['pivot', 'paddle', 'ball_x', 'ball_y']


def say(event: str, **fields: object) -> None:
    """Print one JSON line and flush it."""
    print(json.dumps({'event': event, **fields}), flush=True)


def markers(count: int, points: int) -> MarkerArray:
    """Return a MarkerArray of line strips, the size of a typical trajectory display."""
    return MarkerArray(markers=[
        Marker(ns='trajectory', id=i, type=Marker.LINE_STRIP, action=Marker.ADD,
               points=[Point(x=0.01 * k, y=0.1 * i, z=0.0) for k in range(points)])
        for i in range(count)])


def main(argv: list[str] | None = None) -> int:
    """Run the load."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--duration', type=float, default=10.0, help='seconds of publishing')
    parser.add_argument('--js-rate', type=float, default=1000.0, help='JointState rate [Hz]')
    parser.add_argument('--marker-every', type=int, default=10,
                        help='one MarkerArray every N JointStates')
    parser.add_argument('--wait-subscribers', type=int, default=1,
                        help='subscriptions each topic needs before publishing starts')
    parser.add_argument('--wait-timeout', type=float, default=60.0, help='seconds')
    args = parser.parse_args(argv)

    rclpy.init()
    node = Node('load_publisher')
    js_pub = node.create_publisher(JointState, '/sbj/joint_states', qos_profile_sensor_data)
    marker_pub = node.create_publisher(MarkerArray, '/sbj/markers', QoSProfile(depth=10))
    deadline = time.monotonic() + args.wait_timeout
    while min(js_pub.get_subscription_count(),
              marker_pub.get_subscription_count()) < args.wait_subscribers:
        if time.monotonic() > deadline:
            say('timeout', subscribers=[js_pub.get_subscription_count(),
                                        marker_pub.get_subscription_count()])
            return 1
        time.sleep(0.01)

    js = JointState(name=JOINTS, position=[0.0] * 4, velocity=[0.0] * 4, effort=[0.0] * 4)
    marker_msg = markers(10, 20)
    period = 1.0 / args.js_rate
    n_js = n_markers = 0
    start = time.perf_counter()
    next_progress = start + 0.5
    say('start')
    while True:
        due = start + n_js * period
        if due - start >= args.duration:
            break
        now = time.perf_counter()
        if due > now:
            time.sleep(due - now)
        js.header.stamp = node.get_clock().now().to_msg()
        js.position[0] = n_js * 1e-3
        js_pub.publish(js)
        if n_js % args.marker_every == 0:
            marker_msg.markers[0].header.stamp = js.header.stamp
            marker_pub.publish(marker_msg)
            n_markers += 1
        n_js += 1
        if now >= next_progress:
            say('progress', t=round(now - start, 3), js=n_js, markers=n_markers)
            next_progress += 0.5
    wall = time.perf_counter() - start
    time.sleep(0.5)  # let the last messages reach the subscribers before the node goes away
    say('done', js=n_js, markers=n_markers, wall=round(wall, 3))
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
