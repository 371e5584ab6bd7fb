"""Drives the paddle: the juggling supervisor (sbj_planner.supervisor) on DDS.

Messages in become the supervisor's inputs, its actions become messages out; the node adds
only the timer, the service client and the parameters. Every rule of the juggling loop lives
in the supervisor, which the offline loop (sbj_sim.closed_loop) drives too.
"""

from __future__ import annotations

from collections.abc import Sequence
import functools
import math

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.client import Client
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from sbj_interfaces.msg import CommanderStatus, ImpactDeviation, ImpactSchedule, PathTrace
from sbj_interfaces.srv import GetPaddleTrajectory
from sbj_model import (
    ModelParams,
    juggling_constants,
    load_params,
    params_hash,
    transition_problem,
)
from sbj_ros.claims import claim_before_acting, refuse_and_stop
from sbj_ros.convert import (
    PADDLE_JOINT,
    pendulum_of,
    to_seconds,
    to_time,
    trajectory_knots,
)
from sbj_ros.node_main import NAMESPACE, StartupError, released_on_failure, run_node
from sbj_ros.params import declare, declare_priority
from sbj_ros.qos import COMMAND_QOS, LATCHED_QOS, STATE_QOS
from sbj_ros.trace import PathTracer
from sbj_ros.trajectory_cdr import encode_paddle_trajectory
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from sbj_planner.cycle import PaddlePlan
from sbj_planner.deviation import Deviation, StateSample
from sbj_planner.errors import PlannerError
from sbj_planner.feedback import FEEDBACK_NAMES, Feedback, FeedbackError
from sbj_planner.ladder import PAPER_AMPLITUDES_DEG, AmplitudeLadder
from sbj_planner.online import DEFAULT_BUDGET_S, OnlinePlanner, OnlineSource
from sbj_planner.supervisor import (
    Action,
    AskTable,
    CommandPaddle,
    Event,
    EventKind,
    JugglingSupervisor,
    Planned,
    PublishImpact,
    Source,
    SupervisorConfig,
)
from sbj_planner.table_store import TableEntry

#: Period of the deadline timer [s].
TICK_S = 0.005


def nominal_entry(params: ModelParams, amplitude: float) -> TableEntry:
    """Return the nominal transition (22) of one amplitude as a table entry."""
    constants = juggling_constants(params, amplitude)
    solution = transition_problem(params, amplitude).solve(constants.state_after_left_strike)
    if not solution.success:
        raise StartupError(f'the nominal problem at {math.degrees(amplitude):g} deg did not '
                           f'solve ({solution.return_status})')
    return TableEntry(t=solution.t, states=solution.states, controls=solution.controls,
                      indices=(-1, -1), relaxed=False, final_error=solution.final_error)


def answer_plan(response: GetPaddleTrajectory.Response) -> PaddlePlan | str:
    """Return a table answer's trajectory (flat knots or points) as a paddle plan, or why not."""
    if len(response.knot_time_from_start):
        if list(response.trajectory.joint_names) != [PADDLE_JOINT]:
            return (f'joint_names must be [{PADDLE_JOINT!r}], got '
                    f'{list(response.trajectory.joint_names)}')
        start = to_seconds(response.trajectory.header.stamp)
        t, z, v, a = (np.asarray(x, dtype=float) for x in (
            response.knot_time_from_start, response.knot_positions, response.knot_velocities,
            response.knot_accelerations))
        if not t.size == z.size == v.size == a.size:
            return (f'the knot arrays differ in length: {t.size} times, {z.size} positions, '
                    f'{v.size} velocities, {a.size} accelerations')
    else:
        knots = trajectory_knots(response.trajectory)
        if isinstance(knots, str):
            return knots
        start, *columns = knots
        t, z, v, a = (np.asarray(x, dtype=float) for x in columns)
    if not (np.isfinite(z).all() and np.isfinite(v).all() and np.isfinite(a).all()):
        return 'every point needs a finite position, velocity and acceleration'
    try:
        return PaddlePlan(start + t, z, v, a)
    except ValueError as err:
        return str(err)


