"""The Foxglove bridge's pure parts: parameter conversion, selection, QoS, schemas, layout."""

from __future__ import annotations

import json
import math
from pathlib import Path
import re

from hypothesis import given
from hypothesis import strategies as st
import pytest
from rcl_interfaces.msg import ParameterType as RosType
from sbj_bringup.bridge_params import (
    ParameterConversionError,
    from_app,
    qualified_name,
    split_qualified_name,
    to_app,
)
from sbj_bringup.bridge_selection import (
    EndpointQos,
    PatternError,
    bridged_service,
    compile_patterns,
    selected,
    subscription_qos,
)
from sbj_bringup.foxglove_bridge import DEFAULT_SERVICES, DEFAULT_TOPICS
from sbj_bringup.message_schemas import SchemaError, message_schema, service_schemas

LAYOUT = Path(__file__).resolve().parents[1] / 'config' / 'foxglove_layout.json'

finite = st.floats(allow_nan=False, allow_infinity=False)


@pytest.mark.parametrize('kind, value', [
    (RosType.PARAMETER_BOOL, True),
    (RosType.PARAMETER_INTEGER, 7),
    (RosType.PARAMETER_DOUBLE, 21.5),
    (RosType.PARAMETER_STRING, 'online'),
    (RosType.PARAMETER_BYTE_ARRAY, b'\x00\xff'),
    (RosType.PARAMETER_BOOL_ARRAY, [True, False]),
    (RosType.PARAMETER_INTEGER_ARRAY, [1, -2]),
    (RosType.PARAMETER_DOUBLE_ARRAY, [20.0, 21.0]),
    (RosType.PARAMETER_STRING_ARRAY, ['a', 'b']),
])
def test_every_parameter_type_goes_to_the_app_and_back_unchanged(kind: int, value: object
                                                                  ) -> None:
    there = to_app('/sbj/x.p', from_app(value, kind))
    back = from_app(there.get_value(), kind)
    assert back.type == kind
    assert to_app('/sbj/x.p', back).get_value() == there.get_value() == value


@given(finite)
def test_a_double_parameter_takes_any_finite_number_the_app_sends(value: float) -> None:
    assert from_app(value, RosType.PARAMETER_DOUBLE).double_value == value
    assert from_app(int(value) if abs(value) < 1e15 else 1, RosType.PARAMETER_DOUBLE).type == \
        RosType.PARAMETER_DOUBLE


def test_whole_floats_are_integers_and_other_values_are_refused_with_the_reason() -> None:
    assert from_app(25.0, RosType.PARAMETER_INTEGER).integer_value == 25
    refusals = [
        (('abc', RosType.PARAMETER_DOUBLE), "got 'abc' (a str); the parameter takes a double"),
        ((True, RosType.PARAMETER_DOUBLE), 'got True (a bool); the parameter takes a double'),
        ((2.5, RosType.PARAMETER_INTEGER), 'got 2.5 (a float); the parameter takes an integer'),
        ((math.inf, RosType.PARAMETER_INTEGER), 'the parameter takes an integer'),
        (([1, 'x'], RosType.PARAMETER_DOUBLE_ARRAY), 'the parameter takes a double array'),
        (('ab', RosType.PARAMETER_STRING_ARRAY), 'the parameter takes a string array'),
        ((1, RosType.PARAMETER_NOT_SET), 'the parameter is not declared by the node'),
    ]
    for (value, kind), text in refusals:
        with pytest.raises(ParameterConversionError, match=re.escape(text)):
            from_app(value, kind)


def test_app_names_split_at_the_first_dot_after_the_node() -> None:
    assert split_qualified_name(qualified_name('/sbj/commander', 'amplitude_deg')) == \
        ('/sbj/commander', 'amplitude_deg')
    assert split_qualified_name('/sbj/sim.qos_overrides./sbj/joint_states.depth') == \
        ('/sbj/sim', 'qos_overrides./sbj/joint_states.depth')
    for bad in ('amplitude_deg', '/sbj/commander', '/sbj/commander.', 'sbj/commander.x'):
        with pytest.raises(ValueError, match=re.escape('/node.parameter')):
            split_qualified_name(bad)


