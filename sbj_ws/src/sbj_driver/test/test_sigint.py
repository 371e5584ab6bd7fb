"""SIGINT to a moving driver node (emulate:=true, its own process) brings the axis to rest."""

from __future__ import annotations

import json
import math
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from typing import Any

import pytest

pytestmark = pytest.mark.ros


def _lines(stream: Any, sink: queue.Queue[str]) -> None:
    for line in iter(stream.readline, ''):
        sink.put(line)


def test_sigint_brings_the_moving_axis_to_rest_before_exit(ros_context: Any,
                                                           waiter: Any) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sbj_ros.convert import paddle_trajectory
    from sbj_ros.qos import COMMAND_QOS, STATE_QOS
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    command = [sys.executable, '-c',
               'import sys; from sbj_driver.driver_node import main; sys.exit(main())',
               '--ros-args', '-p', 'emulate:=true', '-p', 'emulator_world:=clamped']
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True, env=dict(os.environ))
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=_lines, args=(process.stdout, lines), daemon=True).start()
    log: list[str] = []
    try:
        peer = rclpy.create_node('sigint_peer', context=ros_context)
        executor = SingleThreadedExecutor(context=ros_context)
        executor.add_node(peer)
        states: list[JointState] = []
        peer.create_subscription(JointState, '/sbj/joint_states', states.append, STATE_QOS)
        publisher = peer.create_publisher(JointTrajectory, '/sbj/paddle_trajectory', COMMAND_QOS)

        def spin() -> None:
            executor.spin_once(timeout_sec=0.02)
            while not lines.empty():
                log.append(lines.get())
            assert process.poll() is None, ''.join(log)

        waiter(lambda: publisher.get_subscription_count() > 0 and len(states) > 10, 30.0, spin,
               'the driver node (joint states, trajectory subscription)')
        # Down by 10 cm at a steady 0.4 m/s: still moving when the signal arrives.
        z0 = states[-1].position[1]
        start = time.time() + 0.05
        publisher.publish(paddle_trajectory(start, [0.0, 0.02, 0.25],
                                            [z0, z0 - 0.004, z0 - 0.096], [0.0, -0.4, -0.4],
                                            None))
        waiter(lambda: abs(states[-1].velocity[1]) > 0.3, 5.0, spin, 'the paddle moving')
        process.send_signal(signal.SIGINT)
        signalled = time.monotonic()
        code = process.wait(timeout=20.0)
        elapsed = time.monotonic() - signalled
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    time.sleep(0.1)
    while not lines.empty():
        log.append(lines.get())
    output = ''.join(log)
    finals = [line for line in log if line.startswith('FINAL ')]
    assert code == 0, output
    assert finals, output
    report = json.loads(finals[-1][len('FINAL '):])
    assert report['at_rest'] is True, output
    assert report['speed_at_request_mps'] > 0.3  # it was moving when SIGINT arrived
    assert report['braking_s'] < 0.2  # 0.4 m/s at 20 m/s^2 is 20 ms, plus settling
    assert report['drive_state'] == 'READY TO SWITCH ON'
    assert 'driver stopped: axis at rest' in output
    assert math.isfinite(report['position_m']) and 0.0 < report['position_m'] < z0 - 0.004
    assert elapsed < 5.0
