"""The real robot: CiA 402 linear motor and pendulum encoder over CANopen, in place of sim_node.

A thin node: it declares the parameters, reads them into a `DriverConfig`, starts the CAN side
(`sbj_driver.host`: by default in a process of its own) and converts between messages and the
core's types. /sbj/paddle_trajectory goes down to the controller; /sbj/joint_states, with
``emulate:=true`` /sbj/ball_state, and /diagnostics (1 Hz) come up; ~/reset_fault leaves FAULT.
"""

from __future__ import annotations

from collections.abc import Sequence
import faulthandler
import gc
import json
import math
import signal
import sys
import threading
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from sbj_interfaces.msg import BallState, ImpactSchedule, PathTrace
from sbj_model import ModelError, juggling_constants, load_params
from sbj_model.limits import PaddleLimits
from sbj_ros.claims import PLANT_ROLE, claim_before_acting
from sbj_ros.convert import joint_state, raw_trajectory_knots, to_seconds, to_time
from sbj_ros.node_main import NAMESPACE, StartupError, released_on_failure, teardown_watchdog
from sbj_ros.params import declare, declare_priority
from sbj_ros.qos import COMMAND_QOS, STATE_QOS
from sbj_ros.trace import PathTracer
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from sbj_driver.config import AUX_POSITION_INDEX, CanConfig, DriverConfig, EncoderSource
from sbj_driver.controller import FinalReport, JointSample
from sbj_driver.errors import DriverError
from sbj_driver.host import DriverHost, make_host
from sbj_driver.runtime import DriverStatus, EmulationSettings

__all__ = ['DriverNode', 'main']

EMULATED_WATCHDOG_SILENT_CYCLES = 100
"""The silence watchdog's default with emulate:=true. The emulated drive runs in the cycle's
process on a shared machine: when the machine stops its thread for 20 ms while the master runs
on (measured: stalls of 10-75 ms, docs/benchmarks.md), it answers nothing until it has caught
up, which a real drive never does. 0.1 s still stops a silent emulator."""


