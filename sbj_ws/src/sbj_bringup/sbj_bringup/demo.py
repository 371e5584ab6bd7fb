"""`ros2 run sbj_bringup demo`: the main job, as a user would run it by hand.

Starts the graph with the simulator (ball on) and the recorder, juggles at 20 deg, steps the
amplitude up and back with `ros2 param set`, takes the ball away and pushes the pendulum
(the paper's V.C), stops every process in order, then analyses the bag. Everything lands in
one timestamped folder: the bag, the node logs, report.md, report.json and the plots.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime
import math
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import threading
import time
from typing import Any

from sbj_bringup.supervisor import Supervisor

PAPER_AMPLITUDES_DEG = (20, 21, 22, 23, 24, 25, 26, 27, 28, 28.5, 29, 29.5, 30)
PUSH_DEVIATION = (math.radians(3.9), math.radians(-53.5))
PUSH_LEAD_S = 0.1


@dataclass(frozen=True)
class Scenario:
    """What the demo does: juggle, step up to a peak amplitude and back, push."""

    juggle_s: float = 60.0
    peak_amplitude_deg: float = 25.0
    hold_s: float = 10.0
    recovery_s: float = 30.0

    @property
    def amplitudes_deg(self) -> list[float]:
        """Return the table amplitudes the scenario passes through."""
        return [a for a in PAPER_AMPLITUDES_DEG if a <= self.peak_amplitude_deg + 1e-9]


def ros2_argv(*args: str) -> list[str]:
    """Return the argv of a `ros2` verb (the stock one on a full ROS install)."""
    ros2 = shutil.which('ros2')
    if ros2 is None:
        raise RuntimeError('no `ros2` command on PATH; source sbj_ws/setup.bash first')
    return [ros2, *args]


class GraphProbe:
    """The demo's own node: sees the graph, the commander's status and the schedule."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from sbj_interfaces.msg import CommanderStatus, ImpactSchedule
        from sbj_interfaces.srv import ApplyPush
        from sbj_ros.qos import COMMAND_QOS, LATCHED_QOS

        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('demo', namespace='/sbj_demo', context=self.context)
        self.lock = threading.Lock()
        self.status: Any = None
        self.schedule: Any = None
        self.node.create_subscription(CommanderStatus, '/sbj/commander/status',
                                      self._set('status'), LATCHED_QOS)
        self.node.create_subscription(ImpactSchedule, '/sbj/impact_schedule',
                                      self._set('schedule'), COMMAND_QOS)
        self.push_client = self.node.create_client(ApplyPush, '/sbj/sim/apply_push')
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def push(self, delta_phi: float, delta_phi_dot: float, at: float) -> str:
        """Push the simulated pendulum at ROS time `at`; return the sim's answer."""
        from sbj_interfaces.srv import ApplyPush
        from sbj_ros.convert import to_time

        future = self.push_client.call_async(ApplyPush.Request(
            delta_phi=delta_phi, delta_phi_dot=delta_phi_dot, at=to_time(at)))
        deadline = time.monotonic() + 5.0
        while not future.done():
            if time.monotonic() > deadline:
                return 'no answer from /sbj/sim/apply_push'
            time.sleep(0.001)
        answer = future.result()
        return answer.message if answer.success else f'refused: {answer.message}'

    def _set(self, name: str) -> Callable[[Any], None]:
        def keep(msg: Any) -> None:
            with self.lock:
                setattr(self, name, msg)
        return keep

    def _spin(self) -> None:
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # the context went down at shutdown
                return

    def node_names(self) -> set[str]:
        """Return the fully qualified node names on the graph."""
        return {f'{ns.rstrip("/")}/{n}' for n, ns in self.node.get_node_names_and_namespaces()}

    def now_s(self) -> float:
        """Return ROS time [s]."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def close(self) -> None:
        """Shut the probe down."""
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self.thread.join(timeout=2)


class Demo:
    """One run of the main job."""

    def __init__(self, out: Path, scenario: Scenario) -> None:
        self.out = out
        self.scenario = scenario
        self.supervisor = Supervisor(out / 'logs', env=dict(os.environ))
        self.probe: GraphProbe | None = None
        self.stop_requested = False

    def say(self, text: str) -> None:
        """Print a progress line."""
        print(f'[demo {time.strftime("%H:%M:%S")}] {text}', flush=True)

    def run_verb(self, *args: str, timeout: float = 30.0) -> str:
        """Run a `ros2` verb as a user would and return its output."""
        result = subprocess.run(ros2_argv(*args), capture_output=True, text=True,
                                timeout=timeout, check=False)
        text = (result.stdout + result.stderr).strip()
        self.say(f'$ ros2 {" ".join(args)}\n    {text}')
        return text

    def wait(self, what: str, timeout_s: float, condition: Callable[[], bool]) -> None:
        """Wait for a condition, failing if a node died or the time ran out."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            if self.stop_requested:
                raise KeyboardInterrupt
            dead = self.supervisor.dead()
            if dead:
                raise RuntimeError(f'{dead[0].name} exited ({dead[0].returncode}) while '
                                   f'waiting for {what}:\n{dead[0].log_tail()}')
            if time.monotonic() > deadline:
                raise RuntimeError(f'timed out after {timeout_s:.0f} s waiting for {what}')
            time.sleep(0.05)

    def sleep(self, seconds: float) -> None:
        """Let the graph run, still watching for dead nodes."""
        end = time.monotonic() + seconds
        self.wait(f'{seconds:.0f} s to pass', seconds + 5.0, lambda: time.monotonic() >= end)

    def status(self) -> Any:
        """Return the commander's latest status."""
        assert self.probe is not None
        with self.probe.lock:
            return self.probe.status

    def build_tables(self) -> None:
        """Build the tables the scenario needs, if missing, with progress."""
        amplitudes = [f'{a:g}' for a in self.scenario.amplitudes_deg]
        self.say(f'tables for {", ".join(amplitudes)} deg (built once, then cached)')
        code = subprocess.call(ros2_argv('run', 'sbj_planner', 'build_tables',
                                         '--amplitudes-deg', *amplitudes, '--missing-only',
                                         '--jobs', '2'))
        if code != 0:
            raise RuntimeError(f'building the tables failed (exit {code})')

    def start_graph(self) -> None:
        """Start the recorder and the nodes, and wait until they are on the graph."""
        amplitudes = '[' + ', '.join(f'{a:.1f}' for a in self.scenario.amplitudes_deg) + ']'
        self.probe = GraphProbe()
        self.supervisor.start('recorder', ros2_argv('bag', 'record', '-o',
                                                    str(self.out / 'bag'), '-a'))
        nodes = [
            ('tables', 'sbj_planner', 'table_server', ['-p', f'amplitudes_deg:={amplitudes}',
                                                       '-p', 'build_missing:=false']),
            ('deviation', 'sbj_planner', 'deviation_node', []),
            ('commander', 'sbj_planner', 'commander_node',
             ['-p', f'amplitudes_deg:={amplitudes}']),
            ('sim', 'sbj_sim', 'sim_node', ['-p', 'encoder_noise_deg:=0.01']),
        ]
        for name, package, executable, args in nodes:
            argv = ros2_argv('run', package, executable)
            if args:
                argv += ['--ros-args', *args]
            self.supervisor.start(name, argv)
        expected = {f'/sbj/{n}' for n, *_ in nodes}
        self.wait('the nodes to come up', 60.0,
                  lambda: expected <= self.probe.node_names())  # type: ignore[union-attr]
        self.say('graph up: ' + ', '.join(sorted(expected)) + ', recording to '
                 f'{self.out / "bag"}')

    def juggle(self) -> None:
        """Juggle at 20 deg, then step to the peak amplitude and back, as a user would."""
        self.wait('the commander to start juggling', 60.0,
                  lambda: self.status() is not None and self.status().mode == 'juggling')
        self.say(f'juggling at 20 deg for {self.scenario.juggle_s:.0f} s')
        self.sleep(self.scenario.juggle_s)
        peak = self.scenario.peak_amplitude_deg
        for target in (peak, 20.0):
            self.run_verb('param', 'set', '/sbj/commander', 'amplitude_deg', f'{target:.1f}')
            self.wait(f'the active amplitude to reach {target:g} deg', 400.0,
                      lambda t=target: abs(self.status().active_amplitude_deg - t) < 1e-6)
            self.say(f'at {target:g} deg after {self.status().impact_count} impacts, '
                     f'{self.status().fallbacks} fallbacks')
            self.sleep(self.scenario.hold_s)

    def push(self) -> None:
        """Take the ball away and push the pendulum as the paper's V.C did.

        The push is timed from the schedule, PUSH_LEAD_S before a nominal impact, so that it
        makes there the deviation the paper measured; the request says when to act, so its
        own latency does not matter.
        """
        self.run_verb('param', 'set', '/sbj/sim', 'ball', 'false')
        self.sleep(3.0)
        assert self.probe is not None
        self.wait('the push service', 10.0, self.probe.push_client.service_is_ready)
        # Wait for a fresh schedule, so the impact it names is most of a half-swing ahead.
        with self.probe.lock:
            seen = self.probe.schedule.impact_index
        self.wait('the next schedule', 5.0,
                  lambda: self.probe.schedule.impact_index != seen)  # type: ignore[union-attr]
        with self.probe.lock:
            schedule = self.probe.schedule
        from sbj_model import juggling_constants, load_params
        from sbj_ros.convert import to_seconds
        from sbj_sim.closed_loop import push_for_deviation

        impact_t = to_seconds(schedule.impact_time)
        period = juggling_constants(load_params(), schedule.amplitude).period
        dphi, dphid = push_for_deviation(period, PUSH_LEAD_S, *PUSH_DEVIATION)
        side = schedule.side
        answer = self.probe.push(side * dphi, side * dphid, impact_t - PUSH_LEAD_S)
        self.say(f'push for a deviation of (3.9 deg, -53.5 deg/s) at the impact '
                 f'{schedule.impact_index}: {answer}; {self.scenario.recovery_s:.0f} s to '
                 'recover')
        self.sleep(self.scenario.recovery_s)

    def stop_graph(self) -> dict[str, int]:
        """Stop the nodes, then the recorder (so it records to the end), in order."""
        codes = {}
        for child in reversed(self.supervisor.children):
            if child.name != 'recorder':
                codes[child.name] = self.supervisor.stop(child)
        for child in self.supervisor.children:
            if child.name == 'recorder':
                codes['recorder'] = self.supervisor.stop(child)
        if self.probe is not None:
            self.probe.close()
            self.probe = None
        self.say('stopped: ' + ', '.join(f'{n} exit {c}' for n, c in codes.items()))
        return codes

    def analyse(self) -> int:
        """Analyse the bag and print the report."""
        self.say('analysing the bag')
        return subprocess.call(ros2_argv('run', 'sbj_analysis', 'analyze',
                                         str(self.out / 'bag'), '--out', str(self.out)))


