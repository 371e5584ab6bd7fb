"""Benchmark `ros2 bag record`: loss and CPU at 1 kHz JointState + 100 Hz MarkerArray.

Starts the recorder, then load_publisher.py (which waits for the recorder's subscriptions),
samples the recorder's CPU time (psutil, user + system) over the publishing window, stops the
recorder with SIGINT and counts the bag with rosbags' AnyReader.

    python tools/ros2cli/benchmarks/bench_record.py [--duration 20] [--storage mcap] [--baseline]

--baseline also measures a plain rclpy subscriber (SingleThreadedExecutor, raw=True, one callback
a message, nothing written) on the same load, for comparison.
"""

from __future__ import annotations

import argparse
from collections import Counter
import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any

import psutil
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

HERE = Path(__file__).resolve().parent
TOPICS = {'/sbj/joint_states': 'js', '/sbj/markers': 'markers'}

BASELINE = """
import signal, sys, rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray
rclpy.init()
node = rclpy.create_node('baseline_subscriber')
counts = [0, 0]
def count(i):
    def cb(_):
        counts[i] += 1
    return cb
best_effort = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
node.create_subscription(JointState, '/sbj/joint_states', count(0), best_effort, raw=True)
node.create_subscription(MarkerArray, '/sbj/markers', count(1), QoSProfile(depth=1000), raw=True)
executor = SingleThreadedExecutor()
executor.add_node(node)
try:
    executor.spin()
except KeyboardInterrupt:
    pass
print(counts[0], counts[1], flush=True)
"""


def cpu_seconds(process: psutil.Process) -> float:
    """Return user + system CPU seconds of a process."""
    times = process.cpu_times()
    return times.user + times.system


def run_load(consumer: subprocess.Popen[str], duration: float) -> dict[str, Any]:
    """Publish the load, sample the consumer's CPU over the publishing window."""
    proc = psutil.Process(consumer.pid)
    publisher = subprocess.Popen(
        [sys.executable, str(HERE / 'load_publisher.py'), '--duration', str(duration)],
        stdout=subprocess.PIPE, text=True)
    pub_proc = psutil.Process(publisher.pid)
    assert publisher.stdout is not None
    samples: list[tuple[float, float, float]] = []
    done: dict[str, Any] = {}
    for line in publisher.stdout:
        event = json.loads(line)
        if event['event'] in ('start', 'progress'):
            samples.append((time.monotonic(), cpu_seconds(proc), cpu_seconds(pub_proc)))
        elif event['event'] == 'done':
            done = event
        elif event['event'] == 'timeout':
            raise RuntimeError(f'no subscriber matched: {event}')
    publisher.wait(timeout=30)
    (t0, c0, p0), (t1, c1, p1) = samples[0], samples[-1]
    return {'published': done, 'cpu': (c1 - c0) / (t1 - t0),
            'publisher_cpu': (p1 - p0) / (t1 - t0), 'window_s': t1 - t0}


def count_bag(path: Path) -> Counter[str]:
    """Count the messages per topic of a bag."""
    counts: Counter[str] = Counter()
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection in reader.connections:
            counts[connection.topic] += connection.msgcount
    return counts


def main() -> int:
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--duration', type=float, default=20.0)
    parser.add_argument('--storage', default='mcap', choices=['mcap', 'sqlite3'])
    parser.add_argument('--baseline', action='store_true')
    args = parser.parse_args()
    ros2 = shutil.which('ros2')
    if ros2 is None:
        return 'ros2 not on PATH: source sbj_ws/setup.bash'  # type: ignore[return-value]
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))

    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / 'bench'
        recorder = subprocess.Popen([ros2, 'bag', 'record', '-o', str(bag), '-s', args.storage,
                                     *TOPICS], stderr=subprocess.DEVNULL, text=True)
        result = run_load(recorder, args.duration)
        recorder.send_signal(signal.SIGINT)
        rc = recorder.wait(timeout=30)
        counts = count_bag(bag)
        size = sum(p.stat().st_size for p in bag.iterdir())

    published = result['published']
    print(f'ros2 bag record ({args.storage}), {args.duration:.0f} s of 1 kHz JointState + '
          f'100 Hz MarkerArray (10 line strips of 20 points), exit code {rc}')
    for topic, key in TOPICS.items():
        sent, got = published[key], counts[topic]
        print(f'  {topic}: published {sent}, recorded {got}, '
              f'loss {100 * (sent - got) / sent:.3f} %')
    print(f'  recorder CPU {100 * result["cpu"]:.1f} % of one core '
          f'(over {result["window_s"]:.1f} s), publisher CPU '
          f'{100 * result["publisher_cpu"]:.1f} %, bag {size / 2**20:.1f} MiB')

    if args.baseline:
        baseline = subprocess.Popen([sys.executable, '-c', BASELINE], stdout=subprocess.PIPE,
                                    text=True)
        base = run_load(baseline, args.duration)
        baseline.send_signal(signal.SIGINT)
        out, _ = baseline.communicate(timeout=30)
        n_js, n_markers = (int(x) for x in out.split())
        print(f'  baseline (plain rclpy raw subscriber, SingleThreadedExecutor.spin): CPU '
              f'{100 * base["cpu"]:.1f} %, received {n_js} / {base["published"]["js"]} '
              f'JointState, {n_markers} / {base["published"]["markers"]} MarkerArray')
    return 0


if __name__ == '__main__':
    sys.exit(main())
