"""Benchmark the node graph at real time: the critical path hop by hop, CPU and memory.

Starts table_server, deviation_node, commander_node and a plant (sim_node, or driver_node
against its drive emulator) with `ros2 run`, ball on, juggles for --duration-s, and prints:
- the hop table of the critical path from /sbj/trace (sbj_analysis.trace: impact -> sample ->
  deviation -> request -> answer -> plan -> plant), p50/p99/max per hop and in all;
- impacts, fallbacks (with their reasons) and ball drops;
- CPU of each node process (psutil, user+system over the run) and resident memory.
Options: --record runs `ros2 bag record -a` beside the graph (its CPU is shown, not counted in
the graph's); --hogs N starts N busy loops at normal priority (a loaded machine); --priority P
starts the planner nodes and the plant with SCHED_FIFO priority P (0: the normal scheduler).
Run: source sbj_ws/setup.bash && python benchmarks/bench_graph.py --duration-s 60
"""

from __future__ import annotations

import argparse
import itertools
import multiprocessing
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any

import psutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'tests'))
from graph_harness import Graph, Observer, build_tables


def hog() -> None:
    """Burn one core at normal priority until killed."""
    while True:
        pass


def node_process(popen: subprocess.Popen[bytes]) -> psutil.Process:
    """Return the node's process under `ros2 run` (the wheels' bootstrap re-execs a child)."""
    parent = psutil.Process(popen.pid)
    children = parent.children(recursive=True)
    return children[-1] if children else parent


def main() -> int:
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--duration-s', type=float, default=60.0)
    parser.add_argument('--plant', choices=('sim', 'driver'), default='sim')
    parser.add_argument('--record', action='store_true', help='run ros2 bag record -a too')
    parser.add_argument('--hogs', type=int, default=0, help='busy loops at normal priority')
    parser.add_argument('--priority', type=int, default=0,
                        help='SCHED_FIFO priority of the path nodes (0: normal scheduler)')
    parser.add_argument('--keep', action='store_true', help='keep the logs and the bag')
    args = parser.parse_args()
    from sbj_analysis.trace import hop_table, join, records_of, render_hop_table
    from sbj_interfaces.msg import PathTrace
    from sbj_ros.qos import TRACE_QOS

    build_tables([20.0])
    folder = Path(tempfile.mkdtemp(prefix='bench_graph_'))
    graph = Graph(folder)
    observer = Observer()
    traces: list[Any] = []
    lock = threading.Lock()

    def on_trace(msg: PathTrace) -> None:
        with lock:
            traces.append(msg)

    observer.node.create_subscription(PathTrace, '/sbj/trace', on_trace, TRACE_QOS)
    priority = ['-p', f'priority:={args.priority}'] if args.priority else []
    hogs: list[multiprocessing.Process] = []
    recorder: subprocess.Popen[bytes] | None = None
    if args.record:
        recorder = subprocess.Popen(['ros2', 'bag', 'record', '-a', '-o', str(folder / 'bag')],
                                    stdout=(folder / 'record.log').open('wb'),
                                    stderr=subprocess.STDOUT)
    graph.start('tables', 'sbj_planner', 'table_server', '-p', 'amplitudes_deg:=[20.0]',
                *priority)
    graph.start('deviation', 'sbj_planner', 'deviation_node', *priority)
    graph.start('commander', 'sbj_planner', 'commander_node', '-p', 'amplitudes_deg:=[20.0]',
                *priority)
    if args.plant == 'sim':
        graph.start('sim', 'sbj_sim', 'sim_node', '-p', 'encoder_noise_deg:=0.01', *priority)
    else:
        graph.start('driver', 'sbj_driver', 'driver_node', '-p', 'emulate:=true', *priority)
    try:
        observer.wait_for(lambda: bool(observer.balls), 120.0, 'the ball', graph)
        for _ in range(args.hogs):
            process = multiprocessing.Process(target=hog, daemon=True)
            process.start()
            hogs.append(process)
        procs = {name: node_process(popen) for name, popen in graph.procs.items()}
        if recorder is not None:
            procs['recorder'] = node_process(recorder)
        before = {n: p.cpu_times() for n, p in procs.items()}
        first = observer.status()
        with lock:
            traces.clear()
        started = time.monotonic()
        observer.wait_for(lambda: time.monotonic() - started > args.duration_s,
                          args.duration_s + 10, 'the run')
        wall = time.monotonic() - started
        after = {n: p.cpu_times() for n, p in procs.items()}
        rss = {n: p.memory_info().rss / 2**20 for n, p in procs.items()}
        status = observer.status()
        with observer.lock:
            phases = [b.phase for at, b in observer.balls if at >= started]
        with lock:
            records = records_of(traces)
    finally:
        for process in hogs:
            process.kill()
        observer.close()
        codes = graph.stop_all()
        if recorder is not None:
            recorder.send_signal(signal.SIGINT)
            recorder.wait(timeout=30)
    drops = sum(1 for a, b in itertools.pairwise(phases) if b == 2 and a != 2)
    table = hop_table(join(records))
    impacts = status.impact_count - first.impact_count
    fallbacks = status.fallbacks - first.fallbacks
    print(f'{args.plant} plant, {wall:.0f} s at real time, {args.hogs} hog(s), priority '
          f'{args.priority}, record {"on" if args.record else "off"} '
          f'({os.cpu_count()} cores)')
    print(f'{impacts} impacts, {fallbacks} fallbacks ({100.0 * fallbacks / max(impacts, 1):.2f} '
          f'%), last reason: {status.last_fallback_reason or "(none)"}; {drops} ball drop(s); '
          f'exit codes {codes}')
    print(f'trace: {table["impacts"]} impacts joined, {table["complete"]} reached the plant')
    print('\n'.join(render_hop_table(table)))
    total_cpu = 0.0
    total_rss = 0.0
    for name in procs:
        cpu = (after[name].user + after[name].system - before[name].user
               - before[name].system) / wall * 100.0
        if name != 'recorder':
            total_cpu += cpu
            total_rss += rss[name]
        print(f'{name:10s} CPU {cpu:5.1f} % of one core, RSS {rss[name]:6.1f} MiB')
    print(f'{"graph":10s} CPU {total_cpu:5.1f} % of one core, RSS {total_rss:6.1f} MiB '
          '(recorder not counted)')
    if args.keep:
        print(f'logs{" and bag" if args.record else ""} in {folder}')
    else:
        shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
