"""Benchmark the node graph at real time: the critical path hop by hop, CPU and memory.

Starts table_server, deviation_node, commander_node and a plant (sim_node, or driver_node
against its drive emulator) with `ros2 run`, ball on, juggles for --duration-s, and prints:
- the hop table of the critical path from /sbj/trace (sbj_analysis.trace: impact -> sample ->
  deviation -> request -> answer -> plan -> plant), p50/p99/max per hop and in all;
- impacts, fallbacks (with their reasons) and ball drops;
- CPU of each node process (psutil, user+system over the run) and resident memory.
Options: --record runs `ros2 bag record -a` beside the graph (its CPU is shown, not counted in
the graph's); --foxglove runs the Foxglove bridge with a WebSocket client subscribed to every
channel it advertises, as the Foxglove app with the shipped layout would be (the bridge's CPU
and the messages it forwarded are shown, not counted in the graph's); --hogs N starts N busy
loops at normal priority (a loaded machine); --priority P starts the planner nodes and the plant
with SCHED_FIFO priority P (0: the normal scheduler).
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


class FoxgloveApp:
    """A WebSocket client of the bridge that subscribes to every channel and counts frames."""

    def __init__(self, port: int) -> None:
        from websockets.sync.client import connect

        self.ws = connect(f'ws://127.0.0.1:{port}', subprotocols=['foxglove.sdk.v1'],
                          max_size=None, open_timeout=20)
        self.frames = 0
        self.subscribed: set[int] = set()
        self.running = True
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        import json

        while self.running:
            try:
                message = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:  # the connection closed at the end of the run
                return
            if isinstance(message, bytes):
                self.frames += 1
                continue
            parsed = json.loads(message)
            if parsed['op'] == 'advertise':
                new = [c['id'] for c in parsed['channels'] if c['id'] not in self.subscribed]
                self.subscribed.update(new)
                self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                    {'id': c, 'channelId': c} for c in new]}))

    def close(self) -> None:
        """Disconnect."""
        self.running = False
        self.ws.close()
        self.thread.join(timeout=2)


def bridge_port(graph: Graph, timeout_s: float = 60.0) -> int:
    """Return the port the bridge announced in its log."""
    import re

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = re.search(r'ws://127\.0\.0\.1:(\d+)', graph.log('bridge'))
        if found:
            return int(found.group(1))
        time.sleep(0.1)
    raise RuntimeError(f'the bridge did not come up:\n{graph.log("bridge")}')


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
    parser.add_argument('--foxglove', action='store_true',
                        help='run the Foxglove bridge with a client subscribed to everything')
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
    app: FoxgloveApp | None = None
    if args.foxglove:
        graph.start('bridge', 'sbj_bringup', 'foxglove_bridge', '-p', 'port:=0')
    try:
        observer.wait_for(lambda: bool(observer.balls), 120.0, 'the ball', graph)
        if args.foxglove:
            app = FoxgloveApp(bridge_port(graph))
            observer.wait_for(lambda: len(app.subscribed) >= 8, 30.0,  # type: ignore
                              'the app to subscribe to the graph\'s channels', graph)
        for _ in range(args.hogs):
            process = multiprocessing.Process(target=hog, daemon=True)
            process.start()
            hogs.append(process)
        procs = {name: node_process(popen) for name, popen in graph.procs.items()}
        if recorder is not None:
            procs['recorder'] = node_process(recorder)
        before = {n: p.cpu_times() for n, p in procs.items()}
        first = observer.status()
        frames_before = app.frames if app is not None else 0
        with lock:
            traces.clear()
        started = time.monotonic()
        observer.wait_for(lambda: time.monotonic() - started > args.duration_s,
                          args.duration_s + 10, 'the run')
        wall = time.monotonic() - started
        after = {n: p.cpu_times() for n, p in procs.items()}
        rss = {n: p.memory_info().rss / 2**20 for n, p in procs.items()}
        status = observer.status()
        frames = (app.frames - frames_before) if app is not None else 0
        with observer.lock:
            phases = [b.phase for at, b in observer.balls if at >= started]
        with lock:
            records = records_of(traces)
    finally:
        if app is not None:
            app.close()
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
        if name not in ('recorder', 'bridge'):
            total_cpu += cpu
            total_rss += rss[name]
        print(f'{name:10s} CPU {cpu:5.1f} % of one core, RSS {rss[name]:6.1f} MiB')
    print(f'{"graph":10s} CPU {total_cpu:5.1f} % of one core, RSS {total_rss:6.1f} MiB '
          '(recorder and bridge not counted)')
    if app is not None:
        print(f'bridge: {frames / wall:.0f} messages/s forwarded to the app on '
              f'{len(app.subscribed)} channels')
    if args.keep:
        print(f'logs{" and bag" if args.record else ""} in {folder}')
    else:
        shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