def test_the_default_whitelists_forward_the_sbj_graph_and_diagnostics_only() -> None:
    topics = compile_patterns('topic_whitelist', DEFAULT_TOPICS)
    assert all(selected(t, topics) for t in ('/sbj/joint_states', '/sbj/markers',
                                             '/diagnostics', '/sbj/commander/status'))
    assert not any(selected(t, topics) for t in ('/rosout', '/parameter_events',
                                                 '/diagnostics_agg', '/other/sbj/x'))
    services = compile_patterns('service_whitelist', DEFAULT_SERVICES)
    assert bridged_service('/sbj/sim/apply_push', ['sbj_interfaces/srv/ApplyPush'], services)
    assert not bridged_service('/sbj/sim/get_parameters',
                               ['rcl_interfaces/srv/GetParameters'], services)
    assert not bridged_service('/sbj/x', ['a/srv/A', 'b/srv/B'], services)
    with pytest.raises(PatternError, match=r"topic_whitelist: '\(' is not a regular"):
        compile_patterns('topic_whitelist', ['('])


def test_the_subscription_matches_every_publisher_and_keeps_the_deepest_history() -> None:
    reliable_latched = EndpointQos(reliable=True, transient_local=True, depth=1)
    best_effort = EndpointQos(reliable=False, transient_local=False, depth=5)
    assert subscription_qos([reliable_latched]) == EndpointQos(True, True, 50)
    assert subscription_qos([reliable_latched, best_effort]) == EndpointQos(False, False, 50)
    assert subscription_qos([EndpointQos(True, False, 80)]).depth == 80
    assert subscription_qos([]) == EndpointQos(True, False, 50)


def test_schemas_carry_the_types_they_use_and_name_what_is_missing() -> None:
    joint_state = message_schema('sensor_msgs/msg/JointState')
    assert joint_state.startswith('std_msgs/Header header\n')
    assert '\nMSG: std_msgs/Header\n' in joint_state
    assert '\nMSG: builtin_interfaces/Time\n' in joint_state
    deviation = message_schema('sbj_interfaces/msg/ImpactDeviation')
    assert 'float64 delta_phi\n' in deviation and 'int8 LEFT=1' in deviation
    request, response = service_schemas('sbj_interfaces/srv/ApplyPush')
    assert request.startswith('float64 delta_phi\n') and 'MSG: builtin_interfaces/Time' in request
    assert response == 'bool success\nstring message\n'
    with pytest.raises(SchemaError, match="package 'no_such_pkg' is not installed"):
        message_schema('no_such_pkg/msg/X')
    with pytest.raises(SchemaError, match=re.escape('Missing.msg is missing')):
        message_schema('std_msgs/msg/Missing')
    with pytest.raises(SchemaError, match='is not an interface type'):
        message_schema('JointState')


def _panels(tree: object) -> list[str]:
    if isinstance(tree, str):
        return [tree]
    assert isinstance(tree, dict)
    return _panels(tree['first']) + _panels(tree['second'])


def test_the_layout_shows_topics_and_fields_that_exist_and_interval_23() -> None:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    from sbj_planner.cycle import INTERVAL_23

    layout = json.loads(LAYOUT.read_text())
    assert sorted(_panels(layout['layout'])) == sorted(layout['configById'])
    types = {'/sbj/joint_states': 'sensor_msgs/msg/JointState',
             '/sbj/impact_deviation': 'sbj_interfaces/msg/ImpactDeviation',
             '/sbj/commander/status': 'sbj_interfaces/msg/CommanderStatus',
             '/sbj/markers': 'visualization_msgs/msg/MarkerArray'}
    store = get_typestore(Stores.EMPTY)
    for msgtype in types.values():
        store.register(get_types_from_msg(message_schema(msgtype), msgtype))
    config = layout['configById']
    paths = [p['value'] for panel in config.values() for p in panel.get('paths', [])]
    paths += [panel['topicPath'] for panel in config.values() if 'topicPath' in panel]
    assert len(paths) == 5
    for path in paths:
        topic, _, field_path = path.partition('.')
        assert topic in types, path
        if field_path:
            field = re.sub(r'\[\d+\]$', '', field_path)
            assert field in [name for name, _ in store.fielddefs[types[topic]][1]], path
    assert list(config['3D!sbj_markers']['topics']) == ['/sbj/markers']
    bounds = {'Plot!sbj_delta_phi': INTERVAL_23[0], 'Plot!sbj_delta_phi_dot': INTERVAL_23[1]}
    for panel, bound in bounds.items():
        assert config[panel]['minYValue'] == pytest.approx(-bound, rel=1e-4)
        assert config[panel]['maxYValue'] == pytest.approx(bound, rel=1e-4)
    assert config['CallService!sbj_push']['serviceName'] == '/sbj/sim/apply_push'
