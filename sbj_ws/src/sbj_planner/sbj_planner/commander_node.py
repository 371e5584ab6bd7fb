"""Owns the juggling cycle: schedules nominal impacts and commands the paddle."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import functools
import math

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.client import Client
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from sbj_interfaces.msg import CommanderStatus, ImpactDeviation, ImpactSchedule
from sbj_interfaces.srv import GetPaddleTrajectory
from sbj_model import (
    JugglingConstants,
    ModelParams,
    juggling_constants,
    load_params,
    striking_acceleration,
    transition_problem,
)
from sbj_ros.convert import pendulum_of, plan_trajectory, to_seconds, to_time
from sbj_ros.node_main import NAMESPACE, StartupError, run_node
from sbj_ros.params import declare
from sbj_ros.qos import COMMAND_QOS, LATCHED_QOS, STATE_QOS
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from sbj_planner.alignment import Peak, PeakDetector, plan_approach
from sbj_planner.cycle import (
    CyclePlan,
    JugglingCycle,
    PaddlePlan,
    ScheduledImpact,
    TransitionRequest,
    transition_plan,
)
from sbj_planner.deviation import Deviation, StateSample
from sbj_planner.ladder import PAPER_AMPLITUDES_DEG, AmplitudeLadder
from sbj_planner.online import OnlinePlanner, OnlineSource
from sbj_planner.swing_up import SwingUpController, SwingUpError
from sbj_planner.table_store import TableEntry

FEEDBACK_MODES = ('nearest', 'interpolated', 'online')


@dataclass
class PendingRequest:
    """A transition asked of the table server and not yet answered."""

    request: TransitionRequest
    future: Future
    deadline: float


def nominal_entry(params: ModelParams, amplitude: float) -> TableEntry:
    """Return the nominal transition (22) of one amplitude as a table entry."""
    constants = juggling_constants(params, amplitude)
    solution = transition_problem(params, amplitude).solve(constants.state_after_left_strike)
    if not solution.success:
        raise StartupError(f'the nominal problem at {math.degrees(amplitude):g} deg did not '
                           f'solve ({solution.return_status})')
    return TableEntry(t=solution.t, states=solution.states, controls=solution.controls,
                      indices=(-1, -1), relaxed=False, final_error=solution.final_error)


class CommanderNode(Node):
    """Composes and publishes /sbj/paddle_trajectory and /sbj/impact_schedule."""

    def __init__(self, context: Context | None = None) -> None:
        super().__init__('commander', namespace=NAMESPACE, context=context)
        params_file = declare(self, 'model_params_file', '',
                              'Model parameter file; empty: the nominal file of sbj_model.',
                              read_only=True).value
        amplitudes_deg = declare(self, 'amplitudes_deg', list(PAPER_AMPLITUDES_DEG),
                                 'Amplitudes the commander can juggle at (the table server '
                                 'must hold them too) [deg].', read_only=True).value
        amplitude_deg = declare(self, 'amplitude_deg', 20.0,
                                'Target juggling amplitude [deg]; only amplitudes the tables '
                                'cover are accepted. The active amplitude steps toward it.',
                                low=min(amplitudes_deg), high=max(amplitudes_deg)).value
        step_interval = declare(self, 'amplitude_step_interval', 10,
                                'Impacts between two amplitude steps.', low=1, high=1000).value
        step_rungs = declare(self, 'amplitude_step_rungs', 1,
                             'Table steps per amplitude step (1: 1 deg, 0.5 deg above 28 deg).',
                             low=1, high=12).value
        bias_gain = declare(self, 'bias_gain', 0.0,
                            'Integral action on the deviation (beyond the paper; 0 is the '
                            "paper's feedback): cancels the steady deviation a model error "
                            'leaves after every half-swing.', low=0.0, high=1.0).value
        self.feedback = declare(self, 'feedback', 'nearest',
                                'Feedback: nearest (the paper\'s (29)), interpolated, or online '
                                '(27) solved here from the measured deviation, the table as '
                                'the fallback; online needs it set at start (the solver is '
                                'compiled then).',
                                additional_constraints='one of: nearest, interpolated, online'
                                ).value
        self.answer_margin_s = declare(
            self, 'answer_margin_s', 0.015,
            'The table answer must arrive this long before the transition starts (tau after '
            'the impact); later answers fall back to the nominal motion.',
            low=0.0, high=0.045).value
        self.deviation_wait_s = declare(
            self, 'deviation_wait_s', 0.03,
            'How long after a nominal impact to wait for its deviation before falling back.',
            low=0.001, high=0.045).value
        self.params = load_params(params_file or None)
        self.ladder = AmplitudeLadder.from_deg(amplitudes_deg)
        if self.feedback not in FEEDBACK_MODES:
            raise StartupError(f'feedback must be one of {", ".join(FEEDBACK_MODES)}, got '
                               f'{self.feedback!r}')
        self.table_amplitudes: AmplitudeLadder | None = None
        self.online: OnlineSource | None = None
        if self.feedback == 'online':
            planner = OnlinePlanner(self.params, self.ladder.amplitudes)
            planner.prewarm()
            self.online = OnlineSource(planner)
        self.cycle = JugglingCycle(
            params=self.params, ladder=self.ladder, constants_of=self.constants_of,
            nominal_of=self.nominal_of, target_amplitude=math.radians(amplitude_deg),
            step_interval=step_interval, step_rungs=step_rungs, bias_gain=bias_gain)
        for amplitude in self.ladder.amplitudes:
            self.nominal_of(amplitude)
        # Compile the approach problem now: compiling it at the first peak takes longer than
        # the half-swing it has.
        transition_problem(self.params, self.ladder.amplitudes[0], relaxed=True)
        self.swing_up_below_deg = declare(
            self, 'swing_up_below_deg', 18.0,
            'At start, a pendulum swinging below this amplitude is first swung up with the '
            'paddle alone (mode swing_up), then juggling starts on its own [deg].',
            low=0.0, high=30.0, read_only=True).value
        self.mode = 'aligning'
        self.swing_up: SwingUpController | None = None
        self.peaks = PeakDetector(min_amplitude=math.radians(0.3))
        self.last_state: np.ndarray | None = None
        self.impacts: dict[int, ScheduledImpact] = {}
        self.planned: set[int] = set()
        self.pending: PendingRequest | None = None
        self.last_fallback_reason = ''
        self.trajectories = self.create_publisher(JointTrajectory, 'paddle_trajectory',
                                                  COMMAND_QOS)
        self.schedules = self.create_publisher(ImpactSchedule, 'impact_schedule', COMMAND_QOS)
        self.status = self.create_publisher(CommanderStatus, '~/status', LATCHED_QOS)
        self.client: Client = self.create_client(GetPaddleTrajectory, 'get_paddle_trajectory')
        self.create_subscription(JointState, 'joint_states', self.on_state, STATE_QOS)
        self.create_subscription(ImpactDeviation, 'impact_deviation', self.on_deviation,
                                 COMMAND_QOS)
        self.create_subscription(Float64MultiArray, 'tables/amplitudes', self.on_tables,
                                 LATCHED_QOS)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.create_timer(0.005, self.check_deadlines)
        self.publish_status()
        self.get_logger().info(f'commander node up: target {amplitude_deg:g} deg, feedback '
                               f'{self.feedback}, waiting for the first peak')

    def constants_of(self, amplitude: float) -> JugglingConstants:
        """Return the juggling constants of an amplitude (sbj_model caches them)."""
        return juggling_constants(self.params, amplitude)

    @functools.lru_cache(maxsize=64)  # noqa: B019
    def nominal_of(self, amplitude: float) -> TableEntry:
        """Return the nominal transition of an amplitude, solved once."""
        return nominal_entry(self.params, amplitude)

    # --- parameters -------------------------------------------------------------------

    def on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Accept a target amplitude only if the tables cover it; feedback only if known."""
        for parameter in parameters:
            if parameter.name == 'amplitude_deg':
                amplitude = math.radians(parameter.value)
                ladder = self.table_amplitudes or self.ladder
                if not ladder.covers(amplitude) or not self.ladder.covers(amplitude):
                    return SetParametersResult(successful=False,
                                               reason=ladder.why_not(amplitude))
            elif parameter.name == 'feedback' and parameter.value not in FEEDBACK_MODES:
                return SetParametersResult(
                    successful=False, reason=f'feedback must be one of '
                    f'{", ".join(FEEDBACK_MODES)}, got {parameter.value!r}')
            elif (parameter.name == 'feedback' and parameter.value == 'online'
                  and self.online is None):
                return SetParametersResult(
                    successful=False, reason='online feedback compiles its solver at start: '
                    'restart the commander with -p feedback:=online')
        for parameter in parameters:
            if parameter.name == 'amplitude_deg':
                self.cycle.set_target(math.radians(parameter.value))
                self.get_logger().info(f'target amplitude {parameter.value:g} deg')
            elif parameter.name == 'feedback':
                self.feedback = parameter.value
            elif parameter.name == 'amplitude_step_interval':
                self.cycle.step_interval = parameter.value
            elif parameter.name == 'amplitude_step_rungs':
                self.cycle.step_rungs = parameter.value
            elif parameter.name == 'bias_gain':
                self.cycle.bias_gain = parameter.value
        self.publish_status()
        return SetParametersResult(successful=True)

    def on_tables(self, msg: Float64MultiArray) -> None:
        """Remember which amplitudes the table server holds."""
        if msg.data:
            self.table_amplitudes = AmplitudeLadder(tuple(sorted(msg.data)))

    # --- the cycle --------------------------------------------------------------------

    def on_state(self, msg: JointState) -> None:
        """Align to the first peak of the measured pendulum."""
        sample = pendulum_of(msg)
        if sample is None:
            return
        try:
            i = list(msg.name).index('paddle_joint')
            z_p, z_p_dot = msg.position[i], msg.velocity[i]
        except (ValueError, IndexError):
            return
        self.last_state = np.array([sample[1], sample[2], z_p, z_p_dot])
        if self.mode == 'swing_up':
            self.pump(StateSample(*sample), z_p)
            return
        if self.mode != 'aligning':
            return
        peak = self.peaks.add(StateSample(*sample))
        if peak is None:
            return
        if abs(peak.phi) < math.radians(self.swing_up_below_deg):
            self.start_swing_up(z_p)
            return
        self.align(peak, np.array([peak.phi, 0.0, z_p, 0.0]))

    def start_swing_up(self, z_p: float) -> None:
        """Swing the pendulum up with the paddle alone (parametric pumping)."""
        try:
            self.swing_up = SwingUpController(self.params, self.cycle.active_amplitude,
                                              'pumping')
            hold = self.swing_up.start(self.now_s() + 0.005, self.swing_up.z_hold)
        except SwingUpError as err:
            self.get_logger().error(f'cannot swing up: {err}')
            return
        self.mode = 'swing_up'
        self.publish_paddle(hold)
        self.publish_status()
        self.get_logger().info(
            f'swinging up to {math.degrees(self.cycle.active_amplitude):g} deg with the paddle')

    def pump(self, sample: StateSample, z_p: float) -> None:
        """Feed the swing-up; hand over to juggling when it is done."""
        assert self.swing_up is not None
        try:
            plan = self.swing_up.update(sample, z_p)
        except SwingUpError as err:
            self.get_logger().error(f'swing-up stopped: {err}', throttle_duration_sec=5.0)
            return
        if plan is not None:
            self.publish_paddle(plan)
        handover = self.swing_up.handover
        if self.swing_up.done and handover is not None:
            self.get_logger().info(
                f'swung up: {math.degrees(handover.amplitude):.2f} deg at {handover.peak.t:.3f} s;'
                ' juggling')
            self.mode = 'aligning'
            self.align(handover.peak, handover.peak_state)

    def align(self, peak: Peak, peak_state: np.ndarray) -> None:
        """Plan the approach from a peak to the first strike and start juggling."""
        try:
            approach = plan_approach(self.params, self.cycle.active_amplitude, peak,
                                     peak_state)
        except (RuntimeError, ValueError) as err:
            self.get_logger().warning(f'no approach from the peak at {peak.t:.3f} s: {err}; '
                                      'waiting for the next peak')
            return
        if approach.transition.start < self.now_s() + 0.01:
            self.get_logger().warning(
                f'the approach from the peak at {peak.t:.3f} s was ready too late; waiting for '
                'the next peak')
            return
        first = self.cycle.first_impact(approach.first_impact.time, approach.first_impact.side)
        # The hold starts a little ahead: a trajectory that begins in the robot's past is cut.
        self.publish_plan(approach.paddle_plan(self.params, self.now_s() + 0.005), first)
        self.mode = 'juggling'
        self.get_logger().info(
            f'aligned to the peak at {peak.t:.3f} s ({math.degrees(peak.phi):.2f} deg); first '
            f'impact {first.time:.3f} s, side {first.side}')

    def on_deviation(self, msg: ImpactDeviation) -> None:
        """Ask the tables for the transition after the impact just measured."""
        impact = self.impacts.get(msg.impact_index)
        if impact is None or msg.impact_index in self.planned or self.mode != 'juggling':
            return
        deviation = Deviation(to_seconds(msg.header.stamp), msg.side, msg.amplitude,
                              msg.delta_phi, msg.delta_phi_dot, msg.sample_gap)
        request = self.cycle.request_for(impact, deviation)
        self.planned.add(impact.index)
        deadline = self.cycle.transition_start(impact) - self.answer_margin_s
        if self.feedback == 'online' and self.online is not None:
            entry = self.online.select(request)
            if entry is not None and self.now_s() <= deadline:
                self.execute(self.cycle.plan(request, transition_plan(
                    entry, self.cycle.transition_start(impact),
                    striking_acceleration(self.params))))
                return
        if not self.client.service_is_ready():
            self.fall_back(request, 'table service not available')
            return
        future = self.client.call_async(GetPaddleTrajectory.Request(
            amplitude=request.amplitude, side=request.side, delta_phi=request.delta_phi,
            delta_phi_dot=request.delta_phi_dot, start_time=to_time(impact.time),
            feedback=self.feedback))
        self.pending = PendingRequest(request, future, deadline)
        future.add_done_callback(lambda f, p=self.pending: self.on_answer(p))

    def on_answer(self, pending: PendingRequest) -> None:
        """Use the table's answer, unless it came too late or says it failed."""
        if self.pending is not pending:
            return
        self.pending = None
        now = self.now_s()
        response = pending.future.result()
        if now > pending.deadline:
            self.fall_back(pending.request, f'table answer {1000 * (now - pending.deadline):.1f}'
                           ' ms late')
            return
        if response is None or not response.success:
            reason = 'no answer' if response is None else response.message
            self.fall_back(pending.request, f'table server: {reason}')
            return
        start = to_seconds(response.trajectory.header.stamp)
        points = response.trajectory.points
        t = np.array([start + p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec
                      for p in points])
        transition = PaddlePlan(t, np.array([p.positions[0] for p in points]),
                                np.array([p.velocities[0] for p in points]),
                                np.array([p.accelerations[0] for p in points]))
        self.execute(self.cycle.plan(pending.request, transition))

    def check_deadlines(self) -> None:
        """Fall back to nominal where an answer or a deviation did not come in time."""
        if self.mode != 'juggling':
            return
        now = self.now_s()
        if self.pending is not None and now > self.pending.deadline:
            pending, self.pending = self.pending, None
            pending.future.cancel()
            self.fall_back(pending.request, 'table answer missed its deadline')
        for index, impact in list(self.impacts.items()):
            if index not in self.planned and now > impact.time + self.deviation_wait_s:
                self.planned.add(index)
                request = self.cycle.request_for(impact, Deviation(
                    impact.time, impact.side, impact.amplitude, 0.0, 0.0, math.nan))
                self.fall_back(request, 'no deviation measured at the impact')

    def fall_back(self, request: TransitionRequest, reason: str) -> None:
        """Plan with the nominal transition and say why."""
        self.last_fallback_reason = reason
        self.get_logger().warning(f'impact {request.impact.index}: nominal fallback ({reason})',
                                  throttle_duration_sec=2.0)
        self.execute(self.cycle.plan(request, None))

    def execute(self, plan: CyclePlan) -> None:
        """Publish a cycle plan and forget impacts long past."""
        self.publish_plan(plan.paddle, plan.next_impact)
        for index in [i for i in self.impacts if i < plan.next_impact.index - 4]:
            del self.impacts[index]
            self.planned.discard(index)

    def publish_paddle(self, paddle: PaddlePlan) -> None:
        """Publish a paddle trajectory."""
        self.trajectories.publish(plan_trajectory(paddle.start, paddle.t.tolist(),
                                                  paddle.z.tolist(), paddle.z_dot.tolist(),
                                                  paddle.z_ddot.tolist()))

    def publish_plan(self, paddle: PaddlePlan, next_impact: ScheduledImpact) -> None:
        """Publish the paddle trajectory and the next nominal impact, then the status."""
        self.publish_paddle(paddle)
        self.impacts[next_impact.index] = next_impact
        self.schedules.publish(ImpactSchedule(
            impact_time=to_time(next_impact.time), side=next_impact.side,
            amplitude=next_impact.amplitude, impact_index=next_impact.index))
        self.publish_status()

    def publish_status(self) -> None:
        """Publish what the commander is doing (latched)."""
        msg = CommanderStatus(
            mode=self.mode, feedback=self.feedback,
            active_amplitude_deg=math.degrees(self.cycle.active_amplitude),
            target_amplitude_deg=math.degrees(self.cycle.target_amplitude),
            impact_count=self.cycle.impact_count, fallbacks=self.cycle.fallbacks,
            last_fallback_reason=self.last_fallback_reason)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.status.publish(msg)

    def now_s(self) -> float:
        """Return the node clock in seconds."""
        return self.get_clock().now().nanoseconds * 1e-9


def main(args: Sequence[str] | None = None) -> int:
    """Run the commander node."""
    return run_node(CommanderNode, args)

