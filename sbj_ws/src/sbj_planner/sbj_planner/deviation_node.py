"""Deviation of the pendulum at each nominal impact."""

from __future__ import annotations

from collections.abc import Sequence

from rclpy.context import Context
from rclpy.node import Node
from sbj_interfaces.msg import ImpactDeviation, ImpactSchedule
from sbj_ros.convert import pendulum_of, to_seconds, to_time
from sbj_ros.node_main import NAMESPACE, run_node
from sbj_ros.params import declare
from sbj_ros.qos import COMMAND_QOS, STATE_QOS
from sensor_msgs.msg import JointState

from sbj_planner.deviation import Deviation, Pending, SampleWindow, StateSample


class DeviationNode(Node):
    """Publishes /sbj/impact_deviation at each scheduled nominal impact."""

    def __init__(self, context: Context | None = None) -> None:
        super().__init__('deviation', namespace=NAMESPACE, context=context)
        self.max_gap_s = declare(
            self, 'max_sample_gap_s', 0.02,
            'Widest gap between the two samples around an impact that is still interpolated.',
            low=0.001, high=0.2).value
        self.give_up_s = declare(
            self, 'give_up_after_s', 0.04,
            'How long after a nominal impact to wait for the sample that brackets it.',
            low=0.001, high=1.0).value
        self.window = SampleWindow(keep_s=2.0)
        self.pending: dict[int, ImpactSchedule] = {}
        self.published = 0
        self.missed = 0
        self.publisher = self.create_publisher(ImpactDeviation, 'impact_deviation', COMMAND_QOS)
        self.create_subscription(JointState, 'joint_states', self.on_state, STATE_QOS)
        self.create_subscription(ImpactSchedule, 'impact_schedule', self.on_schedule,
                                 COMMAND_QOS)
        self.get_logger().info('deviation node up')

    def on_schedule(self, msg: ImpactSchedule) -> None:
        """Remember a coming nominal impact (a repeated index replaces the earlier one)."""
        if msg.side not in (ImpactSchedule.LEFT, ImpactSchedule.RIGHT):
            self.get_logger().warning(f'impact {msg.impact_index}: side {msg.side} is not '
                                      'LEFT (1) or RIGHT (-1); ignored')
            return
        self.pending[msg.impact_index] = msg
        self.try_pending()

    def on_state(self, msg: JointState) -> None:
        """Add a sample and answer every impact it now brackets."""
        sample = pendulum_of(msg)
        if sample is None:
            self.get_logger().warning('joint state without a finite pendulum_joint; ignored',
                                      throttle_duration_sec=5.0)
            return
        self.window.add(StateSample(*sample))
        if self.pending:
            self.try_pending()

    def try_pending(self) -> None:
        """Publish the deviations that can be computed; give up on those too old."""
        latest = self.window.latest
        if latest is None:
            return
        for index, schedule in sorted(self.pending.items()):
            t_impact = to_seconds(schedule.impact_time)
            result = self.window.deviation(t_impact, schedule.side, schedule.amplitude,
                                           self.max_gap_s)
            if isinstance(result, Deviation):
                self.publish(index, result)
                del self.pending[index]
            elif result is not Pending.NO_SAMPLE_AFTER or latest.t > t_impact + self.give_up_s:
                why = (result.value if result is not Pending.NO_SAMPLE_AFTER
                       else f'no sample within {self.give_up_s} s after it')
                self.get_logger().warning(
                    f'impact {index} at {t_impact:.3f} s: no deviation ({why})')
                self.missed += 1
                del self.pending[index]

    def publish(self, index: int, deviation: Deviation) -> None:
        """Publish one deviation."""
        msg = ImpactDeviation(side=deviation.side, amplitude=deviation.amplitude,
                              delta_phi=deviation.delta_phi,
                              delta_phi_dot=deviation.delta_phi_dot, impact_index=index,
                              sample_gap=deviation.sample_gap)
        msg.header.stamp = to_time(deviation.t_impact)
        self.publisher.publish(msg)
        self.published += 1


def main(args: Sequence[str] | None = None) -> int:
    """Run the deviation node."""
    return run_node(DeviationNode, args)