def main(argv: Sequence[str] | None = None) -> int:
    """Run the main job end to end."""
    parser = argparse.ArgumentParser(prog='ros2 run sbj_bringup demo', description=__doc__)
    parser.add_argument('--out', type=Path, default=None,
                        help='output folder (default: out/demo_<timestamp>)')
    parser.add_argument('--full', action='store_true',
                        help="the paper's V.B: step to 30 deg and back (default 25 deg)")
    parser.add_argument('--juggle-s', type=float, default=60.0)
    args = parser.parse_args(argv)
    out = args.out or Path('out') / datetime.now().strftime('demo_%Y%m%d_%H%M%S')
    if out.exists() and any(out.iterdir()):
        print(f'demo: output folder {out} exists and is not empty; choose another with --out',
              file=sys.stderr)
        return 1
    out.mkdir(parents=True, exist_ok=True)
    scenario = Scenario(juggle_s=args.juggle_s, peak_amplitude_deg=30.0 if args.full else 25.0)
    demo = Demo(out.resolve(), scenario)

    def on_signal(signum: int, _frame: object) -> None:
        demo.stop_requested = True

    signal.signal(signal.SIGTERM, on_signal)
    started = time.monotonic()
    failed = ''
    try:
        demo.build_tables()
        demo.start_graph()
        demo.juggle()
        demo.push()
    except KeyboardInterrupt:
        failed = 'interrupted'
    except (RuntimeError, OSError, subprocess.SubprocessError) as err:
        failed = str(err)
    finally:
        codes = demo.stop_graph()
    if failed:
        print(f'demo: {failed}', file=sys.stderr)
    bad = {n: c for n, c in codes.items() if c != 0}
    if bad:
        print(f'demo: these processes did not exit cleanly: {bad} (logs in {out / "logs"})',
              file=sys.stderr)
    analysis = demo.analyse() if (out / 'bag').exists() else 1
    demo.say(f'done in {time.monotonic() - started:.0f} s; everything is in {out}')
    return 1 if failed or bad or analysis != 0 else 0
