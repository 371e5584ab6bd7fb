"""The info verbs' formatting and the interface files' lookup, without DDS."""

from __future__ import annotations

from pathlib import Path
import pickle

import pytest
from sbj_ros2cli import interface
from sbj_ros2cli.graph import (
    INFINITE_NS,
    EndpointInfo,
    NodeInfo,
    TopicInfo,
    is_hidden_node,
)
from sbj_ros2cli.node import info_lines
from sbj_ros2cli.topic import info_text


def _endpoint(**changes: object) -> EndpointInfo:
    fields: dict[str, object] = dict(
        node_name='talker', node_namespace='/sbj', topic_type='std_msgs/msg/String',
        topic_type_hash='RIHS01_' + 'ab' * 32, endpoint_type='PUBLISHER',
        gid=(1, 15, 120, 253) + (0,) * 12, reliability='RELIABLE', history='KEEP_LAST',
        depth=7, durability='TRANSIENT_LOCAL', lifespan_ns=INFINITE_NS,
        deadline_ns=INFINITE_NS, liveliness='AUTOMATIC',
        liveliness_lease_duration_ns=INFINITE_NS)
    fields.update(changes)
    return EndpointInfo(**fields)  # type: ignore[arg-type]


@pytest.mark.parametrize('qos_kwargs', [
    dict(depth=7, reliability='RELIABLE', durability='TRANSIENT_LOCAL'),
    dict(depth=1, history='KEEP_ALL', reliability='BEST_EFFORT',
         lifespan_ns=1_500_000_000, deadline_ns=20_000_000),
    dict(depth=0, history='UNKNOWN', liveliness='MANUAL_BY_TOPIC',
         liveliness_lease_duration_ns=3),
])
@pytest.mark.parametrize('type_hash', [b'\x17' * 32, None])
def test_endpoint_block_is_rclpys(qos_kwargs: dict[str, object], type_hash: bytes | None
                                  ) -> None:
    from rclpy.duration import Duration
    from rclpy.qos import (
        DurabilityPolicy,
        HistoryPolicy,
        LivelinessPolicy,
        QoSProfile,
        ReliabilityPolicy,
    )
    from rclpy.topic_endpoint_info import TopicEndpointInfo, TopicEndpointTypeEnum
    from rclpy.type_hash import TypeHash

    kw = {'history': 'KEEP_LAST', 'reliability': 'RELIABLE', 'durability': 'VOLATILE',
          'liveliness': 'AUTOMATIC',
          'lifespan_ns': INFINITE_NS, 'deadline_ns': INFINITE_NS,
          'liveliness_lease_duration_ns': INFINITE_NS, **qos_kwargs}
    qos = QoSProfile(
        depth=int(kw['depth']), history=HistoryPolicy[str(kw['history'])],
        reliability=ReliabilityPolicy[str(kw['reliability'])],
        durability=DurabilityPolicy[str(kw['durability'])],
        lifespan=Duration(nanoseconds=int(kw['lifespan_ns'])),
        deadline=Duration(nanoseconds=int(kw['deadline_ns'])),
        liveliness=LivelinessPolicy[str(kw['liveliness'])],
        liveliness_lease_duration=Duration(
            nanoseconds=int(kw['liveliness_lease_duration_ns'])))
    info = TopicEndpointInfo(
        node_name='talker', node_namespace='/sbj', topic_type='sensor_msgs/msg/JointState',
        topic_type_hash=TypeHash() if type_hash is None else TypeHash(1, type_hash),
        endpoint_type=TopicEndpointTypeEnum.SUBSCRIPTION,
        endpoint_gid=[1, 15, 120, 253, 74, 20, 223, 163] + [0] * 6 + [19, 3],
        qos_profile=qos)
    ours = EndpointInfo.from_rclpy(info)
    assert str(ours) == str(info)
    assert ours.topic_type_hash == ('INVALID' if type_hash is None else 'RIHS01_' + '17' * 32)


def test_infinite_is_rclpys_infinite() -> None:
    from rclpy.duration import Infinite

    assert Infinite.nanoseconds == INFINITE_NS


def _only_plain(value: object) -> bool:
    if isinstance(value, dict):
        return all(isinstance(k, str) and _only_plain(v) for k, v in value.items())
    if isinstance(value, list | tuple):
        return all(_only_plain(v) for v in value)
    return isinstance(value, str | int | float | bool) or value is None


def test_topic_and_node_info_cross_the_socket_as_plain_data() -> None:
    topic = TopicInfo(['std_msgs/msg/String'], 1, 1, [_endpoint()],
                      [_endpoint(endpoint_type='SUBSCRIPTION', durability='VOLATILE')])
    plain = topic.to_plain()
    assert _only_plain(plain)
    assert TopicInfo.from_plain(pickle.loads(pickle.dumps(plain))) == topic
    node = NodeInfo(2, [('/a', ['std_msgs/msg/String'])], [], [('/s', ['x/srv/Y'])], [], [],
                    [('/act', ['x/action/Z'])])
    plain = node.to_plain()
    assert _only_plain(plain)
    assert NodeInfo.from_plain(pickle.loads(pickle.dumps(plain))) == node


