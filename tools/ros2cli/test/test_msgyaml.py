"""Message <-> YAML as ros2 topic echo prints and ros2 topic pub fills (pure, no graph)."""

from __future__ import annotations

from geometry_msgs.msg import Pose
import pytest
from sbj_ros2cli.errors import TypeNotFoundError
from sbj_ros2cli.msgyaml import (
    FieldType,
    import_type,
    message_to_yaml,
    parse_field_type,
    set_message_fields,
)
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import String, UInt8MultiArray
from visualization_msgs.msg import MarkerArray


@pytest.mark.parametrize(('text', 'parsed'), [
    ('double', FieldType('double', 'single')),
    ('sequence<double>', FieldType('double', 'sequence')),
    ('sequence<string, 5>', FieldType('string', 'bounded', 5)),
    ('double[9]', FieldType('double', 'array', 9)),
    ('std_msgs/Header', FieldType('std_msgs/Header', 'single')),
    ('sequence<visualization_msgs/Marker>', FieldType('visualization_msgs/Marker', 'sequence')),
])
def test_parse_field_type(text: str, parsed: FieldType) -> None:
    assert parse_field_type(text) == parsed


def test_echo_layout_of_a_joint_state() -> None:
    msg = JointState(name=['pivot', 'paddle'], position=[0.5, -1.25])
    msg.header.stamp.sec = 12
    msg.header.frame_id = 'world'
    assert message_to_yaml(msg) == (
        'header:\n  stamp:\n    sec: 12\n    nanosec: 0\n  frame_id: world\n'
        'name:\n- pivot\n- paddle\nposition:\n- 0.5\n- -1.25\nvelocity: []\neffort: []\n')


def test_echo_fixed_arrays_truncation_and_abbreviation() -> None:
    info = CameraInfo()
    info.k[0] = 2.0
    assert 'k:\n- 2.0\n- 0.0\n' in message_to_yaml(info)
    assert "k: '<array type: double[9]>'" in message_to_yaml(info, no_arr=True)
    assert message_to_yaml(String(data='x' * 10), truncate_length=4) == 'data: xxxx...\n'
    assert message_to_yaml(String(data='abc'), no_str=True) == "data: '<string length: <3>>'\n"
    data = message_to_yaml(UInt8MultiArray(data=[1, 2, 3, 4]), truncate_length=2)
    assert data.endswith("data:\n- 1\n- 2\n- '...'\n")
    assert "position: '<sequence type: double, length: 1>'\n" in message_to_yaml(
        JointState(position=[1.0]), no_arr=True)


def test_flow_style_applies_to_lists_as_in_rosidl_runtime_py() -> None:
    # Its OrderedDict representer makes block mappings whatever the flow style; lists follow it.
    assert message_to_yaml(Pose(), flow_style=True).startswith('position:\n  x: 0.0\n')
    assert 'position: [1.0, 2.0]\n' in message_to_yaml(JointState(position=[1.0, 2.0]),
                                                        flow_style=True)


def test_fill_nested_and_sequences_of_messages() -> None:
    msg = MarkerArray()
    set_message_fields(msg, {'markers': [{'id': 3, 'points': [{'x': 1}], 'scale': {'x': 2}}]})
    marker = msg.markers[0]
    assert (marker.id, marker.points[0].x, marker.scale.x) == (3, 1.0, 2.0)
    state = JointState()
    set_message_fields(state, {'name': ['a'], 'position': [1, 2.5]})
    assert list(state.position) == [1.0, 2.5]


def test_fill_header_auto_leaves_a_stamp_setter() -> None:
    state = JointState()
    setters = set_message_fields(state, {'header': 'auto'})
    assert len(setters) == 1
    setters[0](type(state.header.stamp)(sec=7))
    assert state.header.stamp.sec == 7


def test_fill_unknown_field_names_the_field() -> None:
    with pytest.raises(AttributeError, match="'JointState' object has no attribute 'positions'"):
        set_message_fields(JointState(), {'positions': [1.0]})


def test_import_type() -> None:
    assert import_type('sensor_msgs/msg/JointState') is JointState
    assert import_type('sensor_msgs/JointState') is JointState
    with pytest.raises(TypeNotFoundError, match='The passed message type is invalid'):
        import_type('sensor_msgs/msg/Nope')
