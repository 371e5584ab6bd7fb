"""The driver node in-process (emulate:=true, thread host) with its own rclpy Context."""

from __future__ import annotations

from collections.abc import Iterator
import itertools
import math
import statistics
import time
from typing import Any

import pytest

pytestmark = pytest.mark.ros


@pytest.fixture
def graph(ros_context: Any, waiter: Any, request: Any) -> Iterator[Any]:
    """Yield (node, peer, spin, waiter) with the driver up against the emulator.

    The thread host unless the test asks for another through indirect parametrisation.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sbj_driver.driver_node import DriverNode

    host = getattr(request, 'param', 'thread')
    node = DriverNode(context=ros_context, parameter_overrides=[
        Parameter('emulate', value=True), Parameter('cycle_host', value=host),
        Parameter('emulator_world', value='clamped'),
        Parameter('emulator_start_amplitude_deg', value=-12.0)])
    peer = rclpy.create_node('peer', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(peer)

    def spin() -> None:
        executor.spin_once(timeout_sec=0.02)

    try:
        yield node, peer, spin, waiter
    finally:
        report = node.shutdown_axis()
        assert report.at_rest, report
        executor.shutdown()
        node.destroy_node()
        peer.destroy_node()


def test_joint_states_follow_the_paddle_trajectory(graph: Any) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile
    from sbj_ros.convert import paddle_trajectory, to_seconds
    from sbj_ros.qos import COMMAND_QOS, STATE_QOS
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    _node, peer, spin, waiter = graph
    states: list[JointState] = []
    diagnostics: list[DiagnosticArray] = []
    # STATE_QOS's reliability with a deep reader: the rate below is the driver's, not the
    # number of samples this test's spin kept up with.
    deep = QoSProfile(depth=500, reliability=STATE_QOS.reliability)
    peer.create_subscription(JointState, '/sbj/joint_states', states.append, deep)
    peer.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, COMMAND_QOS)
    trajectories = peer.create_publisher(JointTrajectory, '/sbj/paddle_trajectory', COMMAND_QOS)
    waiter(lambda: trajectories.get_subscription_count() > 0 and len(states) > 20, 10.0, spin,
           'the trajectory subscription and joint states')
    first = states[-1]
    assert list(first.name) == ['pendulum_joint', 'paddle_joint']
    assert first.position[0] == pytest.approx(math.radians(-12.0), abs=1e-4)
    z0 = first.position[1]  # where the simulator starts it too: after the 20 deg left strike
    assert z0 == pytest.approx(0.1348, abs=1e-4)
    start = time.time() + 0.05
    t = [0.01 * k for k in range(41)]
    z = [z0 - 0.02 * (1.0 - math.cos(math.pi * tk / 0.4)) / 2.0 for tk in t]
    v = [-0.02 * math.pi / 0.8 * math.sin(math.pi * tk / 0.4) for tk in t]
    count = len(states)
    trajectories.publish(paddle_trajectory(start, t, z, v, [0.0] * len(t)))
    waiter(lambda: to_seconds(states[-1].header.stamp) > start + 0.5, 5.0, spin, 'the motion')
    moving = [s for s in states[count:] if start <= to_seconds(s.header.stamp) <= start + 0.4]
    assert moving
    for state in moving:
        expected = z0 - 0.01 * (1.0 - math.cos(math.pi * (to_seconds(state.header.stamp)
                                                           - start) / 0.4))
        assert state.position[1] == pytest.approx(expected, abs=1e-3)
    assert states[-1].position[1] == pytest.approx(z0 - 0.02, abs=2e-5)
    # About 200 Hz, stamps increasing.
    stamps = [to_seconds(s.header.stamp) for s in states[count:]]
    assert all(b > a for a, b in itertools.pairwise(stamps))
    # The publish rate from the median spacing of the stamps (5 ms of 1 kHz SYNCs): the
    # driver decimates by time, so SYNCs a loaded machine skipped do not stretch it (it read
    # 144 Hz in one CI run when the driver counted every 5th complete answer).
    rate = 1.0 / statistics.median(b - a for a, b in itertools.pairwise(stamps))
    assert 150.0 < rate < 210.0
    waiter(lambda: len(diagnostics) > 0, 3.0, spin, '/diagnostics')
    status = diagnostics[-1].status[0]
    values = {kv.key: kv.value for kv in status.values}
    assert status.name == 'sbj/driver: CAN cycle'
    assert values['driver state'] == 'enabled'
    assert 'SYNC->TPDO p50/p99/max [us]' in values and 'limiter' in values


@pytest.mark.parametrize('graph', ['thread', 'process'], indirect=True)
def test_every_rejected_trajectory_is_counted_once(graph: Any) -> None:
    # Two that do not parse (the node's), two whose knots go back in time (the CAN side's
    # parse), one that ended 10 s ago (the controller's): /diagnostics says 5, and stays there.
    from diagnostic_msgs.msg import DiagnosticArray
    from sbj_ros.convert import paddle_trajectory
    from sbj_ros.qos import COMMAND_QOS
    from trajectory_msgs.msg import JointTrajectory

    _node, peer, spin, waiter = graph
    diagnostics: list[DiagnosticArray] = []
    peer.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, COMMAND_QOS)
    trajectories = peer.create_publisher(JointTrajectory, '/sbj/paddle_trajectory', COMMAND_QOS)
    waiter(lambda: trajectories.get_subscription_count() > 0 and bool(diagnostics), 15.0, spin,
           'the trajectory subscription and /diagnostics')

    def counts() -> tuple[int, int]:
        values = {kv.key: kv.value for kv in diagnostics[-1].status[0].values}
        accepted, rejected = values['trajectories accepted/rejected'].split('/')
        return int(accepted), int(rejected)

    assert counts() == (0, 0)
    start = time.time() + 0.5
    wrong_joint = paddle_trajectory(start, [0.0, 0.1], [0.13, 0.13], [0.0, 0.0], [0.0, 0.0])
    wrong_joint.joint_names = ['elbow']
    backwards = paddle_trajectory(start, [0.0, 0.1, 0.05], [0.13] * 3, [0.0] * 3, [0.0] * 3)
    stale = paddle_trajectory(start - 10.5, [0.0, 0.1], [0.13] * 2, [0.0] * 2, [0.0] * 2)
    for msg in (wrong_joint, wrong_joint, backwards, backwards, stale):
        trajectories.publish(msg)
    waiter(lambda: counts()[1] >= 5, 10.0, spin, 'five rejections in /diagnostics')
    seen = len(diagnostics)
    waiter(lambda: len(diagnostics) >= seen + 2, 5.0, spin, 'two more diagnostics')
    assert counts() == (0, 5)
    values = {kv.key: kv.value for kv in diagnostics[-1].status[0].values}
    assert values['last rejection'].startswith('stale trajectory refused'), values


def test_reset_fault_service(graph: Any) -> None:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from sbj_ros.qos import COMMAND_QOS
    from std_srvs.srv import Trigger

    node, peer, spin, waiter = graph
    diagnostics: list[DiagnosticArray] = []
    peer.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, COMMAND_QOS)
    client = peer.create_client(Trigger, '/sbj/driver/reset_fault')
    waiter(client.service_is_ready, 10.0, spin, 'the reset_fault service')

    def call() -> Any:
        future = client.call_async(Trigger.Request())
        waiter(future.done, 10.0, spin, 'the reset_fault answer')
        return future.result()

    answer = call()
    assert not answer.success and 'not in fault' in answer.message
    assert node.host.inject_fault('over_current') == (True, 'injected over_current')
    waiter(lambda: bool(diagnostics) and diagnostics[-1].status[0].level
           == DiagnosticStatus.ERROR, 5.0, spin, 'the fault in /diagnostics')
    assert '0x2310' in diagnostics[-1].status[0].message
    answer = call()
    assert answer.success, answer.message

    def state() -> str:
        values = {kv.key: kv.value for kv in diagnostics[-1].status[0].values}
        return values['driver state']

    # OK, or WARN if this loaded machine made the cycle miss a SYNC in that second.
    waiter(lambda: state() == 'enabled' and diagnostics[-1].status[0].level
           != DiagnosticStatus.ERROR, 5.0, spin, 'the driver enabled again')


def test_the_emulated_drive_gets_a_longer_silence_watchdog_unless_set(ros_context: Any) -> None:
    from rclpy.parameter import Parameter
    from sbj_driver.config import DriverConfig
    from sbj_driver.driver_node import EMULATED_WATCHDOG_SILENT_CYCLES, DriverNode

    common = [Parameter('emulate', value=True), Parameter('cycle_host', value='thread'),
              Parameter('emulator_world', value='clamped')]
    for extra, expected in (([], EMULATED_WATCHDOG_SILENT_CYCLES),
                            ([Parameter('watchdog_silent_cycles', value=7)], 7)):
        node = DriverNode(context=ros_context, parameter_overrides=common + extra)
        try:
            assert node.get_parameter('watchdog_silent_cycles').value == expected
            assert node.host.runtime.config.watchdog_silent_cycles == expected  # type: ignore[attr-defined]
        finally:
            assert node.shutdown_axis().at_rest
            node.destroy_node()
    assert DriverConfig().watchdog_silent_cycles == 20  # the hardware default
