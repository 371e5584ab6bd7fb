"""Every message and service of sbj_interfaces round-trips over DDS between two nodes."""

from __future__ import annotations

from typing import Any

import pytest

pytestmark = pytest.mark.ros


def filled_messages() -> list[Any]:
    from builtin_interfaces.msg import Time
    from sbj_interfaces.msg import BallState, CommanderStatus, ImpactDeviation, ImpactSchedule

    deviation = ImpactDeviation(side=ImpactDeviation.RIGHT, amplitude=0.349, delta_phi=0.001,
                                delta_phi_dot=-0.02, impact_index=7, sample_gap=0.005)
    deviation.header.stamp = Time(sec=12, nanosec=345)
    schedule = ImpactSchedule(impact_time=Time(sec=3, nanosec=937_500_000),
                              side=ImpactSchedule.LEFT, amplitude=0.349, impact_index=8)
    ball = BallState(phase=BallState.CONTACT, impacts=3)
    ball.position.x, ball.position.y = 0.3, 1.2
    ball.velocity.x, ball.velocity.y = 0.598, -4.594
    status = CommanderStatus(mode='juggling', feedback='nearest', active_amplitude_deg=21.0,
                             target_amplitude_deg=25.0, impact_count=40, fallbacks=1,
                             last_fallback_reason='late')
    return [deviation, schedule, ball, status]


@pytest.mark.parametrize('index', range(4))
def test_message_round_trip(ros_context: Any, waiter: Any, index: int) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    message = filled_messages()[index]
    talker = rclpy.create_node('talker', context=ros_context)
    listener = rclpy.create_node('listener', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(talker)
    executor.add_node(listener)
    received: list[Any] = []
    topic = f'/sbj_test/{type(message).__name__}'
    publisher = talker.create_publisher(type(message), topic, 10)
    listener.create_subscription(type(message), topic, received.append, 10)

    def spin() -> None:
        executor.spin_once(timeout_sec=0.05)

    waiter(lambda: publisher.get_subscription_count() > 0, 10.0, spin, 'the subscriber to match')
    publisher.publish(message)
    waiter(lambda: bool(received), 10.0, spin, f'{topic} to arrive')
    assert received[0] == message
    executor.shutdown()
    talker.destroy_node()
    listener.destroy_node()


def test_service_round_trips(ros_context: Any, waiter: Any) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sbj_interfaces.srv import ApplyPush, GetPaddleTrajectory
    from trajectory_msgs.msg import JointTrajectoryPoint

    server = rclpy.create_node('server', context=ros_context)
    client_node = rclpy.create_node('client', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(server)
    executor.add_node(client_node)

    def serve_trajectory(request: Any, response: Any) -> Any:
        response.success = request.side in (1, -1)
        response.message = f'a={request.delta_phi:.3f}'
        response.trajectory.joint_names = ['paddle_joint']
        response.trajectory.points = [JointTrajectoryPoint(positions=[0.1], velocities=[0.8])]
        response.index_a, response.index_b = 3, 4
        response.relaxed = True
        response.final_error_phi = 1e-4
        return response

    def serve_push(request: Any, response: Any) -> Any:
        response.success = True
        response.message = f'{request.delta_phi},{request.delta_phi_dot}'
        return response

    server.create_service(GetPaddleTrajectory, '/sbj_test/get_paddle_trajectory',
                          serve_trajectory)
    server.create_service(ApplyPush, '/sbj_test/apply_push', serve_push)
    trajectory_client = client_node.create_client(GetPaddleTrajectory,
                                                  '/sbj_test/get_paddle_trajectory')
    push_client = client_node.create_client(ApplyPush, '/sbj_test/apply_push')

    def spin() -> None:
        executor.spin_once(timeout_sec=0.05)

    waiter(lambda: trajectory_client.service_is_ready() and push_client.service_is_ready(),
           10.0, spin, 'the services to appear')
    future = trajectory_client.call_async(GetPaddleTrajectory.Request(
        amplitude=0.349, side=-1, delta_phi=0.002, delta_phi_dot=0.01, feedback='nearest'))
    waiter(future.done, 10.0, spin, 'the trajectory answer')
    answer = future.result()
    assert answer.success and answer.message == 'a=0.002'
    assert answer.trajectory.points[0].velocities[0] == pytest.approx(0.8)
    assert (answer.index_a, answer.index_b, answer.relaxed) == (3, 4, True)

    future = push_client.call_async(ApplyPush.Request(delta_phi=0.068, delta_phi_dot=-0.93))
    waiter(future.done, 10.0, spin, 'the push answer')
    assert future.result().success and future.result().message == '0.068,-0.93'
    executor.shutdown()
    server.destroy_node()
    client_node.destroy_node()