class DriverNode(Node):
    """Hardware driver in place of the simulator (or, emulate:=true, against the emulator)."""

    @released_on_failure
    def __init__(self, **kwargs: Any) -> None:
        super().__init__('driver', namespace=NAMESPACE, **kwargs)
        self._declare_parameters()
        config, emulation, host_kind, priority = self._read_parameters()
        # One plant per graph (sbj_ros.claims): a duplicate must not touch the drive at all,
        # so the claims of the running nodes are awaited before anything else.
        self.refusal: str | None = None
        self.failed = threading.Event()  # the CAN side died or a duplicate: main() ends the node
        self.claim = claim_before_acting(self, PLANT_ROLE, self._refuse)
        keep_all = bool(self.get_parameter('timing_records').value)
        self.config = config
        self._state_pub = self.create_publisher(JointState, 'joint_states', STATE_QOS)
        # /diagnostics is an event stream that should arrive: reliable, depth 10.
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', COMMAND_QOS)
        on_ball = None
        self._ball_pub: Any = None
        self._ball_phase: int | None = None  # of the last ball published
        self._ball_pending = False
        if emulation is not None and self.get_parameter('emulator_ball').value:
            # The emulator's extra, as the simulator's: the ball of the emulated plant.
            self._ball_type = BallState
            self._ball_pub = self.create_publisher(BallState, 'ball_state', STATE_QOS)
            on_ball = self._publish_ball
        self.host: DriverHost = make_host(host_kind, config, emulation,
                                          on_sample=self._publish_sample,
                                          on_event=self._log_event, on_ball=on_ball,
                                          cycle_priority=priority, keep_all=keep_all)
        self._unparsed_trajectories = 0  # rejected before the CAN side saw them
        self._last_status: DriverStatus | None = None
        self.tracer = PathTracer(self, 'driver')
        # The schedule: a sample right after each nominal impact, and the emulated ball.
        self.create_subscription(ImpactSchedule, 'impact_schedule', self._on_schedule,
                                 COMMAND_QOS)
        # Raw: the commander's trajectories are read by numpy (sbj_ros.trajectory_cdr).
        self.create_subscription(JointTrajectory, 'paddle_trajectory', self._on_trajectory,
                                 COMMAND_QOS, raw=True)
        self.create_service(Trigger, '~/reset_fault', self._on_reset_fault)
        self.create_timer(1.0, self._publish_diagnostics)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # Last: once the drive is up nothing here may fail and leave it running unattended.
        try:
            self.host.start()
        except DriverError as err:
            raise StartupError(str(err)) from err
        declare_priority(self)
        self.get_logger().info(
            f'driver up: {host_kind} host, {config.cycle_rate_hz} Hz SYNC, '
            f'{"emulated drive" if emulation else f"{config.can.interface}:{config.can.channel}"}'
            f', drive node {config.drive_node_id}, pendulum from {config.encoder_source.value}')

    # ---- parameters

    def _declare_parameters(self) -> None:
        d = DriverConfig()
        declare(self, 'model_params_file', '',
                'Model parameter file (stroke, v_max, u_max); empty: the nominal file of '
                'sbj_model.', read_only=True)
        declare(self, 'can_interface', 'socketcan', 'python-can interface (socketcan, pcan, '
                'kvaser, ...); ignored with emulate:=true.', read_only=True)
        declare(self, 'can_channel', 'can0', 'python-can channel; ignored with emulate:=true.',
                read_only=True)
        declare(self, 'can_bitrate', 1_000_000, 'CAN bitrate [bit/s] for interfaces that set '
                'it (not socketcan: ip link sets it).', low=10_000, high=1_000_000,
                read_only=True)
        emulate = declare(self, 'emulate', False, 'Run against the built-in drive emulator on '
                          'a private virtual bus.', read_only=True).value
        declare(self, 'cycle_rate_hz', d.cycle_rate_hz, 'SYNC rate of the CAN cycle [Hz].',
                low=100, high=2000, read_only=True)
        declare(self, 'publish_rate_hz', d.publish_rate_hz, 'Rate of /sbj/joint_states [Hz], '
                'decimated from the cycle.', low=10.0, high=1000.0)
        declare(self, 'cycle_host', 'process', "Where the CAN cycle runs: 'process' (its own) "
                "or 'thread' (a thread of this process).", read_only=True)
        declare(self, 'cycle_priority', 10, 'SCHED_FIFO priority of the CAN cycle and its bus '
                'threads (0: normal scheduling; refused without an rtprio limit, then normal).',
                low=0, high=99, read_only=True)
        declare(self, 'timing_records', False, 'Keep the timing of every cycle (benchmarks: '
                'sbj_driver/benchmarks/bench_cycle.py).', read_only=True)
        declare(self, 'drive_node_id', d.drive_node_id, 'CANopen node id of the drive.',
                low=1, high=127, read_only=True)
        declare(self, 'encoder_node_id', d.encoder_node_id, 'CANopen node id of the pendulum '
                'encoder (encoder_source canopen_encoder).', low=1, high=127, read_only=True)
        declare(self, 'encoder_source', d.encoder_source.value, "Pendulum angle from "
                "'canopen_encoder' (CiA 406, 0x6004) or 'drive_aux' (the drive's auxiliary "
                'encoder input).', read_only=True)
        declare(self, 'encoder_counts_per_rev', d.encoder_counts_per_rev, 'Pendulum encoder '
                'counts per revolution (single-turn reading wraps here).', low=4, high=2**31,
                read_only=True)
        declare(self, 'encoder_zero_offset_counts', d.encoder_zero_offset_counts, 'Encoder '
                'reading with the pendulum hanging (phi = 0).', low=0, high=2**31,
                read_only=True)
        declare(self, 'paddle_counts_per_meter', d.paddle_counts_per_meter, 'Drive position '
                'units per metre of paddle travel.', low=1, high=10**9, read_only=True)
        declare(self, 'paddle_zero_offset_counts', d.paddle_zero_offset_counts, 'Drive '
                'position at z_p = 0.', low=-(2**31), high=2**31 - 1, read_only=True)
        declare(self, 'drive_aux_object', AUX_POSITION_INDEX, 'Object index of the drive\'s '
                'auxiliary encoder position (manufacturer specific; 0x20A0 = 8352).',
                low=0x2000, high=0x5FFF, read_only=True)
        declare(self, 'eds_drive', '', "EDS file of the drive; empty: the shipped "
                'share/sbj_driver/eds/sbj_drive.eds.', read_only=True)
        declare(self, 'eds_encoder', '', "EDS file of the encoder; empty: the shipped "
                'share/sbj_driver/eds/sbj_encoder.eds.', read_only=True)
        declare(self, 'watchdog_silent_cycles',
                EMULATED_WATCHDOG_SILENT_CYCLES if emulate else d.watchdog_silent_cycles,
                "Cycles without the drive's or the encoder's TPDO before quick stop and FAULT "
                f'(default {d.watchdog_silent_cycles}; {EMULATED_WATCHDOG_SILENT_CYCLES} with '
                "emulate:=true, where the emulator's own stalls are not the drive's).",
                low=1, high=1000, read_only=True)
        declare(self, 'csp_lead_cycles', d.csp_lead_cycles, 'Cycles after its SYNC at which '
                'the drive reaches a target position (its CSP delay).', low=0, high=10,
                read_only=True)
        declare(self, 'csp_bridging_cycles', d.csp_bridging_cycles, 'Periods without a SYNC '
                'the drive continues its demand at its last velocity before holding it.',
                low=0, high=1000, read_only=True)
        declare(self, 'velocity_window', d.velocity_window, 'Samples of the pendulum velocity '
                'fit (as the simulator).', low=3, high=1000, read_only=True)
        declare(self, 'paddle_velocity_window', d.paddle_velocity_window, 'Samples of the '
                'paddle velocity fit (as the simulator).', low=3, high=1000, read_only=True)
        declare(self, 'emulator_start_amplitude_deg', 20.0, 'Emulated pendulum released at '
                'rest at +amplitude [deg].', low=-35.0, high=35.0, read_only=True)
        declare(self, 'emulator_world', 'plant', "Emulated physics: 'plant' (sbj_sim) or "
                "'clamped' (pendulum held at the start amplitude).", read_only=True)
        declare(self, 'emulator_params_file', '', 'Parameter file of the emulated robot; '
                'empty: model_params_file.', read_only=True)
        declare(self, 'emulator_servo_lag_s', 0.0005, 'Emulated axis lag behind the CSP '
                'demand [s].', low=0.0, high=0.05, read_only=True)
        declare(self, 'emulator_ball', True, 'Emulate the ball (plant world): dropped in on '
                'its nominal flight for a scheduled impact, published on /sbj/ball_state.',
                read_only=True)
        declare(self, 'emulator_ball_from_impact', 4, 'Nominal impact index the first ball is '
                'dropped in for (as the simulator).', low=0, high=1000, read_only=True)

    def _read_parameters(self) -> tuple[DriverConfig, EmulationSettings | None, str, int]:
        p = {name: self.get_parameter(name).value for name in (
            'model_params_file', 'can_interface', 'can_channel', 'can_bitrate', 'emulate',
            'cycle_rate_hz', 'publish_rate_hz', 'cycle_host', 'cycle_priority',
            'drive_node_id', 'encoder_node_id', 'encoder_source', 'encoder_counts_per_rev',
            'encoder_zero_offset_counts', 'paddle_counts_per_meter',
            'paddle_zero_offset_counts', 'drive_aux_object', 'eds_drive', 'eds_encoder',
            'watchdog_silent_cycles', 'csp_lead_cycles', 'csp_bridging_cycles',
            'velocity_window',
            'paddle_velocity_window', 'emulator_start_amplitude_deg', 'emulator_world',
            'emulator_params_file', 'emulator_servo_lag_s')}
        self._model_params_file = p['model_params_file']
        try:
            params = load_params(p['model_params_file'] or None)
            limits = PaddleLimits(params.z_p_min, params.z_p_max, params.v_max, params.u_max)
            config = DriverConfig(
                can=CanConfig(p['can_interface'], p['can_channel'], p['can_bitrate']),
                limits=limits, cycle_rate_hz=p['cycle_rate_hz'],
                publish_rate_hz=p['publish_rate_hz'], drive_node_id=p['drive_node_id'],
                encoder_node_id=p['encoder_node_id'],
                encoder_source=EncoderSource.parse(p['encoder_source']),
                encoder_counts_per_rev=p['encoder_counts_per_rev'],
                encoder_zero_offset_counts=p['encoder_zero_offset_counts'],
                paddle_counts_per_meter=p['paddle_counts_per_meter'],
                paddle_zero_offset_counts=p['paddle_zero_offset_counts'],
                drive_aux_object=p['drive_aux_object'], eds_drive=p['eds_drive'],
                eds_encoder=p['eds_encoder'],
                watchdog_silent_cycles=p['watchdog_silent_cycles'],
                csp_lead_cycles=p['csp_lead_cycles'],
                csp_bridging_cycles=p['csp_bridging_cycles'],
                velocity_window=p['velocity_window'],
                paddle_velocity_window=p['paddle_velocity_window'])
            emulation = None
            if p['emulate']:
                emulation = EmulationSettings(
                    world=p['emulator_world'],
                    start_amplitude_deg=p['emulator_start_amplitude_deg'],
                    params_file=p['emulator_params_file'] or p['model_params_file'],
                    servo_lag_s=p['emulator_servo_lag_s'])
        except (ModelError, DriverError, ValueError) as err:
            raise StartupError(str(err)) from err
        if p['cycle_host'] not in ('process', 'thread'):
            raise StartupError(f"cycle_host={p['cycle_host']!r} is unknown; choose 'process' or "
                               "'thread'")
        return config, emulation, p['cycle_host'], p['cycle_priority']

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name == 'publish_rate_hz':
                rate = float(parameter.value)
                if rate > self.config.cycle_rate_hz:
                    return SetParametersResult(
                        successful=False, reason=f'publish_rate_hz={rate} is above '
                        f'cycle_rate_hz={self.config.cycle_rate_hz}')
                self.host.set_publish_rate(rate)
        return SetParametersResult(successful=True)

    # ---- callbacks (short: convert and hand over)

    def _on_trajectory(self, raw: bytes) -> None:
        received_ns = self.tracer.now_ns()
        parsed = raw_trajectory_knots(raw)
        if isinstance(parsed, str):
            # Never reaches the CAN side: counted here (the CAN side counts its own refusals).
            self._unparsed_trajectories += 1
            self._warn_rejection(f'trajectory rejected: {parsed}')
            return
        # cubic Hermite of (z, z'): see controller.py
        stamp, (start, t, z, v, _accelerations) = parsed
        refusal = self.host.submit_trajectory(start, t.tolist(), z.tolist(), v.tolist())
        if refusal is not None:
            self._warn_rejection(refusal)
            return
        self.tracer.send(None, stamp, [(PathTrace.PLAN_RECEIVED, received_ns),
                                       (PathTrace.PLAN_QUEUED, self.tracer.now_ns())])

    def _refuse(self, sentence: str) -> None:
        # Called in the executor: main() brings the axis to rest and exits 1.
        self.refusal = sentence
        host = getattr(self, 'host', None)  # None while the constructor awaits the claims
        if host is not None and host.alive:
            self.get_logger().error(f'refusing to run: {sentence}; stopping the axis')
        self.failed.set()

    def _warn_rejection(self, reason: str) -> None:
        self.get_logger().warning(reason, throttle_duration_sec=1.0)

    def _on_reset_fault(self, request: Trigger.Request,
                        response: Trigger.Response) -> Trigger.Response:
        success, message = self.host.reset_fault()
        response.success = success
        response.message = message
        self._log_event('info' if success else 'warn', f'reset_fault: {message}')
        return response

    def _on_schedule(self, msg: ImpactSchedule) -> None:
        """Sample right after the nominal impact; drop the emulated ball in, as the sim does."""
        self.host.sample_after(to_seconds(msg.impact_time))
        if self._ball_pub is None:
            return
        if msg.impact_index < self.get_parameter('emulator_ball_from_impact').value:
            return
        if self._ball_pending or self._ball_phase not in (None, self._ball_type.DROPPED):
            return
        try:
            params = load_params(self._model_params_file or None)
            flight = juggling_constants(params, msg.amplitude).flight_time
        except (ModelError, ValueError) as err:
            self._log_event('warn', f'no ball for impact {msg.impact_index}: {err}')
            return
        self._ball_pending = True
        self.host.launch_ball(to_seconds(msg.impact_time), int(msg.side), msg.amplitude, flight)

    def _publish_ball(self, ball: Any) -> None:
        msg = self._ball_type(phase=ball.phase, impacts=ball.impacts)
        msg.header.stamp = to_time(ball.t)
        msg.header.frame_id = 'world'
        msg.position.x, msg.position.y = ball.x, ball.y
        msg.velocity.x, msg.velocity.y = ball.vx, ball.vy
        self._ball_phase = ball.phase
        self._ball_pending = False
        self._ball_pub.publish(msg)

    def _publish_sample(self, sample: JointSample) -> None:
        self._state_pub.publish(joint_state(sample.stamp_s, sample.phi, sample.phi_dot,
                                            sample.z_p, sample.z_p_dot))

    def _log_event(self, level: str, message: str) -> None:
        # One call site per severity: rclpy refuses a second severity at the same call site.
        logger = self.get_logger()
        if level == 'info':
            logger.info(message)
        elif level == 'warn':
            logger.warning(message)
        else:
            logger.error(message)

    def _publish_diagnostics(self) -> None:
        if not self.host.alive and not self.failed.is_set():
            self._log_event('error', 'the CAN side stopped running: shutting the driver down')
            self.failed.set()
            return
        status = self.host.status()
        if status is None or status is self._last_status:
            return
        self._last_status = status
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [diagnostic_status(status, f'drive node {self.config.drive_node_id}',
                                          self._unparsed_trajectories)]
        self._diag_pub.publish(array)

    # ---- shutdown

    def shutdown_axis(self) -> FinalReport:
        """Bring the axis to rest and end the CAN side (before rclpy shuts down)."""
        report = self.host.stop()
        self._log_event('info' if report.at_rest else 'error',
                        f'driver stopped: {report.message}; drive {report.drive_state}')
        return report


