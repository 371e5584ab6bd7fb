"""ros2 topic list|echo|hz|pub, ros2 service list|call, ros2 node list against live nodes."""

from __future__ import annotations

from collections.abc import Callable, Iterator
import re
import signal
import subprocess
import time
from typing import Any

import pytest
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool
import yaml

Ros2 = Callable[..., subprocess.CompletedProcess[str]]


@pytest.fixture(scope='module')
def graph(spinning_node: Any, wait_listed: Any) -> Iterator[Any]:
    """Run /sbj/talker: JointState at 20 Hz (sensor data), a String sink and a SetBool service."""
    holder = spinning_node('talker', namespace='/sbj')
    node = holder.node
    publisher = node.create_publisher(JointState, '/sbj/test_states', qos_profile_sensor_data)
    state = JointState(name=['pivot'], position=[0.25])
    node.create_timer(0.05, lambda: publisher.publish(state))
    holder.received = []
    node.create_subscription(String, '/sbj/cmd', lambda m: holder.received.append(m.data), 10)

    def enable(request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        response.success = request.data
        response.message = 'enabled' if request.data else 'disabled'
        return response

    node.create_service(SetBool, '/sbj/talker/enable', enable)
    holder.start()
    wait_listed(['topic', 'list'], '/sbj/test_states')
    wait_listed(['service', 'list'], '/sbj/talker/enable')
    yield holder
    holder.stop()


def wait_until(condition: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(0.02)


def test_topic_list_with_types(graph: Any, ros2: Ros2) -> None:
    result = ros2('topic', 'list', '-t')
    lines = result.stdout.splitlines()
    assert result.returncode == 0
    assert lines == sorted(lines)
    assert '/sbj/test_states [sensor_msgs/msg/JointState]' in lines, lines
    assert '/sbj/cmd [std_msgs/msg/String]' in lines, lines


def test_echo_once_prints_yaml_and_separator(graph: Any, ros2: Ros2) -> None:
    result = ros2('topic', 'echo', '/sbj/test_states', '--once')
    assert result.returncode == 0, result.stderr
    text, separator, rest = result.stdout.partition('---\n')
    assert (separator, rest) == ('---\n', '')
    assert 'name:\n- pivot\nposition:\n- 0.25\n' in text
    assert yaml.safe_load(text)['position'] == [0.25]


def test_hz_reports_about_once_a_second(graph: Any, ros2_command: str) -> None:
    process = subprocess.Popen([ros2_command, 'topic', 'hz', '/sbj/test_states'],
                               stdout=subprocess.PIPE, text=True)
    assert process.stdout is not None
    first = process.stdout.readline()
    second = process.stdout.readline()
    process.send_signal(signal.SIGINT)
    process.wait(timeout=10)
    rate = re.fullmatch(r'average rate: (\d+\.\d{3})\n', first)
    assert rate is not None, first
    assert 15.0 < float(rate[1]) < 25.0
    assert re.fullmatch(r'\tmin: \d+\.\d{3}s max: \d+\.\d{3}s std dev: \d+\.\d{5}s window: \d+\n',
                        second), second
    assert process.returncode == 2  # KeyboardInterrupt, as ros2cli returns signal.SIGINT


def test_pub_once_waits_for_the_subscriber(graph: Any, ros2: Ros2) -> None:
    result = ros2('topic', 'pub', '--once', '/sbj/cmd', 'std_msgs/msg/String', '{data: hello}')
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[-2:] == [
        "publishing #1: std_msgs.msg.String(data='hello')", '']
    wait_until(lambda: 'hello' in graph.received, 5.0, 'the message')


def test_pub_times(graph: Any, ros2: Ros2) -> None:
    result = ros2('topic', 'pub', '-t', '3', '-r', '20', '/sbj/cmd', 'std_msgs/String', 'data: x3')
    assert result.returncode == 0, result.stderr
    wait_until(lambda: graph.received.count('x3') == 3, 5.0, 'three messages')


@pytest.mark.parametrize(('values', 'message'), [
    ('{dat: x}', "Failed to populate field: 'String' object has no attribute 'dat'"),
    ('[1, 2]', 'The passed value needs to be a dictionary in YAML format'),
])
def test_pub_bad_values(ros2: Ros2, values: str, message: str) -> None:
    result = ros2('topic', 'pub', '--once', '/sbj/cmd', 'std_msgs/msg/String', values)
    assert (result.returncode, result.stderr) == (1, message + '\n')


def test_service_list_and_call(graph: Any, ros2: Ros2) -> None:
    listing = ros2('service', 'list', '-t').stdout.splitlines()
    assert '/sbj/talker/enable [std_srvs/srv/SetBool]' in listing, listing
    assert '/sbj/talker/set_parameters [rcl_interfaces/srv/SetParameters]' in listing, listing
    result = ros2('service', 'call', '/sbj/talker/enable', 'std_srvs/srv/SetBool', '{data: true}')
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    # Like stock, a fresh process that has not yet discovered the server says so first.
    if lines and lines[0] == 'waiting for service to become available...':
        lines = lines[1:]
    assert lines == [
        'requester: making request: std_srvs.srv.SetBool_Request(data=True)', '',
        'response:', "std_srvs.srv.SetBool_Response(success=True, message='enabled')", '']


def test_node_list(graph: Any, ros2: Ros2) -> None:
    result = ros2('node', 'list')
    assert result.returncode == 0
    assert '/sbj/talker' in result.stdout.splitlines(), result.stdout
