"""Measure the CAN cycle's timing with the real driver node against the emulator.

The driver node (emulate:=true) runs in this process with the chosen cycle host; a second
process stands in for the commander: it publishes a paddle trajectory twice a second (0.6 s of
motion each, 20 ms ahead) and subscribes to /sbj/joint_states, as the graph does. At the end the
node's cycle reports the timing of every cycle (timing_records) and psutil the CPU of each
process.

    python sbj_ws/src/sbj_driver/benchmarks/bench_cycle.py --host process --duration 30
    python sbj_ws/src/sbj_driver/benchmarks/bench_cycle.py --host thread --priority 0
    python sbj_ws/src/sbj_driver/benchmarks/bench_cycle.py --host thread --busy-thread

--busy-thread adds a thread to the ROS process that computes in Python all the time (a heavy
callback, a plotting or logging thread): the GIL case the cycle's own process avoids.

Prints one markdown row: host, priority, world, SYNC period p50/p99/max, SYNC->TPDO p50/p99/max,
late cycles per 10^4, missed SYNCs, joint states received, CPU of the ROS process and of the
cycle process.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import threading
import time


def publisher(duration_s: float) -> int:
    """Stand in for the commander: publish trajectories, count joint states; print the count."""
    import rclpy
    from sbj_ros.convert import paddle_trajectory
    from sbj_ros.qos import COMMAND_QOS, STATE_QOS
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    rclpy.init()
    node = rclpy.create_node('bench_commander', namespace='/sbj')
    pub = node.create_publisher(JointTrajectory, 'paddle_trajectory', COMMAND_QOS)
    received = [0]
    node.create_subscription(JointState, 'joint_states',
                             lambda _msg: received.__setitem__(0, received[0] + 1), STATE_QOS)
    deadline = time.monotonic() + duration_s + 30.0
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    counting_from = time.monotonic()
    end = counting_from + duration_s
    next_publish = counting_from
    w = 2.0 * math.pi * 1.0
    while time.monotonic() < end:
        if time.monotonic() >= next_publish:
            start = time.time() + 0.02
            t = [0.01 * k for k in range(61)]
            phase = w * (start % 1.0)
            z = [0.10 - 0.03 * math.cos(w * tk + phase) for tk in t]
            v = [0.03 * w * math.sin(w * tk + phase) for tk in t]
            pub.publish(paddle_trajectory(start, t, z, v, None))
            next_publish += 0.5
        rclpy.spin_once(node, timeout_sec=0.01)
    print(json.dumps({'joint_states': received[0], 'seconds': time.monotonic() - counting_from}),
          flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def run(args: argparse.Namespace) -> int:
    """Run the driver node with the stand-in commander; print the row."""
    import psutil
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sbj_driver.driver_node import DriverNode

    commander = subprocess.Popen([sys.executable, __file__, '--publisher', '--duration',
                                  str(args.duration)], stdout=subprocess.PIPE, text=True)
    rclpy.init()
    node = DriverNode(parameter_overrides=[
        Parameter('emulate', value=True), Parameter('cycle_host', value=args.host),
        Parameter('cycle_priority', value=args.priority),
        Parameter('timing_records', value=True),
        Parameter('emulator_world', value=args.world),
        Parameter('publish_rate_hz', value=args.publish_rate)])
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    busy = threading.Event()
    if args.busy_thread:
        def burn() -> None:
            x = 0
            while not busy.is_set():
                for k in range(1000):
                    x += k * k
        threading.Thread(target=burn, name='busy', daemon=True).start()
    me = psutil.Process()
    child = psutil.Process(node.host.pid) if getattr(node.host, 'pid', None) else None
    cpu0 = (me.cpu_times(), child.cpu_times() if child else None, time.monotonic())
    end = time.monotonic() + args.duration + 2.0
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.1)
    me_t, child_t, wall = me.cpu_times(), child.cpu_times() if child else None, time.monotonic()
    timing = node.host.timing_summary()
    busy.set()
    node.shutdown_axis()
    node.destroy_node()
    rclpy.try_shutdown()
    out, _ = commander.communicate(timeout=60)
    counted = json.loads(out.strip().splitlines()[-1])
    span = wall - cpu0[2]

    def cpu(after: object, before: object) -> float:
        if after is None or before is None:
            return math.nan
        return 100.0 * (after.user + after.system - before.user - before.system) / span

    ros_cpu = cpu(me_t, cpu0[0])
    cycle_cpu = cpu(child_t, cpu0[1])
    assert timing is not None
    rate = counted['joint_states'] / counted['seconds']
    period = (timing.period_p50_us, timing.period_p99_us, timing.period_max_us)
    rtt = (timing.rtt_p50_us, timing.rtt_p99_us, timing.rtt_max_us)
    host = args.host + (' + busy thread' if args.busy_thread else '')
    print(f'| {host} | {args.priority} | {args.world} | {timing.cycles} | '
          f'{" / ".join(f"{x:.0f}" for x in period)} | {" / ".join(f"{x:.0f}" for x in rtt)} | '
          f'{timing.late_per_10k:.1f} | {timing.missed_syncs} | {rate:.0f} Hz | '
          f'{ros_cpu:.0f} % | {"-" if math.isnan(cycle_cpu) else f"{cycle_cpu:.0f} %"} |',
          flush=True)
    return 0


def main() -> int:
    """Parse the arguments and run."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--host', choices=('process', 'thread'), default='process')
    parser.add_argument('--priority', type=int, default=10)
    parser.add_argument('--world', choices=('plant', 'clamped'), default='plant')
    parser.add_argument('--duration', type=float, default=30.0)
    parser.add_argument('--publish-rate', type=float, default=200.0)
    parser.add_argument('--busy-thread', action='store_true')
    parser.add_argument('--publisher', action='store_true', help=argparse.SUPPRESS)
    args = parser.parse_args()
    os.environ.setdefault('ROS_DOMAIN_ID', str(60 + os.getpid() % 40))
    if args.publisher:
        return publisher(args.duration)
    return run(args)


if __name__ == '__main__':
    sys.exit(main())
