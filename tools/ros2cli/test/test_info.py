"""ros2 topic info, node info against live nodes; ros2 interface show|list on the index."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
import subprocess
import time
from typing import Any

import pytest

Ros2 = Callable[..., subprocess.CompletedProcess[str]]

TOPIC = '/sbj/info_chatter'
TALKER = '/sbj/info_talker'
LISTENER = '/sbj/info_listener'
TWIN = '/sbj/info_twin'
#: Through the daemon, and with a node of the command's own.
PATHS = [pytest.param((), id='daemon'), pytest.param(('--no-daemon',), id='no-daemon')]
#: Services every rclpy node of the default options serves.
PARAMETER_SERVICES = [
    ('describe_parameters', 'rcl_interfaces/srv/DescribeParameters'),
    ('get_parameter_types', 'rcl_interfaces/srv/GetParameterTypes'),
    ('get_parameters', 'rcl_interfaces/srv/GetParameters'),
    ('get_type_description', 'type_description_interfaces/srv/GetTypeDescription'),
    ('list_parameters', 'rcl_interfaces/srv/ListParameters'),
    ('set_parameters', 'rcl_interfaces/srv/SetParameters'),
    ('set_parameters_atomically', 'rcl_interfaces/srv/SetParametersAtomically'),
]


def wait_until(condition: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(0.05)


@pytest.fixture(scope='module')
def graph(spinning_node: Any, wait_listed: Any) -> Iterator[dict[str, Any]]:
    """Run a talker (RELIABLE, TRANSIENT_LOCAL, depth 7), a listener, twins and an observer.

    The observer, a node of its own context, sees the endpoints as any other participant
    does: what `ros2 topic info -v` prints must be its rclpy's TopicEndpointInfo blocks.
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    from std_srvs.srv import SetBool, Trigger

    talker = spinning_node('info_talker', namespace='/sbj')
    node = talker.node
    node.create_publisher(String, TOPIC, QoSProfile(
        depth=7, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    node.create_publisher(String, '/sbj/_info_hidden', 10)
    node.create_subscription(String, '/sbj/info_cmd', lambda _msg: None, 10)
    node.create_service(SetBool, f'{TALKER}/enable', lambda _req, resp: resp)
    node.create_client(Trigger, '/sbj/info_other/poke')
    listener = spinning_node('info_listener', namespace='/sbj')
    listener.node.create_subscription(String, TOPIC, lambda _msg: None, QoSProfile(depth=3))
    twins = [spinning_node('info_twin', namespace='/sbj') for _ in range(2)]
    observer = spinning_node('_info_observer', namespace='/sbj')
    holders = [talker, listener, *twins, observer]
    for holder in holders:
        holder.start()
    try:
        def observed() -> bool:
            infos = (observer.node.get_publishers_info_by_topic(TOPIC)
                     + observer.node.get_subscriptions_info_by_topic(TOPIC))
            return len(infos) == 2 and all(i.node_name != '_NODE_NAME_UNKNOWN_' for i in infos)

        wait_until(observed, 20.0, 'the observer to see both endpoints with their nodes')
        for name in (TALKER, LISTENER, TWIN):
            wait_listed(['node', 'list'], name)
        wait_listed(['topic', 'list'], TOPIC)
        yield {'talker': talker, 'listener': listener, 'observer': observer}
    finally:
        for holder in holders:
            holder.stop()


@pytest.mark.ros
@pytest.mark.parametrize('extra', PATHS)
def test_topic_info_counts(graph: dict[str, Any], ros2: Ros2, extra: tuple[str, ...]) -> None:
    result = ros2('topic', 'info', TOPIC, *extra)
    assert (result.returncode, result.stderr) == (0, ''), result
    assert result.stdout == (
        'Type: std_msgs/msg/String\nPublisher count: 1\nSubscription count: 1\n')


@pytest.mark.ros
@pytest.mark.parametrize('extra', PATHS)
def test_topic_info_verbose_prints_rclpys_endpoint_blocks(
        graph: dict[str, Any], ros2: Ros2, extra: tuple[str, ...]) -> None:
    observer = graph['observer'].node
    publisher, = observer.get_publishers_info_by_topic(TOPIC)
    subscription, = observer.get_subscriptions_info_by_topic(TOPIC)
    result = ros2('topic', 'info', '-v', TOPIC, *extra)
    assert (result.returncode, result.stderr) == (0, ''), result
    assert result.stdout == (
        'Type: std_msgs/msg/String\n\nPublisher count: 1\n\n'
        f'{publisher}\n\nSubscription count: 1\n\n{subscription}\n\n')
    blocks = result.stdout.split('\n\n')
    talker_lines = blocks[2].splitlines()
    assert talker_lines[:3] == [
        'Node name: info_talker', 'Node namespace: /sbj', 'Topic type: std_msgs/msg/String']
    assert talker_lines[3].startswith('Topic type hash: RIHS01_')
    assert talker_lines[4] == 'Endpoint type: PUBLISHER'
    # The QoS the talker was made with, as discovery carries it. Fast DDS does not send the
    # history and depth: rclpy reports UNKNOWN for them, and so does stock.
    assert '  Reliability: RELIABLE' in talker_lines
    assert '  Durability: TRANSIENT_LOCAL' in talker_lines
    history = next(line for line in talker_lines if line.startswith('  History (Depth): '))
    assert history in ('  History (Depth): UNKNOWN', '  History (Depth): KEEP_LAST (7)')
    listener_lines = blocks[4].splitlines()
    assert listener_lines[0] == 'Node name: info_listener'
    assert 'Endpoint type: SUBSCRIPTION' in listener_lines
    assert '  Durability: VOLATILE' in listener_lines


@pytest.mark.ros
def test_topic_info_finds_hidden_topics(graph: dict[str, Any], ros2: Ros2) -> None:
    result = ros2('topic', 'info', '/sbj/_info_hidden')
    assert result.returncode == 0, result
    assert result.stdout.splitlines()[1] == 'Publisher count: 1'


@pytest.mark.ros
@pytest.mark.parametrize('extra', PATHS)
def test_topic_info_unknown_topic(graph: dict[str, Any], ros2: Ros2,
                                  extra: tuple[str, ...]) -> None:
    result = ros2('topic', 'info', '/sbj/nothing_here', *extra)
    assert (result.returncode, result.stdout, result.stderr) == (
        1, '', "Unknown topic '/sbj/nothing_here'\n")


@pytest.mark.ros
def test_topic_info_takes_the_name_as_given(graph: dict[str, Any], ros2: Ros2) -> None:
    # As stock: no leading slash added.
    result = ros2('topic', 'info', TOPIC.lstrip('/'))
    assert (result.returncode, result.stderr) == (1, f"Unknown topic '{TOPIC.lstrip('/')}'\n")


def _talker_info(hidden: bool) -> list[str]:
    publishers = ['    /parameter_events: rcl_interfaces/msg/ParameterEvent',
                  '    /rosout: rcl_interfaces/msg/Log']
    if hidden:
        publishers.append('    /sbj/_info_hidden: std_msgs/msg/String')
    publishers.append(f'    {TOPIC}: std_msgs/msg/String')
    servers = sorted([(f'{TALKER}/{name}', kind) for name, kind in PARAMETER_SERVICES]
                     + [(f'{TALKER}/enable', 'std_srvs/srv/SetBool')])
    return [
        TALKER,
        '  Subscribers:',
        '    /sbj/info_cmd: std_msgs/msg/String',
        '  Publishers:',
        *publishers,
        '  Service Servers:',
        *(f'    {name}: {kind}' for name, kind in servers),
        '  Service Clients:',
        '    /sbj/info_other/poke: std_srvs/srv/Trigger',
        '  Action Servers:',
        '',
        '  Action Clients:',
        '',
    ]


@pytest.mark.ros
@pytest.mark.parametrize('extra', PATHS)
def test_node_info_sections(graph: dict[str, Any], ros2: Ros2, extra: tuple[str, ...]) -> None:
    result = ros2('node', 'info', TALKER, *extra)
    assert (result.returncode, result.stderr) == (0, ''), result
    assert result.stdout.splitlines() == _talker_info(hidden=False)


@pytest.mark.ros
def test_node_info_include_hidden(graph: dict[str, Any], ros2: Ros2) -> None:
    result = ros2('node', 'info', TALKER, '--include-hidden')
    assert result.returncode == 0, result
    assert result.stdout.splitlines() == _talker_info(hidden=True)
    # A hidden node only with --include-hidden, as stock.
    assert ros2('node', 'info', '/sbj/_info_observer').returncode == 1
    shown = ros2('node', 'info', '/sbj/_info_observer', '--include-hidden')
    assert (shown.returncode, shown.stdout.splitlines()[0]) == (0, '/sbj/_info_observer')


@pytest.mark.ros
@pytest.mark.parametrize('extra', PATHS)
def test_node_info_unknown_node(graph: dict[str, Any], ros2: Ros2,
                                extra: tuple[str, ...]) -> None:
    result = ros2('node', 'info', '/sbj/nobody', *extra)
    assert (result.returncode, result.stdout, result.stderr) == (
        1, '', "Unable to find node '/sbj/nobody'\n")
    result = ros2('node', 'info', TALKER.lstrip('/'), *extra)  # the name as given, as stock
    assert (result.returncode, result.stderr) == (
        1, f"Unable to find node '{TALKER.lstrip('/')}'\n")


@pytest.mark.ros
def test_node_info_warns_about_twins(graph: dict[str, Any], ros2: Ros2) -> None:
    result = ros2('node', 'info', TWIN)
    assert result.returncode == 0, result
    assert result.stderr == (
        f'There are 2 nodes in the graph with the exact name "{TWIN}". '
        'You are seeing information about only one of them.\n')
    assert result.stdout.splitlines()[:2] == [TWIN, '  Subscribers:']


# ---- ros2 interface (no graph)


def test_interface_show_nested_message(ros2: Ros2) -> None:
    result = ros2('interface', 'show', 'sensor_msgs/msg/JointState')
    assert (result.returncode, result.stderr) == (0, ''), result
    lines = result.stdout.splitlines()
    assert lines[0].startswith('# This is a message that holds data')
    body = lines[lines.index('std_msgs/Header header'):]
    assert body == [
        'std_msgs/Header header',
        '\tbuiltin_interfaces/Time stamp',
        '\t\tint32 sec',
        '\t\tuint32 nanosec',
        '\tstring frame_id',
        '',
        'string[] name',
        'float64[] position',
        'float64[] velocity',
        'float64[] effort',
    ]


def test_interface_show_service(ros2: Ros2) -> None:
    result = ros2('interface', 'show', 'std_srvs/srv/SetBool')
    assert (result.returncode, result.stderr) == (0, ''), result
    assert result.stdout == (
        'bool data # e.g. for hardware enabling / disabling\n'
        '---\n'
        'bool success   # indicate successful run of triggered service\n'
        'string message # informational, e.g. for error messages\n')
    result = ros2('interface', 'show', '--no-comments', 'std_srvs/srv/SetBool')
    assert result.stdout == 'bool data #\n---\nbool success   #\nstring message #\n'


def _own_file(relative: str) -> list[str]:
    source = Path(__file__).resolve().parents[3] / 'sbj_ws' / 'src' / 'sbj_interfaces'
    return [line.rstrip() for line in (source / relative).read_text().splitlines()]


def test_interface_show_own_types(ros2: Ros2) -> None:
    result = ros2('interface', 'show', 'sbj_interfaces/srv/ApplyPush')
    assert (result.returncode, result.stderr) == (0, ''), result
    expected = _own_file('srv/ApplyPush.srv')
    at = expected.index('builtin_interfaces/Time at') + 1
    expected[at:at] = ['\tint32 sec', '\tuint32 nanosec']
    assert result.stdout.splitlines() == expected
    result = ros2('interface', 'show', '--no-comments', 'sbj_interfaces/msg/BallState')
    assert result.returncode == 0, result
    assert result.stdout.splitlines() == [
        'uint8 FLIGHT = 0', 'uint8 CONTACT = 1', 'uint8 DROPPED = 2',
        'std_msgs/Header header',
        '\tbuiltin_interfaces/Time stamp', '\t\tint32 sec', '\t\tuint32 nanosec',
        '\tstring frame_id',
        'geometry_msgs/Point position', '\tfloat64 x', '\tfloat64 y', '\tfloat64 z',
        # rosidl_adapter takes a unit out of a comment: a comment of a unit alone is empty
        # then and, as with stock, not taken for a comment.
        '# [m/s]',
        'geometry_msgs/Vector3 velocity', '\tfloat64 x', '\tfloat64 y', '\tfloat64 z',
        'uint8 phase', 'uint32 impacts']


def test_interface_show_from_stdin(ros2_command: str) -> None:
    result = subprocess.run([ros2_command, 'interface', 'show', '--no-comments', '-'],
                            input='builtin_interfaces/msg/Time\n', capture_output=True,
                            text=True, timeout=30, check=False)
    assert (result.returncode, result.stdout) == (0, 'int32 sec\nuint32 nanosec\n'), result


@pytest.mark.parametrize(('name', 'message'), [
    ('nope_msgs/msg/X', "Unknown package 'nope_msgs'"),
    ('std_msgs/Header', "Invalid name 'std_msgs/Header'. Expected three parts separated by '/'"),
])
def test_interface_show_unknown(ros2: Ros2, name: str, message: str) -> None:
    result = ros2('interface', 'show', name)
    assert (result.returncode, result.stdout, result.stderr) == (1, '', message + '\n')


def test_interface_show_missing_interface_names_the_file(ros2: Ros2) -> None:
    result = ros2('interface', 'show', 'std_msgs/msg/Nope')
    assert result.returncode == 1
    assert result.stderr.startswith("Could not find the interface '")
    assert result.stderr.endswith("/share/std_msgs/msg/Nope.idl'\n"), result.stderr


def test_interface_list_and_package(ros2: Ros2) -> None:
    result = ros2('interface', 'list')
    assert result.returncode == 0, result
    lines = result.stdout.splitlines()
    titles = [line for line in lines if not line.startswith('    ')]
    assert titles == ['Messages:', 'Services:', 'Actions:']
    messages = lines[1:lines.index('Services:')]
    assert messages == sorted(messages)
    assert '    sbj_interfaces/msg/BallState' in messages
    assert '    sensor_msgs/msg/JointState' in messages
    services = lines[lines.index('Services:') + 1:lines.index('Actions:')]
    assert '    sbj_interfaces/srv/ApplyPush' in services
    assert not any('_Request' in line for line in lines)
    package = ros2('interface', 'package', 'sbj_interfaces')
    own = [line.strip() for line in lines if line.startswith('    sbj_interfaces/')]
    assert (package.returncode, package.stdout.splitlines()) == (0, own)
    unknown = ros2('interface', 'package', 'nope_msgs')
    assert (unknown.returncode, unknown.stderr) == (1, "Unknown package 'nope_msgs'\n")
    assert 'sbj_interfaces' in ros2('interface', 'packages', '-s').stdout.split()
