"""ros2 param: VALUE typing (pure) and the verbs against a node with a ranged DOUBLE."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
import subprocess
from typing import Any

import pytest
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    ParameterValue,
)
from rclpy.parameter import Parameter
from sbj_ros2cli.param import describe_lines, dump_text, get_line, nest_dotted, typed_value
import yaml

T = ParameterType

# How stock ros2cli types a value given on the command line (as YAML), with the cases of its
# own tests (ros2param/test/test_api.py).
TYPING = [
    ('1', T.PARAMETER_INTEGER, 1),
    ('-3', T.PARAMETER_INTEGER, -3),
    ('1.0', T.PARAMETER_DOUBLE, 1.0),
    ('25.0', T.PARAMETER_DOUBLE, 25.0),
    ('1e3', T.PARAMETER_STRING, '1e3'),
    ('1.0e+3', T.PARAMETER_DOUBLE, 1000.0),
    ('.inf', T.PARAMETER_DOUBLE, float('inf')),
    ('true', T.PARAMETER_BOOL, True),
    ('yes', T.PARAMETER_BOOL, True),
    ('on', T.PARAMETER_BOOL, True),
    ('off', T.PARAMETER_BOOL, False),
    ('!!str off', T.PARAMETER_STRING, 'off'),
    ('foo', T.PARAMETER_STRING, 'foo'),
    ('"1"', T.PARAMETER_STRING, '1'),
    ('""', T.PARAMETER_STRING, ''),
    ('~', T.PARAMETER_STRING, '~'),
    ('null', T.PARAMETER_STRING, 'null'),
    ('[1, 2, 3]', T.PARAMETER_INTEGER_ARRAY, [1, 2, 3]),
    ('[1.0, 2.5]', T.PARAMETER_DOUBLE_ARRAY, [1.0, 2.5]),
    ('[true, false]', T.PARAMETER_BOOL_ARRAY, [True, False]),
    ('[foo, bar]', T.PARAMETER_STRING_ARRAY, ['foo', 'bar']),
    ('[true,0.1,1]', T.PARAMETER_STRING, '[true,0.1,1]'),
    ('[1, 2.0]', T.PARAMETER_STRING, '[1, 2.0]'),
    ('["foo", "bar", "buzz"', T.PARAMETER_STRING, '["foo", "bar", "buzz"'),
]

FIELDS = {
    T.PARAMETER_BOOL: 'bool_value', T.PARAMETER_INTEGER: 'integer_value',
    T.PARAMETER_DOUBLE: 'double_value', T.PARAMETER_STRING: 'string_value',
    T.PARAMETER_BOOL_ARRAY: 'bool_array_value', T.PARAMETER_INTEGER_ARRAY: 'integer_array_value',
    T.PARAMETER_DOUBLE_ARRAY: 'double_array_value',
    T.PARAMETER_STRING_ARRAY: 'string_array_value',
}


@pytest.mark.parametrize(('text', 'kind', 'value'), TYPING)
def test_value_typing_matches_ros2cli(text: str, kind: int, value: Any) -> None:
    typed = typed_value(text)
    assert typed.type == kind
    field = getattr(typed, FIELDS[kind])
    assert (list(field) if kind >= T.PARAMETER_BOOL_ARRAY else field) == value


@pytest.mark.parametrize(('value', 'line'), [
    (ParameterValue(type=T.PARAMETER_DOUBLE, double_value=0.2), 'Double value is: 0.2'),
    (ParameterValue(type=T.PARAMETER_BOOL, bool_value=True), 'Boolean value is: True'),
    (ParameterValue(type=T.PARAMETER_INTEGER_ARRAY, integer_array_value=[1, 2]),
     'Integer values are: [1, 2]'),
    (ParameterValue(type=T.PARAMETER_STRING_ARRAY, string_array_value=['a']),
     "String values are: ['a']"),
    (ParameterValue(type=T.PARAMETER_NOT_SET), 'Parameter not set.'),
])
def test_get_labels(value: ParameterValue, line: str) -> None:
    assert get_line(value, hide_type=False) == line


def test_get_hide_type_prints_the_value_only() -> None:
    assert get_line(ParameterValue(type=T.PARAMETER_DOUBLE, double_value=0.2), True) == '0.2'


def test_dump_nests_dotted_names() -> None:
    assert nest_dotted({'a.b.c': 1, 'a.d': 2, 'e': 3}) == {'a': {'b': {'c': 1}, 'd': 2}, 'e': 3}
    assert yaml.safe_load(dump_text('/sbj/test', {'gains.kp': 2.0, 'x': [1, 2]})) == {
        '/sbj/test': {'ros__parameters': {'gains': {'kp': 2.0}, 'x': [1, 2]}}}


def test_describe_layout() -> None:
    descriptor = ParameterDescriptor(
        name='ids', type=T.PARAMETER_INTEGER_ARRAY, description='CAN ids', read_only=True,
        integer_range=[IntegerRange(from_value=0, to_value=10, step=2)])
    assert describe_lines(descriptor) == [
        'Parameter name: ids', '  Type: integer array', '  Description: CAN ids',
        '  Constraints:', '    Read only: true', '    Min value: 0', '    Max value: 10',
        '    Step: 2']


# ---- against a node --------------------------------------------------------------------------

@pytest.fixture(scope='module')
def test_node(spinning_node: Any, wait_listed: Any) -> Iterator[Any]:
    """Run /sbj/test with amplitude_deg, a DOUBLE limited to 20..30."""
    holder = spinning_node('test', namespace='/sbj')
    holder.node.declare_parameter('amplitude_deg', 22.0, ParameterDescriptor(
        description='Amplitude of the swing [deg]',
        floating_point_range=[FloatingPointRange(from_value=20.0, to_value=30.0)]))
    holder.node.declare_parameter('gains.kp', 2.0)
    holder.node.declare_parameter('port', 'can0', ParameterDescriptor(read_only=True))
    holder.start()
    wait_listed(['node', 'list'], '/sbj/test')
    yield holder
    holder.stop()


Ros2 = Callable[..., subprocess.CompletedProcess[str]]


def test_set_a_double(test_node: Any, ros2: Ros2) -> None:
    result = ros2('param', 'set', '/sbj/test', 'amplitude_deg', '25.0')
    assert (result.returncode, result.stdout, result.stderr) == (
        0, 'Set parameter successful\n', '')
    assert test_node.node.get_parameter('amplitude_deg').value == 25.0


def test_set_an_integer_on_a_double_fails_with_exit_0(test_node: Any, ros2: Ros2) -> None:
    result = ros2('param', 'set', '/sbj/test', 'amplitude_deg', '25')
    assert result.returncode == 0
    assert result.stderr == ('Setting parameter failed: Wrong parameter type, expected '
                             "'Type.DOUBLE' got 'Type.INTEGER'\n")


def test_set_out_of_range(test_node: Any, ros2: Ros2) -> None:
    result = ros2('param', 'set', 'sbj/test', 'amplitude_deg', '35.0')
    assert result.returncode == 0
    assert result.stderr == ('Setting parameter failed: Parameter amplitude_deg out of range '
                             'Min: 20.0, Max: 30.0, value: 35.0\n')


def test_unknown_node(test_node: Any, ros2: Ros2) -> None:
    result = ros2('param', 'set', '/sbj/nobody', 'amplitude_deg', '25.0')
    assert (result.returncode, result.stdout, result.stderr) == (1, '', 'Node not found\n')


def test_get_list_describe(test_node: Any, ros2: Ros2) -> None:
    test_node.node.set_parameters([Parameter('amplitude_deg', value=27.5)])
    got = ros2('param', 'get', '/sbj/test', 'amplitude_deg')
    assert (got.stdout, got.stderr) == ('Double value is: 27.5\n', '')
    got = ros2('param', 'get', '/sbj/test', 'port', '--hide-type')
    assert (got.stdout, got.stderr) == ('can0\n', '')
    listing = ros2('param', 'list', '/sbj/test').stdout.splitlines()
    assert listing == sorted(listing)
    assert {'  amplitude_deg', '  gains.kp', '  port', '  use_sim_time'} <= set(listing), listing
    described = ros2('param', 'describe', '/sbj/test', 'amplitude_deg')
    assert described.stdout.splitlines() == [
        'Parameter name: amplitude_deg', '  Type: double',
        '  Description: Amplitude of the swing [deg]', '  Constraints:',
        '    Min value: 20.0', '    Max value: 30.0'], described.stderr


def test_dump_then_load(test_node: Any, ros2: Ros2, tmp_path: Path) -> None:
    dumped = ros2('param', 'dump', '/sbj/test')
    assert dumped.returncode == 0, dumped.stderr
    params = yaml.safe_load(dumped.stdout)['/sbj/test']['ros__parameters']
    assert params['gains'] == {'kp': 2.0}, dumped.stdout
    params['gains']['kp'] = 3.5
    params['amplitude_deg'] = 21.0
    del params['port'], params['start_type_description_service']
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump({'/sbj/test': {'ros__parameters': params}}))
    loaded = ros2('param', 'load', '/sbj/test', str(path))
    assert loaded.returncode == 0, loaded.stderr
    assert 'Set parameter gains.kp successful' in loaded.stdout.splitlines()
    assert test_node.node.get_parameter('gains.kp').value == 3.5
    assert test_node.node.get_parameter('amplitude_deg').value == 21.0
