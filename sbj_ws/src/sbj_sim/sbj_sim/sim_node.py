"""The simulated robot: publishes the pendulum state and the ball, follows the paddle trajectory.

Physics runs in its own thread, paced to real time; the executor thread only converts
messages. Simulated time t maps to ROS time t0 + t, with t0 the node clock at start.
"""

from __future__ import annotations

from collections.abc import Sequence
import contextlib
import math
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from sbj_interfaces.msg import BallState as BallStateMsg
from sbj_interfaces.msg import ImpactSchedule, PathTrace, PushEvent
from sbj_interfaces.srv import ApplyPush
from sbj_model import ModelError, juggling_constants, load_params
from sbj_model.trajectory import PaddleTrajectory, TrajectoryError
from sbj_ros.claims import PLANT_ROLE, claim_before_acting, refuse_and_stop
from sbj_ros.convert import joint_state, raw_trajectory_knots, to_seconds, to_time
from sbj_ros.node_main import NAMESPACE, StartupError, released_on_failure, run_node
from sbj_ros.params import declare, declare_priority
from sbj_ros.qos import COMMAND_QOS, MARKER_QOS, STATE_QOS
from sbj_ros.realtime import set_thread_priority
from sbj_ros.trace import PathTracer
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from sbj_sim.ball import BallState, Phase, paddle_pose
from sbj_sim.drop_in import BallDropIn
from sbj_sim.plant import Plant, PlantConfig, PlantError, SensorConfig, plant_params

MARKER_PERIOD_S = 1.0 / 30.0


#: A push may not take the swing past this amplitude (the model and the ball are made for up
#: to 30 deg; repeated pushes would spin the pendulum over the top).
MAX_PUSHED_AMPLITUDE_RAD = math.radians(45.0)
#: Scheduled impacts kept for the sample right after each (the commander schedules one ahead).
MAX_SAMPLE_TIMES = 8
#: The ball as one physics step leaves it: state, phase, impacts so far.
BallSnapshot = tuple[BallState, Phase, int]