def test_topic_info_text() -> None:
    publisher = _endpoint()
    subscriber = _endpoint(node_name='listener', endpoint_type='SUBSCRIPTION',
                           durability='VOLATILE', gid=(1,) * 16)
    info = TopicInfo(['std_msgs/msg/String'], 1, 1, [publisher], [subscriber])
    assert info_text(info, verbose=False) == (
        'Type: std_msgs/msg/String\nPublisher count: 1\nSubscription count: 1\n')
    assert info_text(info, verbose=True) == (
        'Type: std_msgs/msg/String\n\nPublisher count: 1\n\n'
        f'{publisher}\n\nSubscription count: 1\n\n{subscriber}\n\n')
    assert str(publisher).splitlines() == [
        'Node name: talker',
        'Node namespace: /sbj',
        'Topic type: std_msgs/msg/String',
        'Topic type hash: RIHS01_' + 'ab' * 32,
        'Endpoint type: PUBLISHER',
        'GID: 01.0f.78.fd.00.00.00.00.00.00.00.00.00.00.00.00',
        'QoS profile:',
        '  Reliability: RELIABLE',
        '  History (Depth): KEEP_LAST (7)',
        '  Durability: TRANSIENT_LOCAL',
        '  Lifespan: Infinite',
        '  Deadline: Infinite',
        '  Liveliness: AUTOMATIC',
        '  Liveliness lease duration: Infinite',
    ]


def test_topic_info_with_two_types_prints_the_list_as_stock() -> None:
    info = TopicInfo(['a/msg/X', 'b/msg/Y'], 2, 0)
    assert info_text(info, verbose=False).splitlines()[0] == "Type: ['a/msg/X', 'b/msg/Y']"


def test_node_info_lines_empty_sections_and_hidden_names() -> None:
    info = NodeInfo(
        1,
        subscribers=[('/sbj/cmd', ['std_msgs/msg/String'])],
        publishers=[('/rosout', ['rcl_interfaces/msg/Log']),
                    ('/sbj/_private', ['std_msgs/msg/String']),
                    ('/sbj/two', ['a/msg/X', 'b/msg/Y'])],
        service_servers=[('/sbj/talker/enable', ['std_srvs/srv/SetBool'])],
        service_clients=[], action_servers=[],
        action_clients=[('/_hidden/act', ['x/action/Z'])])
    assert info_lines('/sbj/talker', info, include_hidden=False) == [
        '/sbj/talker',
        '  Subscribers:',
        '    /sbj/cmd: std_msgs/msg/String',
        '  Publishers:',
        '    /rosout: rcl_interfaces/msg/Log',
        '    /sbj/two: a/msg/X, b/msg/Y',
        '  Service Servers:',
        '    /sbj/talker/enable: std_srvs/srv/SetBool',
        '  Service Clients:',
        '',
        '  Action Servers:',
        '',
        '  Action Clients:',
        '',
    ]
    shown = info_lines('/sbj/talker', info, include_hidden=True)
    assert '    /sbj/_private: std_msgs/msg/String' in shown
    assert shown[-1] == '    /_hidden/act: x/action/Z'


@pytest.mark.parametrize(('name', 'hidden'), [
    ('/_ros2cli_daemon_0_ab', True), ('/sbj/_x', True), ('/_private/talker', False),
    ('/sbj/talker', False)])
def test_hidden_nodes_by_their_own_name_only(name: str, hidden: bool) -> None:
    assert is_hidden_node(name) is hidden


# ---- ros2 interface

FILES = {
    'pkg/msg/Outer': ('# The outer message.\n'
                      '\n'
                      'uint8 MODE_A = 1  # first mode\n'
                      'pkg/Inner inner  # the nested one\n'
                      'Inner[] more\n'
                      'float64[3] values\n'),
    'pkg/msg/Inner': ('# Inner doc\n'
                      '#\n'
                      '\n'
                      'builtin_interfaces/Time stamp # when\n'
                      'string name\n'),
    'builtin_interfaces/msg/Time': '# Seconds\nint32 sec\n\n# Nanoseconds\nuint32 nanosec\n',
    'pkg/srv/Do': 'pkg/Inner request # in\n---\nbool ok\n',
}


def _read(identifier: str) -> str:
    try:
        return FILES[identifier]
    except KeyError:
        raise interface.InterfaceLookupError(f'no {identifier}') from None


