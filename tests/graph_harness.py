"""Start the node graph as separate `ros2 run` processes and watch it from a test node."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
import contextlib
from dataclasses import dataclass, field
import os
from pathlib import Path
import signal
import subprocess
import threading
import time
from typing import Any

AMPLITUDES_DEG = [20.0, 21.0, 22.0, 23.0, 24.0, 25.0]


def ros2(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    """Run a `ros2` verb and capture its output."""
    return subprocess.run(['ros2', *args], capture_output=True, text=True, timeout=timeout,
                          check=False)


def start_executable(package: str, executable: str, *args: str) -> subprocess.Popen[str]:
    """Start a node's installed executable directly, output piped (text).

    Each arg is a parameter (`name:=value`, passed with -p) or, starting with `__`, a
    remapping (`__ns:=/rig2`, passed with -r).
    """
    from ament_index_python.packages import get_package_prefix

    argv = [f'{get_package_prefix(package)}/lib/{package}/{executable}']
    if args:
        argv += ['--ros-args', *[a for p in args
                                 for a in ('-r' if p.startswith('__') else '-p', p)]]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def until_up(proc: subprocess.Popen[str], timeout_s: float = 60.0) -> list[str]:
    """Read a node's output until its start-up line ('... up'); return the lines read."""
    assert proc.stdout is not None
    lines = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if ' up' in line:
            break
    return lines


def build_tables(amplitudes_deg: Sequence[float]) -> None:
    """Make sure the tables exist in the user cache (built once per machine)."""
    result = ros2('run', 'sbj_planner', 'build_tables', '--amplitudes-deg',
                  *[f'{a:g}' for a in amplitudes_deg], '--missing-only', '--quiet',
                  '--jobs', '2', timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr


@dataclass
class Graph:
    """The processes of the graph, each started with `ros2 run`, with logs in a folder."""

    log_dir: Path
    procs: dict[str, subprocess.Popen[bytes]] = field(default_factory=dict)

    def start(self, name: str, package: str, executable: str, *ros_args: str) -> None:
        """Start one node."""
        argv = ['ros2', 'run', package, executable]
        if ros_args:
            argv += ['--ros-args', *ros_args]
        log = (self.log_dir / f'{name}.log').open('ab')
        self.procs[name] = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                            env=dict(os.environ))

    def stop(self, name: str, sig: int = signal.SIGINT) -> int:
        """Stop one node; return its exit code."""
        proc = self.procs.pop(name)
        proc.send_signal(sig)
        try:
            return proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            return proc.wait()

    def stop_all(self) -> dict[str, int]:
        """Stop every node, last started first."""
        return {name: self.stop(name) for name in reversed(list(self.procs))}

    def log(self, name: str) -> str:
        """Return one node's log."""
        return (self.log_dir / f'{name}.log').read_text(errors='replace')


def start_planner(graph: Graph, amplitudes_deg: Sequence[float], *commander_args: str,
                  priority: int = 0) -> None:
    """Start the table server (tables prebuilt), the deviation node and the commander.

    priority: their SCHED_FIFO priority, as `make demo` gives it (0: the normal scheduler).
    """
    amplitudes = '[' + ', '.join(f'{a:.1f}' for a in amplitudes_deg) + ']'
    scheduled = ('-p', f'priority:={priority}') if priority else ()
    graph.start('tables', 'sbj_planner', 'table_server', '-p', f'amplitudes_deg:={amplitudes}',
                '-p', 'build_missing:=false', *scheduled)
    graph.start('deviation', 'sbj_planner', 'deviation_node', *scheduled)
    graph.start('commander', 'sbj_planner', 'commander_node', '-p',
                f'amplitudes_deg:={amplitudes}', *commander_args, *scheduled)


