"""Deviation of the pendulum at each nominal impact (sbj_planner.deviation.DeviationTracker)."""

from __future__ import annotations

from collections.abc import Sequence

from rcl_interfaces.msg import SetParametersResult
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from sbj_interfaces.msg import ImpactDeviation, ImpactSchedule, PathTrace
from sbj_ros.claims import RoleClaim, refuse_and_stop
from sbj_ros.convert import pendulum_of, to_seconds, to_time
from sbj_ros.node_main import NAMESPACE, released_on_failure, run_node
from sbj_ros.params import declare, declare_priority
from sbj_ros.qos import COMMAND_QOS, STATE_QOS
from sbj_ros.trace import PathTracer, ns_of_time
from sensor_msgs.msg import JointState

from sbj_planner.deviation import (
    DeviationTracker,
    Measured,
    Missed,
    ScheduledDeviation,
    StateSample,
)

#: How often pending impacts are checked against give_up_after_s [s].
GIVE_UP_CHECK_S = 0.01


class DeviationNode(Node):
    """Publishes /sbj/impact_deviation at each scheduled nominal impact."""

    @released_on_failure
    def __init__(self, context: Context | None = None) -> None:
        super().__init__('deviation', namespace=NAMESPACE, context=context)
        max_gap_s = declare(
            self, 'max_sample_gap_s', 0.02,
            'Widest gap between the two samples around an impact that is still interpolated.',
            low=0.001, high=0.2).value
        give_up_s = declare(
            self, 'give_up_after_s', 0.04,
            'How long after a nominal impact to wait for the sample that brackets it.',
            low=0.001, high=1.0).value
        self.tracker = DeviationTracker(max_gap_s=max_gap_s, give_up_after_s=give_up_s)
        self.publisher = self.create_publisher(ImpactDeviation, 'impact_deviation', COMMAND_QOS)
        self.tracer = PathTracer(self, 'deviation')
        self.create_subscription(JointState, 'joint_states', self.on_state, STATE_QOS)
        self.create_subscription(ImpactSchedule, 'impact_schedule', self.on_schedule,
                                 COMMAND_QOS)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.create_timer(GIVE_UP_CHECK_S, self.on_tick)
        # One per graph: a second one refuses to run (sbj_ros.claims).
        self.claim = RoleClaim(self, 'deviation', refuse_and_stop(self))
        declare_priority(self)
        self.get_logger().info('deviation node up')

    def on_tick(self) -> None:
        """Give up on impacts whose bracketing sample has not come in time."""
        if self.tracker.pending:
            self.publish(list(self.tracker.tick(self.now_s())))

    def now_s(self) -> float:
        """Return the node clock [s]."""
        return self.get_clock().now().nanoseconds * 1e-9

    @property
    def published(self) -> int:
        """Return the deviations published so far."""
        return self.tracker.measured

    @property
    def missed(self) -> int:
        """Return the impacts without a deviation so far."""
        return self.tracker.missed

    def on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Apply the two time limits at once (the ranges are the descriptors')."""
        for parameter in parameters:
            if parameter.name == 'max_sample_gap_s':
                self.tracker.max_gap_s = float(parameter.value)
            elif parameter.name == 'give_up_after_s':
                self.tracker.give_up_after_s = float(parameter.value)
        return SetParametersResult(successful=True)

    def on_schedule(self, msg: ImpactSchedule) -> None:
        """Remember a coming nominal impact (a repeated index replaces the earlier one)."""
        try:
            answers = self.tracker.schedule(ScheduledDeviation(
                msg.impact_index, to_seconds(msg.impact_time), msg.side, msg.amplitude))
        except ValueError as err:
            self.get_logger().warning(f'{err}; ignored')
            return
        self.publish(answers)

    def on_state(self, msg: JointState) -> None:
        """Add a sample and answer every impact it now brackets."""
        received_ns = self.tracer.now_ns()
        sample = pendulum_of(msg)
        if sample is None:
            self.get_logger().warning('joint state without a finite pendulum_joint; ignored',
                                      throttle_duration_sec=5.0)
            return
        answers = self.tracker.add(StateSample(*sample), received_ns * 1e-9)
        if answers:
            stamp_ns = ns_of_time(msg.header.stamp)
            for answer in answers:
                self.tracer.mark(answer.index, PathTrace.SAMPLE_MEASURED, stamp_ns)
                self.tracer.mark(answer.index, PathTrace.SAMPLE_RECEIVED, received_ns)
            self.publish(answers)

    def publish(self, answers: list[Measured | Missed]) -> None:
        """Publish each deviation; log each miss."""
        for answer in answers:
            if isinstance(answer, Missed):
                self.get_logger().warning(f'impact {answer.index} at {answer.time:.3f} s: no '
                                          f'deviation ({answer.why})')
                self.tracer.drop(answer.index)
                continue
            deviation = answer.deviation
            msg = ImpactDeviation(side=deviation.side, amplitude=deviation.amplitude,
                                  delta_phi=deviation.delta_phi,
                                  delta_phi_dot=deviation.delta_phi_dot,
                                  impact_index=answer.index, sample_gap=deviation.sample_gap)
            msg.header.stamp = to_time(deviation.t_impact)
            # Marked as it goes out: publish() may return after the commander has it.
            self.tracer.mark(answer.index, PathTrace.DEVIATION_PUBLISHED)
            self.publisher.publish(msg)
            self.tracer.publish(answer.index, msg.header.stamp)


def main(args: Sequence[str] | None = None) -> int:
    """Run the deviation node."""
    return run_node(DeviationNode, args)