def test_show_expands_nested_types_with_tabs_without_their_comments() -> None:
    # Stock cuts a trailing comment one character before its text, so that '#' stays (and
    # keeps a bare '#' line): what Jazzy prints, e.g. for sensor_msgs/msg/NavSatFix.
    assert list(interface.show_lines('pkg/msg/Outer', _read)) == [
        '# The outer message.',
        '',
        'uint8 MODE_A = 1  # first mode',
        'pkg/Inner inner  # the nested one',
        '\t#',
        '\tbuiltin_interfaces/Time stamp #',
        '\t\tint32 sec',
        '\t\tuint32 nanosec',
        '\tstring name',
        'Inner[] more',  # a type of the same package, written without it
        '\t#',
        '\tbuiltin_interfaces/Time stamp #',
        '\t\tint32 sec',
        '\t\tuint32 nanosec',
        '\tstring name',
        'float64[3] values',
    ]


def test_show_no_comments_and_all_comments() -> None:
    assert list(interface.show_lines('pkg/msg/Outer', _read, comments=False))[:3] == [
        'uint8 MODE_A = 1  #', 'pkg/Inner inner  #', '\t#']
    assert list(interface.show_lines('pkg/msg/Inner', _read, nested_comments=True)) == [
        '# Inner doc', '#', '', 'builtin_interfaces/Time stamp # when',
        '\t# Seconds', '\tint32 sec', '', '\t# Nanoseconds', '\tuint32 nanosec',
        'string name']


def test_show_service_keeps_the_separator() -> None:
    assert list(interface.show_lines('pkg/srv/Do', _read)) == [
        'pkg/Inner request # in', '\t#', '\tbuiltin_interfaces/Time stamp #', '\t\tint32 sec',
        '\t\tuint32 nanosec', '\tstring name', '---', 'bool ok']


def test_show_refuses_a_name_without_three_parts() -> None:
    with pytest.raises(interface.InterfaceLookupError,
                       match=r"^Invalid name 'pkg/Outer'. Expected three parts separated by '/'$"):
        list(interface.show_lines('pkg/Outer', _read))


def _prefix(tmp_path: Path) -> Path:
    """Make an install prefix with package `pkg`: two messages, a service, a hidden part."""
    index = tmp_path / 'share' / 'ament_index' / 'resource_index'
    (index / 'packages').mkdir(parents=True)
    (index / 'packages' / 'pkg').write_text('')
    (index / 'packages' / 'plain').write_text('')  # a package without interfaces
    (index / 'rosidl_interfaces').mkdir()
    (index / 'rosidl_interfaces' / 'pkg').write_text(
        'msg/Inner.idl\nmsg/Inner.msg\nmsg/Outer.idl\nmsg/Outer.msg\nsrv/Do.idl\nsrv/Do.srv\n'
        'srv/Do_Request.idl\nsrv/Do_Response.idl\n')
    for identifier in ('pkg/msg/Inner', 'pkg/msg/Outer', 'pkg/srv/Do'):
        path = tmp_path / 'share' / f'{identifier}.{identifier.split("/")[1]}'
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(FILES[identifier])
    return tmp_path


def test_interface_path_as_stock_finds_it(tmp_path: Path) -> None:
    search = [_prefix(tmp_path)]
    assert interface.interface_path('pkg/msg/Outer', search) == (
        tmp_path / 'share' / 'pkg' / 'msg' / 'Outer.msg')
    assert interface.interface_path('pkg/srv/Do.srv', search).name == 'Do.srv'
    with pytest.raises(interface.InterfaceLookupError, match=r"^Unknown package 'nope'$"):
        interface.interface_path('nope/msg/X', search)
    missing = tmp_path / 'share' / 'pkg' / 'msg' / 'Missing.idl'
    with pytest.raises(interface.InterfaceLookupError,
                       match=f"^Could not find the interface '{missing}'$"):
        interface.interface_path('pkg/msg/Missing', search)
    with pytest.raises(interface.InterfaceLookupError, match='Must not contain empty parts'):
        interface.interface_path('pkg//X', search)


def test_list_lines_and_index_entries(tmp_path: Path) -> None:
    search = [_prefix(tmp_path)]
    entries = interface.index_entries(None, search)
    assert list(entries) == ['pkg']
    assert interface.list_lines(entries, ['msg', 'srv', 'action']) == [
        'Messages:', '    pkg/msg/Inner', '    pkg/msg/Outer',
        'Services:', '    pkg/srv/Do',
        'Actions:']
    assert interface.list_lines(entries, ['srv']) == ['Services:', '    pkg/srv/Do']
    assert interface.interface_names(entries['pkg']) == ['msg/Inner', 'msg/Outer', 'srv/Do']
    assert interface.index_entries(['plain'], search) == {}
    with pytest.raises(interface.InterfaceLookupError, match=r"^Unknown package 'nope'$"):
        interface.index_entries(['nope'], search)
