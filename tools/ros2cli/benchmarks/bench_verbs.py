"""Wall time of the `ros2` verbs against a running graph, through the daemon and without it.

Starts sim_node and commander_node (own ROS_DOMAIN_ID, loopback discovery), waits until both
are up, then runs each verb N times through the daemon (started and complete beforehand) and
N times with --no-daemon, and prints the median and the slowest of each; also the first verb
of all, which starts the daemon. `interface show` reads files only (in the daemon column).
Run from a shell with the workspace sourced:

    python tools/ros2cli/benchmarks/bench_verbs.py [--runs 10] [--domain 88]
"""

from __future__ import annotations

import argparse
import os
import platform
import signal
import statistics
import subprocess
import sys
import time

VERBS = [
    ('node list', ['node', 'list']),
    ('topic list', ['topic', 'list']),
    ('service list', ['service', 'list']),
    ('param get', ['param', 'get', '/sbj/commander', 'amplitude_deg']),
    ('param set', ['param', 'set', '/sbj/commander', 'amplitude_deg', '20.0']),
    ('topic info -v', ['topic', 'info', '-v', '/sbj/commander/status']),
    ('node info', ['node', 'info', '/sbj/commander']),
    ('interface show', ['interface', 'show', 'sbj_interfaces/msg/CommanderStatus']),
]
#: Verbs that read files only: no daemon, no --no-daemon (timed on the first path alone).
NO_GRAPH = {'interface show'}


ROS2 = ['ros2']


def timed(argv: list[str]) -> tuple[float, subprocess.CompletedProcess[str]]:
    """Run `ros2 ARGV`; return (wall time [s], the result)."""
    start = time.perf_counter()
    result = subprocess.run([*ROS2, *argv], capture_output=True, text=True, timeout=120,
                            check=False)
    return time.perf_counter() - start, result


def wait_up(proc: subprocess.Popen[str], name: str) -> None:
    """Read the node's output until its start-up line."""
    assert proc.stdout is not None
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            raise SystemExit(f'{name} died at start')
        if ' up' in line:
            return
    raise SystemExit(f'{name} did not start within 60 s')


def main() -> int:
    """Run the benchmark; print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=10, help='runs of each verb and path')
    parser.add_argument('--domain', type=int, default=88, help='ROS_DOMAIN_ID of the graph')
    parser.add_argument('--old-tree', metavar='DIR',
                        help='also time the verbs of the sbj_ros2cli in DIR (another checkout\'s '
                             'tools/ros2cli), without flags: the code before the daemon')
    args = parser.parse_args()
    os.environ['ROS_DOMAIN_ID'] = str(args.domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    subprocess.run(['ros2', 'daemon', 'stop'], capture_output=True, check=False)
    nodes = {
        'sim_node': ['ros2', 'run', 'sbj_sim', 'sim_node'],
        'commander_node': ['ros2', 'run', 'sbj_planner', 'commander_node', '--ros-args', '-p',
                           'amplitudes_deg:=[20.0]'],
    }
    procs = {name: subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                    text=True) for name, argv in nodes.items()}
    try:
        for name, proc in procs.items():
            wait_up(proc, name)
        first_s, result = timed(['node', 'list'])
        listed = result.stdout.split()
        if not {'/sbj/sim', '/sbj/commander'} <= set(listed):
            raise SystemExit(f'the first node list missed nodes: {listed}')
        rows: list[tuple[str, list[float | None]]] = []
        paths: list[tuple[list[str], list[str]]] = [(['ros2'], []), (['ros2'], ['--no-daemon'])]
        if args.old_tree:
            old = [sys.executable, '-c', f'import sys; sys.path.insert(0, {args.old_tree!r}); '
                   'from sbj_ros2cli.main import main; sys.argv[0] = "ros2"; main()']
            paths.append((old, []))
        for label, argv in VERBS:
            row: list[float | None] = []
            for index, (command, extra) in enumerate(paths):
                if label in NO_GRAPH and index > 0:
                    row += [None, None]
                    continue
                ROS2[:] = command
                times = []
                for _ in range(args.runs):
                    seconds, result = timed([*argv, *extra])
                    if result.returncode != 0:
                        raise SystemExit(f'ros2 {" ".join(argv + extra)} failed: '
                                         f'{result.stdout}{result.stderr}')
                    times.append(seconds)
                row += [statistics.median(times), max(times)]
            rows.append((label, row))
        ROS2[:] = ['ros2']
    finally:
        for proc in procs.values():
            proc.send_signal(signal.SIGINT)
        for proc in procs.values():
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
        subprocess.run(['ros2', 'daemon', 'stop'], capture_output=True, check=False)
    print(f'# ros2 verbs against sim_node + commander_node, {args.runs} runs each; '
          f'{platform.node()}, {os.cpu_count()} CPUs, {time.strftime("%Y-%m-%d %H:%M")}')
    print(f'first verb of all (starts the daemon, waits for a complete graph): {first_s:.2f} s')
    old_header = ' before: median [s] | before: max [s] |' if args.old_tree else ''
    print('| verb | daemon median [s] | daemon max [s] | --no-daemon median [s] | '
          '--no-daemon max [s] |' + old_header)
    print('|---|---|---|---|---|' + ('---|---|' if args.old_tree else ''))
    for label, values in rows:
        print(f'| `ros2 {label}` | '
              + ' | '.join('-' if v is None else f'{v:.2f}' for v in values) + ' |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
