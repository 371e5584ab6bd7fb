import math
from typing import Any

import pytest

pytestmark = pytest.mark.ros


def test_deviation_node_answers_each_scheduled_impact(ros_context: Any, waiter: Any) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sbj_interfaces.msg import ImpactDeviation, ImpactSchedule
    from sbj_planner.deviation_node import DeviationNode
    from sbj_ros.convert import joint_state, to_time
    from sbj_ros.qos import COMMAND_QOS, STATE_QOS
    from sensor_msgs.msg import JointState

    node = DeviationNode(context=ros_context)
    peer = rclpy.create_node('peer', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(peer)
    states = peer.create_publisher(JointState, '/sbj/joint_states', STATE_QOS)
    schedules = peer.create_publisher(ImpactSchedule, '/sbj/impact_schedule', COMMAND_QOS)
    received: list[ImpactDeviation] = []
    peer.create_subscription(ImpactDeviation, '/sbj/impact_deviation', received.append,
                             COMMAND_QOS)

    def spin() -> None:
        executor.spin_once(timeout_sec=0.02)

    waiter(lambda: states.get_subscription_count() > 0 and schedules.get_subscription_count() > 0
           and node.publisher.get_subscription_count() > 0, 10.0, spin, 'matching')
    amplitude, omega = math.radians(20), 2 * math.pi / 1.875
    # Larger by 0.2 deg; the impact on the right (t = 0.9375) mirrors to the same deviation.
    measured = amplitude + math.radians(0.2)
    schedules.publish(ImpactSchedule(impact_time=to_time(0.9375), side=ImpactSchedule.RIGHT,
                                     amplitude=amplitude, impact_index=1))
    schedules.publish(ImpactSchedule(impact_time=to_time(1.875), side=ImpactSchedule.LEFT,
                                     amplitude=amplitude, impact_index=2))
    waiter(lambda: len(node.tracker.pending) == 2, 10.0, spin, 'the schedules to arrive')
    for k in range(0, 2000, 5):  # 200 Hz
        t = k * 1e-3
        states.publish(joint_state(t, measured * math.cos(omega * t),
                                   -measured * omega * math.sin(omega * t), 0.1, 0.0))
        spin()
    waiter(lambda: len(received) == 2, 10.0, spin, 'both deviations')
    right, left = sorted(received, key=lambda m: m.impact_index)
    for msg in (right, left):
        assert math.degrees(msg.delta_phi) == pytest.approx(0.2, abs=1e-4)
        assert abs(math.degrees(msg.delta_phi_dot)) < 0.01
    assert right.side == ImpactSchedule.RIGHT and right.header.stamp.nanosec == 937_500_000
    assert node.missed == 0
    executor.shutdown()
    node.destroy_node()
    peer.destroy_node()


def test_the_time_limits_take_effect_at_once(ros_context: Any) -> None:
    from rclpy.parameter import Parameter
    from sbj_interfaces.msg import ImpactSchedule
    from sbj_planner.deviation import StateSample
    from sbj_planner.deviation_node import DeviationNode
    from sbj_ros.convert import joint_state, to_time

    node = DeviationNode(context=ros_context)
    try:
        def feed(index: int, t_impact: float) -> None:
            node.on_schedule(ImpactSchedule(impact_time=to_time(t_impact), side=1,
                                            amplitude=math.radians(20.0), impact_index=index))
            for k in range(int(t_impact * 200) - 4, int(t_impact * 200) + 12):
                node.on_state(joint_state(k / 200, math.radians(20.0), 0.0, 0.1, 0.0))

        feed(1, 1.0025)
        assert (node.published, node.missed) == (1, 0)
        # Samples 5 ms apart are now too far apart to interpolate: the next impact is missed.
        assert node.set_parameters([Parameter('max_sample_gap_s', value=0.001)])[0].successful
        assert node.tracker.max_gap_s == 0.001
        feed(2, 2.0025)
        assert (node.published, node.missed) == (1, 1)
        assert node.set_parameters([Parameter('max_sample_gap_s', value=0.02),
                                    Parameter('give_up_after_s', value=0.001)])[0].successful
        assert node.tracker.give_up_after_s == 0.001
        node.on_schedule(ImpactSchedule(impact_time=to_time(2.5), side=1,
                                        amplitude=math.radians(20.0), impact_index=3))
        node.tracker.add(StateSample(2.499, math.radians(20.0), 0.0), now=1002.499)
        # The samples stop: by the clock (1000 s ahead of the stamps), the impact is given up
        # 1 ms after it.
        assert node.tracker.tick(1002.5009) == [] and node.tracker.pending
        missed = node.tracker.tick(1002.5011)
        assert [m.index for m in missed] == [3] and 'within 0.001 s' in missed[0].why
        assert node.missed == 2 and not node.tracker.pending
    finally:
        node.destroy_node()