def diagnostic_status(status: DriverStatus, hardware_id: str = '',
                      unparsed_trajectories: int = 0) -> DiagnosticStatus:
    """Return the one DiagnosticStatus of the driver: drive state, cycle timing, watchdog."""
    controller = status.controller
    timing = status.timing
    counters = controller['counters']
    limiter = controller['limiter']
    level = DiagnosticStatus.OK
    message = f"{controller['state']}, drive {controller['drive_state']}"
    if controller['state'] == 'fault':
        level = DiagnosticStatus.ERROR
        message = f"FAULT: {controller['fault_reason']}"
    elif controller['state'] != 'enabled':
        level = DiagnosticStatus.WARN
    elif timing.cycles and (timing.late_per_10k > 100.0 or timing.missed_syncs):
        level = DiagnosticStatus.WARN
        message += f', {timing.late_cycles} late cycles, {timing.missed_syncs} missed SYNCs'

    def fmt(value: float) -> str:
        return 'nan' if not math.isfinite(value) else f'{value:.1f}'

    values = {
        'driver state': controller['state'],
        'drive state': controller['drive_state'],
        'statusword': f"0x{controller['statusword']:04X}",
        'fault reason': controller['fault_reason'],
        'error code': f"0x{controller['error_code']:04X}",
        'host': status.host,
        'cycles in window': str(timing.cycles),
        'SYNC period p50/p99/max [us]': '/'.join(fmt(x) for x in (
            timing.period_p50_us, timing.period_p99_us, timing.period_max_us)),
        'SYNC->TPDO p50/p99/max [us]': '/'.join(fmt(x) for x in (
            timing.rtt_p50_us, timing.rtt_p99_us, timing.rtt_max_us)),
        'late cycles in window': str(timing.late_cycles),
        'missed SYNCs in window': str(timing.missed_syncs),
        'late cycles total': str(status.totals.get('late_cycles', 0)),
        'missed SYNCs total': str(status.totals.get('missed_syncs', 0)),
        'limiter': json.dumps(limiter, sort_keys=True),
        'watchdog: cycles without trajectory': str(counters['no_trajectory_cycles']),
        'watchdog: trajectory expirations': str(counters['trajectory_expirations']),
        'stalls: SYNCs skipped, bridged by the drive': str(counters['skipped_syncs']),
        'stalls: longer than the drive bridges': str(counters['stalls_beyond_bridging']),
        'stale answers (TPDOs after their cycle)': str(counters['stale_answers']),
        'watchdog: drive silent faults': str(counters['drive_silent_faults']),
        'watchdog: encoder silent faults': str(counters['encoder_silent_faults']),
        'drive faults': str(counters['drive_faults']),
        'trajectories accepted/rejected': (
            f"{counters['trajectories_accepted']}/"
            f"{counters['trajectories_rejected'] + unparsed_trajectories}"),
        'last rejection': controller['last_rejection'],
        'callback errors': str(counters['callback_errors'] + counters['cycle_errors']),
    }
    if status.emulator is not None:
        values['emulator'] = json.dumps({k: v for k, v in status.emulator.items()
                                         if k in ('drive_state', 'error_code', 'axis_z',
                                                  'errors', 'injected')}, sort_keys=True)
    return DiagnosticStatus(level=level, name='sbj/driver: CAN cycle', message=message,
                            hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=v) for k, v in values.items()])


