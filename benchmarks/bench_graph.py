"""Benchmark the node graph at real time: latency, CPU and memory of every node.

Starts table_server, deviation_node, commander_node and sim_node with `ros2 run` (ball on),
juggles for --duration-s, and prints:
- the latency from each nominal impact to the arrival of the trajectory that follows it
  (measured by a subscriber in this process, as the sim would receive it: arrival time minus
  (trajectory start - tau)), p50/p99/max;
- CPU of each node process (psutil, user+system over the run) and resident memory.
Run: source sbj_ws/setup.bash && python benchmarks/bench_graph.py --duration-s 60
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
import tempfile
import threading
import time

import numpy as np
import psutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'tests'))
from graph_harness import Graph, Observer, build_tables


def main() -> int:
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--duration-s', type=float, default=60.0)
    args = parser.parse_args()
    from sbj_model import load_params
    from sbj_ros.convert import to_seconds
    from sbj_ros.qos import COMMAND_QOS
    from trajectory_msgs.msg import JointTrajectory

    tau = load_params().tau
    build_tables([20.0])
    graph = Graph(Path(tempfile.mkdtemp(prefix='bench_graph_')))
    observer = Observer()
    latencies: list[float] = []
    lock = threading.Lock()

    def on_trajectory(msg: JointTrajectory) -> None:
        arrived = observer.node.get_clock().now().nanoseconds * 1e-9
        with lock:
            latencies.append(arrived - (to_seconds(msg.header.stamp) - tau))

    observer.node.create_subscription(JointTrajectory, '/sbj/paddle_trajectory', on_trajectory,
                                      COMMAND_QOS)
    graph.start('tables', 'sbj_planner', 'table_server', '-p', 'amplitudes_deg:=[20.0]')
    graph.start('deviation', 'sbj_planner', 'deviation_node')
    graph.start('commander', 'sbj_planner', 'commander_node', '-p', 'amplitudes_deg:=[20.0]')
    graph.start('sim', 'sbj_sim', 'sim_node', '-p', 'encoder_noise_deg:=0.01')
    try:
        observer.wait_for(lambda: bool(observer.balls), 90.0, 'the ball', graph)
        procs = {}
        for name, popen in graph.procs.items():
            # `ros2 run` is a parent; the node is its child (the wheels' bootstrap re-execs).
            parent = psutil.Process(popen.pid)
            children = parent.children(recursive=True)
            procs[name] = children[-1] if children else parent
        before = {n: p.cpu_times() for n, p in procs.items()}
        with lock:
            latencies.clear()
        started = time.monotonic()
        observer.wait_for(lambda: time.monotonic() - started > args.duration_s,
                          args.duration_s + 10, 'the run')
        wall = time.monotonic() - started
        after = {n: p.cpu_times() for n, p in procs.items()}
        rss = {n: p.memory_info().rss / 2**20 for n, p in procs.items()}
        status = observer.status()
        with lock:
            lat = np.array(latencies[1:]) * 1000.0  # the first follows the approach
    finally:
        observer.close()
        graph.stop_all()
    print(f'graph at real time for {wall:.0f} s: {status.impact_count} impacts, '
          f'{status.fallbacks} fallbacks')
    print(f'impact -> trajectory arrival: n={lat.size} p50 {np.percentile(lat, 50):.2f} ms, '
          f'p99 {np.percentile(lat, 99):.2f} ms, max {lat.max():.2f} ms')
    total_cpu = 0.0
    for name in procs:
        cpu = (after[name].user + after[name].system - before[name].user
               - before[name].system) / wall * 100.0
        total_cpu += cpu
        print(f'{name:10s} CPU {cpu:5.1f} % of one core, RSS {rss[name]:6.1f} MiB')
    print(f'{"graph":10s} CPU {total_cpu:5.1f} % of one core, RSS {sum(rss.values()):6.1f} MiB')
    return 0


if __name__ == '__main__':
    sys.exit(main())
