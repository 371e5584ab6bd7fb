"""`ros2 run sbj_bringup demo`: the main job, orchestrated."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from datetime import datetime
import os
from pathlib import Path
import shutil
import sys

from sbj_bringup.supervisor import Supervisor

#: The graph in start order: (log name, package, executable, node name).
GRAPH = [
    ('sim', 'sbj_sim', 'sim_node', '/sbj/sim'),
    ('tables', 'sbj_planner', 'table_server', '/sbj/tables'),
    ('deviation', 'sbj_planner', 'deviation_node', '/sbj/deviation'),
    ('commander', 'sbj_planner', 'commander_node', '/sbj/commander'),
]

#: What the main job still lacks, said at the end of every run until it lands.
MISSING = [
    'physics in sim_node, the deviation node, the table service and the commander '
    '(the closed-loop issue)',
    'recording with `ros2 bag record`, the amplitude steps, the push and the analysis '
    '(the main-job issue)',
]


def executable_argv(package: str, executable: str) -> list[str]:
    """Return how to start one executable: `ros2 run` where it exists, else its path."""
    if shutil.which('ros2'):
        return ['ros2', 'run', package, executable]
    from ament_index_python.packages import get_package_prefix

    return [str(Path(get_package_prefix(package)) / 'lib' / package / executable)]


def graph_node_names() -> set[str]:
    """Return the fully qualified node names visible on the graph now."""
    import rclpy

    rclpy.init()
    try:
        probe = rclpy.create_node('demo_probe', namespace='/sbj_demo')
        try:
            names = set()
            deadline_rounds = 20
            for _ in range(deadline_rounds):
                rclpy.spin_once(probe, timeout_sec=0.1)
                names = {f'{ns.rstrip("/")}/{n}' for n, ns in
                         probe.get_node_names_and_namespaces()}
            return names
        finally:
            probe.destroy_node()
    finally:
        rclpy.try_shutdown()


def main(argv: Sequence[str] | None = None) -> int:
    """Start the graph, wait until every node is on it, run the scenario, stop in order."""
    parser = argparse.ArgumentParser(prog='ros2 run sbj_bringup demo', description=__doc__)
    parser.add_argument('--out', type=Path, default=None,
                        help='output folder (default: out/demo_<timestamp>)')
    parser.add_argument('--full', action='store_true',
                        help="the paper's full amplitude sweep to 30 deg and back")
    parser.add_argument('--ready-timeout-s', type=float, default=60.0)
    args = parser.parse_args(argv)

    out = args.out or Path('out') / datetime.now().strftime('demo_%Y%m%d_%H%M%S')
    if out.exists() and any(out.iterdir()):
        print(f'demo: output folder {out} exists and is not empty; choose another with --out',
              file=sys.stderr)
        return 1
    out.mkdir(parents=True, exist_ok=True)
    supervisor = Supervisor(out / 'logs', env=dict(os.environ))
    print(f'demo: output in {out}')
    try:
        for name, package, executable, _ in GRAPH:
            supervisor.start(name, executable_argv(package, executable))
        expected = {node for *_, node in GRAPH}
        ready = supervisor.wait_until(
            args.ready_timeout_s, lambda: expected <= graph_node_names())
        if not ready:
            for child in supervisor.dead() or supervisor.children:
                print(f'--- {child.name} (exit {child.returncode}):\n{child.log_tail()}',
                      file=sys.stderr)
            print('demo: the graph did not come up; logs above and in '
                  f'{out / "logs"}', file=sys.stderr)
            return 1
        print('demo: graph up: ' + ', '.join(sorted(expected)))
    except KeyboardInterrupt:
        print('demo: interrupted, stopping the graph')
    finally:
        codes = supervisor.stop_all()
        print('demo: stopped: ' + ', '.join(f'{n} exit {c}' for n, c in codes.items()))
    print('demo: still missing from the main job:')
    for item in MISSING:
        print(f'  - {item}')
    return 0 if all(code == 0 for code in codes.values()) else 1