class SimNode(Node):
    """Simulated SBJ in place of the driver."""

    @released_on_failure
    def __init__(self, context: Context | None = None) -> None:
        super().__init__('sim', namespace=NAMESPACE, context=context)
        # One per graph, and a duplicate must not act at all (sbj_ros.claims).
        self.claim = claim_before_acting(self, PLANT_ROLE, refuse_and_stop(self))
        planning_file = declare(self, 'model_params_file', '',
                                'Planning model parameter file (for the ball\'s nominal '
                                'flight); empty: the nominal file of sbj_model.',
                                read_only=True).value
        true_file = declare(self, 'true_params_file', '',
                            'Parameter file of the simulated "true" robot; empty: the planning '
                            'model.', read_only=True).value
        scale = declare(self, 'scale', '',
                        'Per-parameter scale factors of the true robot, e.g. m1=1.05,c_d=0.95.',
                        read_only=True).value
        self.physics_rate_hz = declare(self, 'physics_rate_hz', 1000,
                                       'Fixed integrator step rate.', low=1000, high=20000,
                                       read_only=True).value
        self.publish_rate_hz = declare(
            self, 'publish_rate_hz', 200.0,
            'Rate of /sbj/joint_states: 200 Hz keeps the deviation interpolation far below an '
            'encoder count and costs a quarter of the CPU of 1 kHz (docs/benchmarks.md).',
            low=10.0, high=1000.0, read_only=True).value
        self.ball_on = declare(self, 'ball', True,
                               'Simulate the ball; false takes it away, true drops a new one '
                               'in at the next nominal impact.').value
        self.ball_from_impact = declare(self, 'ball_from_impact', 4,
                                        'Nominal impact index the first ball is dropped in '
                                        'for (after the start-up swing has settled).',
                                        low=0, high=1000, read_only=True).value
        start_deg = declare(self, 'start_amplitude_deg', 20.0,
                            'Pendulum amplitude at start, released at rest at +amplitude.',
                            low=0.0, high=35.0, read_only=True).value
        noise_deg = declare(self, 'encoder_noise_deg', 0.0,
                            'Pendulum encoder noise, 1 sigma.', low=0.0, high=1.0,
                            read_only=True).value
        counts = declare(self, 'encoder_counts_per_rev', 2**16,
                         'Pendulum encoder resolution.', low=256, high=2**24,
                         read_only=True).value
        seed = declare(self, 'seed', 0, 'Noise seed.', low=0, high=2**31 - 1,
                       read_only=True).value
        self.planning = load_params(planning_file or None)
        #: The small-amplitude period of the planning model at 20 deg, for the push check [s].
        self.swing_period = juggling_constants(self.planning, math.radians(20.0)).period
        try:
            true_params = plant_params(true_file or planning_file or None, scale)
            ratio = self.physics_rate_hz / self.publish_rate_hz
            if abs(ratio - round(ratio)) > 1e-9:
                raise StartupError(f'publish_rate_hz {self.publish_rate_hz} must divide '
                                   f'physics_rate_hz {self.physics_rate_hz}')
            config = PlantConfig(physics_rate_hz=self.physics_rate_hz, seed=seed,
                                 sensors=SensorConfig(rate_hz=float(self.physics_rate_hz),
                                                      counts_per_rev=counts,
                                                      angle_noise_deg=noise_deg))
            amplitude = math.radians(start_deg)
            self.z_hold = float(juggling_constants(self.planning, math.radians(20.0))
                                .state_after_left_strike[2])
            self.initial_state = np.array([amplitude, 0.0, self.z_hold, 0.0])
            self.plant_config = config
            self.true_params = true_params
            self.plant = Plant(true_params, config, initial_state=self.initial_state)
        except PlantError as err:
            raise StartupError(str(err)) from err
        self.lock = threading.Lock()
        self.sample_times: list[float] = []  # scheduled impacts still to sample after [sim s]
        self.drop_in = BallDropIn(self.ball_from_impact)
        self.stats = {'rejected_trajectories': 0, 'overruns': 0, 'pushes': 0}
        self.real_time_factor = 0.0
        self.t0 = self.get_clock().now().nanoseconds * 1e-9
        self.states = self.create_publisher(type(joint_state(0, 0, 0, 0, 0)), 'joint_states',
                                            STATE_QOS)
        self.ball_states = self.create_publisher(BallStateMsg, 'ball_state', STATE_QOS)
        self.markers = self.create_publisher(MarkerArray, 'markers', MARKER_QOS)
        self.diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.push_events = self.create_publisher(PushEvent, '~/push', COMMAND_QOS)
        self.tracer = PathTracer(self, 'sim')
        # Raw: the commander's trajectories are read by numpy (sbj_ros.trajectory_cdr).
        self.create_subscription(JointTrajectory, 'paddle_trajectory', self.on_trajectory,
                                 COMMAND_QOS, raw=True)
        self.create_subscription(ImpactSchedule, 'impact_schedule', self.on_schedule,
                                 COMMAND_QOS)
        self.create_service(ApplyPush, '~/apply_push', self.on_push)
        self.create_service(Trigger, '~/reset', self.on_reset)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.create_timer(1.0, self.publish_diagnostics)
        self.priority = declare_priority(self)
        self.running = True
        self.physics_error: str | None = None
        self.exit_code = 0
        self.physics = threading.Thread(target=self.physics_loop, name='physics', daemon=True)
        self.physics.start()
        self.get_logger().info(
            f'sim node up: start {start_deg:g} deg, physics {self.physics_rate_hz} Hz, '
            f'joint states {self.publish_rate_hz:g} Hz, ball {"on" if self.ball_on else "off"}')

    # --- time -----------------------------------------------------------------------------

    def sim_time(self, ros_seconds: float) -> float:
        """Return the simulated time of a ROS time."""
        return ros_seconds - self.t0

    # --- callbacks (executor thread) ----------------------------------------------------

    def on_trajectory(self, raw: bytes) -> None:
        """Queue a commanded paddle trajectory; a bad one is refused and counted."""
        received_ns = self.tracer.now_ns()
        parsed = raw_trajectory_knots(raw)
        if isinstance(parsed, str):
            self.refuse(f'paddle trajectory refused: {parsed}')
            return
        stamp, (start, t, z, v, _) = parsed
        try:
            trajectory = PaddleTrajectory(self.sim_time(start), t, z, v)
            with self.lock:
                if trajectory.begin_time_s < self.plant.t:
                    trajectory = trajectory.from_time(self.plant.t)
                self.plant.command(trajectory)
        except (TrajectoryError, ValueError) as err:
            self.refuse(f'paddle trajectory refused: {err}')
            return
        self.tracer.send(None, stamp, [(PathTrace.PLAN_RECEIVED, received_ns),
                                       (PathTrace.PLAN_QUEUED, self.tracer.now_ns())])

    def refuse(self, reason: str) -> None:
        """Count and log a refused command (the limiter keeps the paddle safe meanwhile)."""
        self.stats['rejected_trajectories'] += 1
        self.get_logger().warning(reason, throttle_duration_sec=2.0)

    def on_schedule(self, msg: ImpactSchedule) -> None:
        """Sample right after the impact; drop the ball in on its nominal flight (drop_in)."""
        impact_time = self.sim_time(to_seconds(msg.impact_time))
        if math.isfinite(impact_time):
            with self.lock:
                self.sample_times = [*self.sample_times, impact_time][-MAX_SAMPLE_TIMES:]
        if not self.ball_on:
            return
        if msg.side not in (ImpactSchedule.LEFT, ImpactSchedule.RIGHT):
            self.get_logger().warning(f'impact schedule {msg.impact_index}: side {msg.side} is '
                                      'not LEFT (1) or RIGHT (-1); ignored')
            return
        try:
            flight = juggling_constants(self.planning, msg.amplitude).flight_time
        except ModelError as err:
            self.get_logger().warning(f'impact schedule {msg.impact_index}: amplitude '
                                      f'{msg.amplitude} rad: {err}; ignored')
            return
        with self.lock:
            ball = self.plant.ball
            self.drop_in.on_schedule(
                msg.impact_index, self.sim_time(to_seconds(msg.impact_time)), msg.side,
                msg.amplitude, flight, self.plant.t,
                ball_in_play=ball is not None and ball.phase is not Phase.DROPPED)

    def on_push(self, request: ApplyPush.Request,
                response: ApplyPush.Response) -> ApplyPush.Response:
        """Push the pendulum at the next physics step, or at the requested time."""
        if not (math.isfinite(request.delta_phi) and math.isfinite(request.delta_phi_dot)):
            response.success = False
            response.message = (f'push must be finite, got ({request.delta_phi}, '
                                f'{request.delta_phi_dot})')
            return response
        if abs(request.delta_phi) > math.radians(20) or abs(request.delta_phi_dot) > 5.0:
            response.success = False
            response.message = ('push too large: |delta_phi| <= 20 deg and |delta_phi_dot| <= '
                                '5 rad/s')
            return response
        at = to_seconds(request.at)
        now = self.get_clock().now().nanoseconds * 1e-9
        if at != 0.0 and not now - 60.0 <= at <= now + 60.0:
            response.success = False
            response.message = (f'push time {at:.3f} s is not within a minute of now '
                                f'({now:.3f} s); give a time in the next minute, or zero for now')
            return response
        with self.lock:
            phi, phi_dot = float(self.plant.state[0]), float(self.plant.state[1])
            # The amplitude the swing could reach: the state's and the push's, both as
            # amplitudes of the free swing (their phases may line up before `at`).
            w = 2.0 * math.pi / self.swing_period
            reach = math.hypot(phi, phi_dot / w) + math.hypot(request.delta_phi,
                                                              request.delta_phi_dot / w)
            if reach > MAX_PUSHED_AMPLITUDE_RAD:
                response.success = False
                response.message = (
                    f'push refused: the pendulum swings about '
                    f'{math.degrees(math.hypot(phi, phi_dot / w)):.1f} deg and the push could '
                    f'take it to {math.degrees(reach):.1f} deg, past '
                    f'{math.degrees(MAX_PUSHED_AMPLITUDE_RAD):g} deg; push less, or reset')
                return response
            if at == 0.0:
                self.plant.push(request.delta_phi, request.delta_phi_dot)
                acted = self.plant.t
            else:
                acted = self.sim_time(at)
                if acted < self.plant.t:
                    response.success = False
                    response.message = (f'push time {at:.3f} s is {self.plant.t - acted:.3f} s '
                                        'in the past; give a later time, or zero for now')
                    return response
                self.plant.push(request.delta_phi, request.delta_phi_dot, at=acted)
        event = PushEvent(delta_phi=request.delta_phi, delta_phi_dot=request.delta_phi_dot)
        event.header.stamp = to_time(self.t0 + acted)
        self.push_events.publish(event)
        self.stats['pushes'] += 1
        response.success = True
        response.message = (f'pushed by {math.degrees(request.delta_phi):.2f} deg, '
                            f'{math.degrees(request.delta_phi_dot):.1f} deg/s')
        self.get_logger().info(response.message)
        return response

    def on_reset(self, request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        """Start over: the pendulum at its start amplitude, no ball, no trajectory."""
        with self.lock:
            self.plant = Plant(self.true_params, self.plant_config,
                               initial_state=self.initial_state)
            self.drop_in.pending = None
            self.t0 = self.get_clock().now().nanoseconds * 1e-9
        response.success = True
        response.message = 'reset to the start state'
        return response

    def on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Take the ball away or bring it back."""
        for parameter in parameters:
            if parameter.name == 'ball':
                self.ball_on = bool(parameter.value)
                if not self.ball_on:
                    with self.lock:
                        self.drop_in.pending = None
                        self.plant.remove_ball()
                    self.get_logger().info('ball taken away')
                else:
                    self.drop_in.from_impact = 0
                    self.get_logger().info('ball comes back at the next nominal impact')
        return SetParametersResult(successful=True)

    # --- physics (own thread) -----------------------------------------------------------

    def physics_loop(self) -> None:
        """Advance the plant to real time every publish period and publish the samples.

        Besides, the loop wakes one physics step after each scheduled nominal impact and
        publishes that sample at once: the deviation there waits for the first sample after
        the impact, which would otherwise come up to a publish period later.
        """
        why = set_thread_priority(self.priority)
        if why is not None:
            self.get_logger().warning(f'physics thread: {why}')
        period = 1.0 / self.publish_rate_hz
        decimation = round(self.physics_rate_hz / self.publish_rate_hz)
        next_tick = time.monotonic()
        wall_start, sim_start = time.monotonic(), 0.0
        last_marker = 0.0
        try:
            while self.running:
                plant_t, state, ball_state = self.step(decimation)
                if ball_state is not None:
                    self.publish_ball(plant_t, *ball_state)
                if plant_t - last_marker >= MARKER_PERIOD_S:
                    last_marker = plant_t
                    self.publish_markers(plant_t, state, ball_state)
                elapsed = time.monotonic() - wall_start
                if elapsed > 1.0:
                    self.real_time_factor = (plant_t - sim_start) / elapsed
                    wall_start, sim_start = time.monotonic(), plant_t
                next_tick += period
                delay = next_tick - time.monotonic()
                if delay > 0:
                    impact_delay = self.impact_sample_delay(plant_t)
                    if impact_delay is not None and impact_delay < delay:
                        time.sleep(max(impact_delay, 0.0))
                        self.step(decimation)
                        delay = next_tick - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                elif delay < -0.02:
                    self.stats['overruns'] += 1
                    next_tick = time.monotonic()
        except Exception as err:  # the thread must say why it stopped
            if not self.running or not self.context.ok():
                return  # a normal stop: the context went down under the last publish
            self.fail(f'physics stopped: {type(err).__name__}: {err}')

    def step(self, decimation: int) -> tuple[float, np.ndarray, BallSnapshot | None]:
        """Advance the plant to now and publish its samples; return (t, state, ball)."""
        now = self.get_clock().now().nanoseconds * 1e-9
        with self.lock:
            target = self.sim_time(now)
            release = self.drop_in.take_due(target)
            if release is not None:
                block_pre = self.plant.advance(max(self.plant.t, release.time))
                self.plant.launch_ball(release.impact_time, release.side, release.amplitude)
                self.publish_samples(block_pre, decimation)
            block = self.plant.advance(max(self.plant.t, target))
            plant_t = self.plant.t
            ball = self.plant.ball
            ball_state = None if ball is None else (ball.state, ball.phase, ball.impacts)
            state = self.plant.state
        self.publish_samples(block, decimation)
        return plant_t, state, ball_state

    def impact_sample_delay(self, plant_t: float) -> float | None:
        """Return how long until one physics step after the next scheduled impact [s]."""
        with self.lock:
            self.sample_times = [t for t in self.sample_times if t >= plant_t]
            if not self.sample_times:
                return None
            wake = min(self.sample_times) + 1.0 / self.physics_rate_hz
        return wake - self.sim_time(self.get_clock().now().nanoseconds * 1e-9)

    def fail(self, why: str) -> None:
        """Say on the log and /diagnostics that the physics stopped; stop the node (exit 1)."""
        self.physics_error = why
        self.exit_code = 1
        self.get_logger().fatal(f'{why}; the simulator stops (restart it)')
        # The context may be going down already: the diagnostics are then lost, not the stop.
        with contextlib.suppress(Exception):
            self.publish_diagnostics()
        self.context.try_shutdown()

    def publish_samples(self, block: object, decimation: int) -> None:
        """Publish every decimation-th sensor sample of a block, ending with its newest one.

        The newest sample goes out at once: the deviation at an impact waits for the first
        sample after it, so an older one would only add latency.
        """
        m = block.measurements  # type: ignore[attr-defined]
        for i in range((len(m) - 1) % decimation, len(m), decimation):
            self.states.publish(joint_state(self.t0 + float(m.t[i]), float(m.phi[i]),
                                            float(m.phi_dot[i]), float(m.z_p[i]),
                                            float(m.z_p_dot[i])))

    def publish_ball(self, t: float, state: object, phase: Phase, impacts: int) -> None:
        """Publish the ball's ground truth."""
        msg = BallStateMsg(phase=int(phase.value), impacts=impacts)
        msg.header.stamp = to_time(self.t0 + t)
        msg.header.frame_id = 'world'
        msg.position.x, msg.position.y = state.x, state.y  # type: ignore[attr-defined]
        msg.velocity.x, msg.velocity.y = state.vx, state.vy  # type: ignore[attr-defined]
        self.ball_states.publish(msg)

    def publish_markers(self, t: float, state: np.ndarray, ball: BallSnapshot | None
                        ) -> None:
        """Publish pendulum, paddle and ball for rviz or Foxglove."""
        stamp = to_time(self.t0 + t)
        pose = paddle_pose(self.true_params, float(state[0]), 0.0, float(state[2]), 0.0)
        l1 = self.true_params.l1
        joint = (l1 * math.sin(state[0]), -l1 * math.cos(state[0]))
        markers = MarkerArray()
        pendulum = _marker(0, 'pendulum', Marker.LINE_STRIP, stamp, (0.2, 0.2, 0.8))
        pendulum.points = [_point(0.0, 0.0), _point(*joint), _point(pose.x, pose.y)]
        paddle = _marker(1, 'paddle', Marker.LINE_STRIP, stamp, (0.8, 0.5, 0.1))
        r = self.true_params.paddle_radius
        kappa = self.true_params.kappa
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        paddle.points = [_point(pose.x + c * x - s * kappa * x * x,
                                pose.y + s * x + c * kappa * x * x)
                         for x in np.linspace(-r, r, 11)]
        markers.markers = [pendulum, paddle]
        if ball is not None:
            ball_marker = _marker(2, 'ball', Marker.SPHERE, stamp, (0.9, 0.1, 0.1))
            ball_marker.pose.position.x, ball_marker.pose.position.y = ball[0].x, ball[0].y
            ball_marker.scale.x = ball_marker.scale.y = ball_marker.scale.z = 0.06
            markers.markers.append(ball_marker)
        self.markers.publish(markers)

    def publish_diagnostics(self) -> None:
        """Publish the real-time factor, overruns, clamps and ball counts."""
        with self.lock:
            summary = self.plant.summary()
        values = {'real_time_factor': f'{self.real_time_factor:.3f}',
                  'sim_time_s': f'{summary.t:.3f}',
                  'paddle_clamps': str(summary.clamps.get('clamped', 0)),
                  'ball_impacts': str(summary.ball_impacts),
                  'ball_drops': str(summary.ball_drops),
                  **{k: str(v) for k, v in self.stats.items()}}
        level = DiagnosticStatus.OK if self.stats['overruns'] == 0 else DiagnosticStatus.WARN
        message = 'physics running'
        if self.physics_error is not None:
            level, message = DiagnosticStatus.ERROR, self.physics_error
        status = DiagnosticStatus(level=level, name='sbj/sim', message=message,
                                  hardware_id='sim',
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics.publish(msg)

    def destroy_node(self) -> None:
        """Stop the physics thread before the node goes."""
        self.running = False
        if self.physics.is_alive():
            self.physics.join(timeout=2.0)
        super().destroy_node()


def _marker(index: int, ns: str, kind: int, stamp: object, rgb: tuple[float, float, float]
            ) -> Marker:
    marker = Marker(id=index, ns=ns, type=kind, action=Marker.ADD)
    marker.header.stamp = stamp
    marker.header.frame_id = 'world'
    marker.pose.orientation.w = 1.0
    marker.scale.x = 0.02
    marker.color.r, marker.color.g, marker.color.b, marker.color.a = (*rgb, 1.0)
    return marker


def _point(x: float, y: float) -> Point:
    return Point(x=float(x), y=float(y), z=0.0)


def main(args: Sequence[str] | None = None) -> int:
    """Run the simulator node."""
    return run_node(SimNode, args)