def main(args: Sequence[str] | None = None) -> int:
    """Run the driver node until SIGINT/SIGTERM; bring the axis to rest before exiting.

    Not `sbj_ros.node_main.run_node`: with rclpy's default signal handling the context is
    already shut down when our code sees the interrupt, so nothing could be published or
    logged while the axis is brought to rest, and it could be left moving. Here rclpy installs
    no handler; SIGINT and SIGTERM only set a flag, the spin_once loop notices it, the node
    brakes the axis to rest within the limits
    and disables the drive (the CAN cycle keeps running until then), reports the final state
    on stdout and in the log, and only then is rclpy shut down. The exit code is 0 if the axis
    was brought to rest, 3 if not, 1 if the node could not start.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()

    def request_stop(signum: int, frame: object) -> None:
        stop.set()

    previous = {s: signal.signal(s, request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
    faulthandler.register(signal.SIGUSR1, all_threads=True)  # as run_node: where it hangs
    node: DriverNode | None = None
    code = 0
    try:
        try:
            node = DriverNode()
        except (StartupError, ModelError, ValueError, OSError) as err:
            print(f'[ERROR] cannot start: {err}', file=sys.stderr)
            return 1
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        gc.collect()
        gc.freeze()  # as run_node does: start-up's objects out of the collector's sight
        while not stop.is_set() and not node.failed.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except ExternalShutdownException:
        pass
    finally:
        if node is not None:
            report = node.shutdown_axis()
            print('FINAL ' + json.dumps(report.as_dict()), flush=True)
            code = 0 if report.at_rest else 3
            if node.refusal is not None:
                code = 1
        with teardown_watchdog(code):  # the axis is at rest: rclpy's teardown may not hang
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    return code
