"""`ros2 run sbj_bringup demo`: the main job, as a user would run it by hand.

Starts the graph with the simulator (ball on) and the recorder, juggles at 20 deg, steps the
amplitude up and back with `ros2 param set`, takes the ball away and pushes the pendulum
(the paper's V.C), stops every process in order, then analyses the bag. The Foxglove bridge
runs beside the graph (the demo prints where to connect the app). Everything lands in one
timestamped folder: the bag, the node logs, report.md, report.json, report.html and the plots.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime
import functools
import math
import os
from pathlib import Path
import re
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
#: The push request is sent at least this long before the push acts [s]; an impact closer than
#: that is skipped for the one a half-swing later.
PUSH_REQUEST_LEAD_S = 0.3
#: The nodes' `priority` the demo gives: above every normal process, below the driver's cycle
#: and the kernel's own real-time threads. Where not permitted, the nodes warn and run normally.
DEFAULT_PRIORITY = 5
#: Pushes tried (each at a later impact) before the step counts as not done.
PUSH_ATTEMPTS = 3
#: The Foxglove bridge's port in the demo (the bridge's own default).
DEFAULT_FOXGLOVE_PORT = 8765


class StepError(RuntimeError):
    """A step of the main job did not happen; the message names it and says why."""


@dataclass(frozen=True)
class Scenario:
    """What the demo does: juggle, step up to a peak amplitude and back, push."""

    juggle_s: float = 60.0
    peak_amplitude_deg: float = 25.0
    hold_s: float = 10.0
    recovery_s: float = 30.0
    push_request_lead_s: float = PUSH_REQUEST_LEAD_S
    #: SCHED_FIFO priority of the nodes on the critical path (0: the normal scheduler).
    priority: int = DEFAULT_PRIORITY
    #: Port of the Foxglove bridge (0: any free one; None: no bridge).
    foxglove_port: int | None = DEFAULT_FOXGLOVE_PORT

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
        from rclpy.utilities import try_shutdown

        self.executor.shutdown()
        self.node.destroy_node()
        try_shutdown(context=self.context)
        self.thread.join(timeout=2)


class Demo:
    """One run of the main job."""

    def __init__(self, out: Path, scenario: Scenario) -> None:
        self.out = out
        self.scenario = scenario
        self.supervisor = Supervisor(out / 'logs', env=dict(os.environ))
        self.probe: GraphProbe | None = None
        self.stop_requested = False
        #: Every step attempted: (name, happened, detail), for the report and the exit code.
        self.steps: list[tuple[str, bool, str]] = []

    def step(self, name: str, happened: bool, detail: str) -> None:
        """Record a step; one that did not happen stops the demo with its name."""
        self.steps.append((name, happened, detail))
        if not happened:
            raise StepError(f'step "{name}" did not happen: {detail}')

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

    def active_amplitude_is(self, amplitude_deg: float) -> bool:
        """Say whether the commander juggles at this amplitude now."""
        return bool(abs(self.status().active_amplitude_deg - amplitude_deg) < 1e-6)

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
        priority = ['-p', f'priority:={self.scenario.priority}']
        for name, package, executable, args in nodes:
            argv = [*ros2_argv('run', package, executable), '--ros-args', *args, *priority]
            self.supervisor.start(name, argv)
        expected = {f'/sbj/{n}' for n, *_ in nodes}
        self.wait('the nodes to come up', 60.0,
                  lambda: expected <= self.probe.node_names())  # type: ignore[union-attr]
        self.say('graph up: ' + ', '.join(sorted(expected)) + ', recording to '
                 f'{self.out / "bag"}')
        if self.scenario.foxglove_port is not None:
            self.start_foxglove_bridge(self.scenario.foxglove_port)

    def start_foxglove_bridge(self, port: int) -> None:
        """Start the Foxglove bridge and say where to connect the app."""
        child = self.supervisor.start('foxglove_bridge', [
            *ros2_argv('run', 'sbj_bringup', 'foxglove_bridge'), '--ros-args',
            '-p', f'port:={port}'])
        found: list[str] = []

        def announced() -> bool:
            found[:] = re.findall(r'ws://[0-9.]+:\d+', child.log_tail(5))
            return bool(found)
        try:
            self.wait('the Foxglove bridge', 30.0, announced)
        except RuntimeError as err:
            raise RuntimeError(f'{err}\n(another bridge or demo on port {port}? choose '
                               'another with --foxglove-port N, or --no-foxglove)') from err
        self.say(f'live view: in the Foxglove app, Open connection -> Foxglove WebSocket -> '
                 f'{found[0]}; layout: sbj_ws/src/sbj_bringup/config/foxglove_layout.json '
                 '(--no-foxglove: without the bridge)')

    def juggle(self) -> None:
        """Juggle at 20 deg, then step to the peak amplitude and back, as a user would."""
        self.wait('the commander to start juggling', 60.0,
                  lambda: self.status() is not None and self.status().mode == 'juggling')
        self.say(f'juggling at 20 deg for {self.scenario.juggle_s:.0f} s')
        self.sleep(self.scenario.juggle_s)
        self.step('juggle at 20 deg', True, f'{self.status().impact_count} impacts')
        peak = self.scenario.peak_amplitude_deg
        for target in (peak, 20.0):
            answer = self.run_verb('param', 'set', '/sbj/commander', 'amplitude_deg',
                                   f'{target:.1f}')
            if answer != 'Set parameter successful':
                self.step(f'step to {target:g} deg', False, answer)
            self.wait(f'the active amplitude to reach {target:g} deg', 400.0,
                      functools.partial(self.active_amplitude_is, target))
            self.say(f'at {target:g} deg after {self.status().impact_count} impacts, '
                     f'{self.status().fallbacks} fallbacks')
            self.step(f'step to {target:g} deg', True,
                      f'reached at impact {self.status().impact_count}')
            self.sleep(self.scenario.hold_s)

    def push(self) -> None:
        """Take the ball away and push the pendulum as the paper's V.C did.

        The push is timed from the schedule, PUSH_LEAD_S before a nominal impact, so that it
        makes there the deviation the paper measured; the request says when to act, so its
        own latency does not matter.
        """
        answer = self.run_verb('param', 'set', '/sbj/sim', 'ball', 'false')
        self.step('take the ball away', answer == 'Set parameter successful', answer)
        self.sleep(3.0)
        assert self.probe is not None
        self.wait('the push service', 10.0, self.probe.push_client.service_is_ready)
        from sbj_model import juggling_constants, load_params
        from sbj_ros.convert import to_seconds
        from sbj_sim.closed_loop import push_for_deviation

        params = load_params()
        refusals = []
        for _ in range(PUSH_ATTEMPTS):
            # A fresh schedule names an impact most of a half-swing ahead; one too close for
            # the request to arrive in time gives way to the impact after it.
            with self.probe.lock:
                seen = self.probe.schedule.impact_index
            self.wait('the next schedule', 5.0,
                      lambda s=seen: self.probe.schedule.impact_index != s)  # type: ignore
            with self.probe.lock:
                schedule = self.probe.schedule
            constants = juggling_constants(params, schedule.amplitude)
            impact_t, side, index = to_seconds(schedule.impact_time), schedule.side, \
                schedule.impact_index
            # The earliest of the last, this and the next impact whose push acts at least the
            # request lead after now (a negative lead picks one whose push time is past).
            now = self.probe.now_s()
            for k in (-1, 0, 1):
                t_k = impact_t + k * constants.flight_time
                if t_k - PUSH_LEAD_S - now >= self.scenario.push_request_lead_s:
                    impact_t, side, index = t_k, side * (-1) ** abs(k), index + k
                    break
            else:
                impact_t, side, index = impact_t + constants.flight_time, -side, index + 1
            dphi, dphid = push_for_deviation(constants.period, PUSH_LEAD_S, *PUSH_DEVIATION)
            lead = impact_t - PUSH_LEAD_S - self.probe.now_s()
            answer = self.probe.push(side * dphi, side * dphid, impact_t - PUSH_LEAD_S)
            self.say(f'push for a deviation of (3.9 deg, -53.5 deg/s) at the impact {index} '
                     f'(requested {lead:.2f} s ahead): {answer}')
            if not answer.startswith(('refused', 'no answer')):
                self.step('push (V.C)', True, f'at impact {index}: {answer}')
                self.sleep(self.scenario.recovery_s)
                return
            refusals.append(answer)
        self.step('push (V.C)', False, f'{PUSH_ATTEMPTS} attempts: ' + '; '.join(refusals))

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

    def report_steps(self, analysis: int) -> None:
        """Print every step attempted and whether it happened; write steps.json."""
        self.steps.append(('analyse the bag', analysis == 0, f'exit {analysis}'))
        lines = [f'  {"done" if ok else "NOT DONE":8s} {name}: {detail}'
                 for name, ok, detail in self.steps]
        self.say('steps:\n' + '\n'.join(lines))
        import json

        path = self.out / 'steps.json'
        tmp = path.with_suffix('.json.tmp')
        tmp.write_text(json.dumps([{'step': n, 'happened': ok, 'detail': d}
                                   for n, ok, d in self.steps], indent=2) + '\n')
        tmp.replace(path)

    def analyse(self) -> int:
        """Analyse the bag and print the report."""
        self.say('analysing the bag')
        return subprocess.call(ros2_argv('run', 'sbj_analysis', 'analyze',
                                         str(self.out / 'bag'), '--out', str(self.out),
                                         '--html'))


def main(argv: Sequence[str] | None = None) -> int:
    """Run the main job end to end."""
    parser = argparse.ArgumentParser(prog='ros2 run sbj_bringup demo', description=__doc__)
    parser.add_argument('--out', type=Path, default=None,
                        help='output folder (default: out/demo_<timestamp>)')
    parser.add_argument('--full', action='store_true',
                        help="the paper's V.B: step to 30 deg and back (default 25 deg)")
    parser.add_argument('--juggle-s', type=float, default=60.0,
                        help='juggling at 20 deg before the amplitude steps [s]')
    parser.add_argument('--peak-amplitude-deg', type=float, default=None,
                        help='the amplitude to step to and back (default 25, --full 30)')
    parser.add_argument('--hold-s', type=float, default=10.0,
                        help='time at each amplitude after a step [s]')
    parser.add_argument('--recovery-s', type=float, default=30.0,
                        help='time after the push to recover [s]')
    parser.add_argument('--push-request-lead-s', type=float, default=PUSH_REQUEST_LEAD_S,
                        help='send the push request at least this long before it acts [s]; '
                        'negative: it may act that long in the past, which the simulator '
                        'refuses (how the tests make the push impossible)')
    parser.add_argument('--priority', type=int, default=DEFAULT_PRIORITY,
                        help='SCHED_FIFO priority of the nodes (1-90; 0: the normal '
                        'scheduler); without the permission the nodes warn and run normally')
    parser.add_argument('--foxglove-port', type=int, default=DEFAULT_FOXGLOVE_PORT,
                        help='port of the Foxglove bridge on 127.0.0.1 (0: any free port; '
                        'the demo prints the address)')
    parser.add_argument('--no-foxglove', action='store_true',
                        help='run without the Foxglove bridge')
    args = parser.parse_args(argv)
    if not 0 <= args.foxglove_port <= 65535:
        parser.error(f'--foxglove-port must be 0 (any free port) to 65535, got '
                     f'{args.foxglove_port}')
    if not 0 <= args.priority <= 90:
        parser.error(f'--priority must be 0 (normal scheduler) to 90, got {args.priority}')
    peak = args.peak_amplitude_deg or (30.0 if args.full else 25.0)
    if peak not in PAPER_AMPLITUDES_DEG or peak <= 20.0:
        parser.error(f'--peak-amplitude-deg must be one of the table amplitudes above 20 deg '
                     f'({", ".join(f"{a:g}" for a in PAPER_AMPLITUDES_DEG[1:])}), got {peak:g}')
    for name in ('juggle_s', 'hold_s', 'recovery_s'):
        if not (math.isfinite(getattr(args, name)) and getattr(args, name) >= 0.0):
            parser.error(f'--{name.replace("_", "-")} must be a finite time >= 0')
    out = args.out or Path('out') / datetime.now().strftime('demo_%Y%m%d_%H%M%S')
    if out.exists() and any(out.iterdir()):
        print(f'demo: output folder {out} exists and is not empty; choose another with --out',
              file=sys.stderr)
        return 1
    out.mkdir(parents=True, exist_ok=True)
    scenario = Scenario(juggle_s=args.juggle_s, peak_amplitude_deg=peak, hold_s=args.hold_s,
                        recovery_s=args.recovery_s,
                        push_request_lead_s=args.push_request_lead_s, priority=args.priority,
                        foxglove_port=None if args.no_foxglove else args.foxglove_port)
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
    demo.report_steps(analysis)
    demo.say(f'done in {time.monotonic() - started:.0f} s; everything is in {out}')
    if failed:
        print(f'demo: FAILED: {failed}', file=sys.stderr)
    return 1 if failed or bad or analysis != 0 else 0