class CommanderNode(Node):
    """Publishes /sbj/paddle_trajectory and /sbj/impact_schedule from the supervisor."""

    @released_on_failure
    def __init__(self, context: Context | None = None) -> None:
        super().__init__('commander', namespace=NAMESPACE, context=context)
        # One per graph, and a duplicate must not act at all (sbj_ros.claims).
        self.claim = claim_before_acting(self, 'commander', refuse_and_stop(self))
        params_file = declare(self, 'model_params_file', '',
                              'Model parameter file; empty: the nominal file of sbj_model.',
                              read_only=True).value
        amplitudes_deg = declare(self, 'amplitudes_deg', list(PAPER_AMPLITUDES_DEG),
                                 'Amplitudes the commander can juggle at (the table server '
                                 'must hold them too) [deg].', read_only=True).value
        if not amplitudes_deg:
            raise StartupError('amplitudes_deg is empty: list the amplitudes to juggle at, '
                               'for example -p "amplitudes_deg:=[20.0, 21.0]"')
        ladder = AmplitudeLadder.from_deg(amplitudes_deg)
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
        feedback_name = declare(self, 'feedback', 'nearest',
                                "Feedback: nearest (the paper's (29)), interpolated, or online "
                                '(27) solved here from the measured deviation, the table as '
                                'the fallback; online needs it set at start (the solver is '
                                'compiled then).',
                                additional_constraints='one of: ' + ', '.join(FEEDBACK_NAMES)
                                ).value
        answer_margin_s = declare(
            self, 'answer_margin_s', 0.015,
            'The table answer must arrive this long before the transition starts (tau after '
            'the impact); later answers fall back to the nominal motion.',
            low=0.0, high=0.045).value
        deviation_wait_s = declare(
            self, 'deviation_wait_s', 0.03,
            'How long after a nominal impact to wait for its deviation before falling back.',
            low=0.001, high=0.045).value
        swing_up_below_deg = declare(
            self, 'swing_up_below_deg', 18.0,
            'A pendulum found swinging below this amplitude is first swung up with the '
            'paddle alone (mode swing_up), then juggling starts on its own [deg].',
            low=0.0, high=30.0, read_only=True).value
        online_budget_s = declare(
            self, 'online_budget_s', DEFAULT_BUDGET_S,
            'feedback online: wall time an online answer may take; a later one is withheld '
            'and the table asked (0: every online answer misses, for tests).',
            low=0.0, high=0.045, read_only=True).value
        state_timeout_s = declare(
            self, 'state_timeout_s', 1.0,
            'No joint state for this long: the commander stops juggling (mode state_lost) and '
            'starts over from a peak when the state is back.', low=0.01, high=10.0,
            read_only=True).value
        try:
            feedback = Feedback.parse(feedback_name)
        except FeedbackError as err:
            raise StartupError(str(err)) from None
        self.params = load_params(params_file or None)
        online: OnlineSource | None = None
        if feedback is Feedback.ONLINE:
            planner = OnlinePlanner(self.params, ladder.amplitudes, budget_s=online_budget_s)
            planner.prewarm()
            online = OnlineSource(planner)
        for amplitude in ladder.amplitudes:
            self.nominal_of(amplitude)
        # Compile the approach problem now: compiling it at the first peak takes longer than
        # the half-swing it has.
        transition_problem(self.params, ladder.amplitudes[0], relaxed=True)
        try:
            self.supervisor = JugglingSupervisor(
                self.params, ladder, math.radians(amplitude_deg), self.nominal_of,
                SupervisorConfig(feedback=feedback, answer_margin_s=answer_margin_s,
                                 deviation_wait_s=deviation_wait_s,
                                 swing_up_below=math.radians(swing_up_below_deg),
                                 state_timeout_s=state_timeout_s, step_interval=step_interval,
                                 step_rungs=step_rungs, bias_gain=bias_gain),
                online=online, params_hash=params_hash(self.params))
        except PlannerError as err:
            raise StartupError(str(err)) from None
        self.pending: dict[int, Future] = {}
        self.pending_impact: dict[int, int] = {}
        self.tracer = PathTracer(self, 'commander')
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
        self.create_timer(TICK_S, self.on_tick)
        declare_priority(self)
        self.publish_status()
        self.get_logger().info(f'commander node up: target {amplitude_deg:g} deg, feedback '
                               f'{feedback.value}, waiting for the first peak')

    @functools.lru_cache(maxsize=64)  # noqa: B019
    def nominal_of(self, amplitude: float) -> TableEntry:
        """Return the nominal transition of an amplitude, solved once."""
        return nominal_entry(self.params, amplitude)

    # --- parameters -------------------------------------------------------------------

    def on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Check every change first, then apply them all at once."""
        supervisor = self.supervisor
        for parameter in parameters:
            why = None
            if parameter.name == 'amplitude_deg':
                why = supervisor.target_refusal(math.radians(parameter.value))
            elif parameter.name == 'feedback':
                try:
                    why = supervisor.feedback_refusal(Feedback.parse(parameter.value))
                except FeedbackError as err:
                    why = str(err)
            if why is not None:
                return SetParametersResult(successful=False, reason=why)
        for parameter in parameters:
            name, value = parameter.name, parameter.value
            if name == 'amplitude_deg':
                supervisor.set_target(math.radians(value))
                self.get_logger().info(f'target amplitude {value:g} deg')
            elif name == 'feedback':
                supervisor.set_feedback(Feedback.parse(value))
            elif name == 'amplitude_step_interval':
                supervisor.cycle.step_interval = value
            elif name == 'amplitude_step_rungs':
                supervisor.cycle.step_rungs = value
            elif name == 'bias_gain':
                supervisor.cycle.bias_gain = value
            elif name == 'answer_margin_s':
                supervisor.answer_margin_s = value
            elif name == 'deviation_wait_s':
                supervisor.deviation_wait_s = value
        self.publish_status()
        return SetParametersResult(successful=True)

    # --- inputs -------------------------------------------------------------------------

    def on_tables(self, msg: Float64MultiArray) -> None:
        """Remember which amplitudes the table server holds."""
        self.supervisor.set_tables(tuple(msg.data))

    def on_state(self, msg: JointState) -> None:
        """Feed a measured sample to the supervisor."""
        sample = pendulum_of(msg)
        if sample is None:
            return
        try:
            i = list(msg.name).index('paddle_joint')
            z_p = msg.position[i]
        except (ValueError, IndexError):
            return
        self.carry_out(self.supervisor.on_sample(StateSample(*sample), z_p, self.now_s()))

    def on_deviation(self, msg: ImpactDeviation) -> None:
        """Feed a measured deviation to the supervisor."""
        self.tracer.mark(msg.impact_index, PathTrace.DEVIATION_RECEIVED)
        deviation = Deviation(to_seconds(msg.header.stamp), msg.side, msg.amplitude,
                              msg.delta_phi, msg.delta_phi_dot, msg.sample_gap)
        self.carry_out(self.supervisor.on_deviation(msg.impact_index, deviation,
                                                    self.now_s()))

    def on_answer(self, token: int, future: Future) -> None:
        """Feed the table server's answer to the supervisor."""
        self.pending.pop(token, None)
        index = self.pending_impact.pop(token, None)
        if index is not None:
            self.tracer.mark(index, PathTrace.ANSWER_RECEIVED)
        now = self.now_s()
        response = future.result()
        if response is None:
            actions = self.supervisor.on_answer(token, None, 'no answer', now)
        elif not response.success:
            actions = self.supervisor.on_answer(token, None, f'table server: '
                                                f'{response.message}', now)
        else:
            plan = answer_plan(response)
            if isinstance(plan, str):
                actions = self.supervisor.on_answer(token, None, f'unusable trajectory: {plan}',
                                                    now)
            else:
                actions = self.supervisor.on_answer(token, plan, '', now,
                                                    amplitude=response.amplitude or None,
                                                    params_hash=response.params_hash)
        self.carry_out(actions)

    def on_tick(self) -> None:
        """Let the supervisor check its deadlines."""
        actions = self.supervisor.on_tick(self.now_s())
        for token in list(self.pending):
            if self.supervisor.pending is None or self.supervisor.pending.token != token:
                self.pending.pop(token).cancel()
                self.pending_impact.pop(token, None)
        self.carry_out(actions)

    # --- outputs ------------------------------------------------------------------------

    def carry_out(self, actions: list[Action]) -> None:
        """Turn the supervisor's actions into messages, requests and log lines."""
        if not actions:
            return
        planned: Planned | None = None
        for action in actions:
            if isinstance(action, Planned):
                planned = action
                if action.source is Source.NOMINAL:
                    self.tracer.mark(action.request.impact.index, PathTrace.FALLBACK)
            elif isinstance(action, CommandPaddle):
                paddle = action.plan
                raw = encode_paddle_trajectory(paddle.start, paddle.t - paddle.start, paddle.z,
                                               paddle.z_dot, paddle.z_ddot)
                if planned is not None:
                    # Marked as it goes out: publish() may return after the plant has it.
                    self.tracer.mark(planned.request.impact.index, PathTrace.PLAN_PUBLISHED)
                self.trajectories.publish(raw)
                if planned is not None:
                    impact = planned.request.impact
                    self.tracer.publish(impact.index, to_time(impact.time),
                                        to_time(paddle.start))
                    planned = None
            elif isinstance(action, PublishImpact):
                impact = action.impact
                self.schedules.publish(ImpactSchedule(
                    impact_time=to_time(impact.time), side=impact.side,
                    amplitude=impact.amplitude, impact_index=impact.index))
            elif isinstance(action, AskTable):
                self.ask(action)
            elif isinstance(action, Event):
                self.log(action)
        self.publish_status()

    def ask(self, ask: AskTable) -> None:
        """Send a table request; its answer comes back to on_answer."""
        if not self.client.service_is_ready():
            self.carry_out(self.supervisor.on_no_service(ask.token))
            return
        request = ask.request
        self.tracer.mark(request.impact.index, PathTrace.REQUEST_SENT)
        future = self.client.call_async(GetPaddleTrajectory.Request(
            amplitude=request.amplitude, side=request.side, delta_phi=request.delta_phi,
            delta_phi_dot=request.delta_phi_dot, start_time=to_time(request.impact.time),
            feedback=ask.feedback.value, flat=True))
        self.pending[ask.token] = future
        self.pending_impact[ask.token] = request.impact.index
        future.add_done_callback(functools.partial(self.on_answer, ask.token))

    def log(self, event: Event) -> None:
        """Log an event: fallbacks and refusals as warnings, the rest as information."""
        if event.kind in (EventKind.FALLBACK, EventKind.APPROACH_REFUSED,
                          EventKind.SWING_UP_FAILED):
            self.get_logger().warning(event.text, throttle_duration_sec=
                                      2.0 if event.kind is EventKind.FALLBACK else 0.0)
        else:
            self.get_logger().info(event.text)

    def publish_status(self) -> None:
        """Publish what the commander is doing (latched)."""
        status = self.supervisor.status()
        msg = CommanderStatus(
            mode=status.mode.value, feedback=status.feedback.value,
            active_amplitude_deg=math.degrees(status.active_amplitude),
            target_amplitude_deg=math.degrees(status.target_amplitude),
            impact_count=status.impact_count, fallbacks=status.fallbacks,
            last_fallback_reason=status.last_fallback_reason,
            table_answers=status.table_answers, online_answers=status.online_answers,
            online_misses=status.online_misses)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.status.publish(msg)

    def now_s(self) -> float:
        """Return the node clock in seconds."""
        return self.get_clock().now().nanoseconds * 1e-9


def main(args: Sequence[str] | None = None) -> int:
    """Run the commander node."""
    return run_node(CommanderNode, args)