class Observer:
    """A test node in its own context and thread that records what the graph publishes."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from sbj_interfaces.msg import BallState, CommanderStatus, ImpactDeviation, PathTrace
        from sbj_ros.qos import COMMAND_QOS, LATCHED_QOS, STATE_QOS, TRACE_QOS

        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('observer', namespace='/sbj_test', context=self.context)
        self.lock = threading.Lock()
        self.deviations: list[tuple[float, Any]] = []
        self.statuses: list[tuple[float, Any]] = []
        self.balls: list[tuple[float, Any]] = []
        self.traces: list[tuple[float, Any]] = []
        self.node.create_subscription(ImpactDeviation, '/sbj/impact_deviation',
                                      self._keep(self.deviations), COMMAND_QOS)
        self.node.create_subscription(CommanderStatus, '/sbj/commander/status',
                                      self._keep(self.statuses), LATCHED_QOS)
        self.node.create_subscription(BallState, '/sbj/ball_state', self._keep(self.balls),
                                      STATE_QOS)
        self.node.create_subscription(PathTrace, '/sbj/trace', self._keep(self.traces),
                                      TRACE_QOS)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _keep(self, into: list[tuple[float, Any]]) -> Callable[[Any], None]:
        def keep(msg: Any) -> None:
            with self.lock:
                into.append((time.monotonic(), msg))
        return keep

    def _spin(self) -> None:
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # the context went down under us at shutdown
                return

    def traced_paths(self, since: float) -> list[Any]:
        """Return the critical paths joined from the trace records kept since `since`."""
        from sbj_analysis.trace import join, records_of

        with self.lock:
            messages = [m for t, m in self.traces if t >= since]
        return join(records_of(messages))

    def status(self) -> Any | None:
        """Return the latest commander status."""
        with self.lock:
            return self.statuses[-1][1] if self.statuses else None

    def wait_for(self, condition: Callable[[], bool], timeout_s: float, what: str,
                 graph: Graph | None = None) -> None:
        """Poll a condition (the graph runs in other processes); fail naming what is missing."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                logs = '' if graph is None else '\n'.join(
                    f'--- {n}:\n{graph.log(n)[-3000:]}' for n in graph.procs)
                raise AssertionError(f'timed out after {timeout_s} s waiting for {what}\n{logs}')
            time.sleep(0.05)

    def close(self) -> None:
        """Shut the observer down."""
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self.thread.join(timeout=2)


@contextlib.contextmanager
def observed_graph(log_dir: Path) -> Iterator[tuple[Graph, Observer]]:
    """Yield an empty graph and its observer; on exit stop every node, which must exit 0."""
    graph = Graph(log_dir)
    observer = Observer()
    try:
        yield graph, observer
    finally:
        observer.close()
        codes = graph.stop_all()
    assert all(code == 0 for code in codes.values()), codes


#: Every hop of a path answered by the table, from the sample to the plant.
TABLE_PATH_HOPS = ('sample_measured', 'sample_received', 'deviation_published',
                   'deviation_received', 'request_sent', 'request_received', 'answer_ready',
                   'answer_received', 'plan_published', 'plan_received', 'plan_queued')


def check_traced_paths(observer: Observer, since: float, plant: str, impacts: int) -> str:
    """Assert the trace covers every impact since `since` end to end; return its hop table."""
    from sbj_analysis.trace import hop_table, render_hop_table

    paths = observer.traced_paths(since)[1:-2]  # the first and last may be cut by the window
    assert len(paths) >= impacts, f'only {len(paths)} traced impacts'
    for path in paths:
        assert sorted(set(path.nodes)) == sorted({'deviation', 'commander', 'tables', plant}), \
            path
        assert [h for h in TABLE_PATH_HOPS if h in path.times] == list(TABLE_PATH_HOPS), path
        times = [path.times[h] for h in TABLE_PATH_HOPS[1:]]
        assert times == sorted(times), path  # the hops of one clock come in path order
        assert path.impact_ns < path.times['deviation_published'] < path.times['plan_queued']
    return '\n'.join(render_hop_table(hop_table(paths)))
