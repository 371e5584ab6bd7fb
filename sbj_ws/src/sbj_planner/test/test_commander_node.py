"""The commander node in process: its parameters reach the supervisor at once, or say why not."""

from __future__ import annotations

import math
from typing import Any

import pytest

pytestmark = pytest.mark.ros


@pytest.fixture
def commander(node_with: Any) -> Any:
    """Return commander(*params): the node with `amplitudes_deg` [20, 21] unless given."""
    from sbj_planner.commander_node import CommanderNode

    def make(*params: str) -> Any:
        if not any(p.startswith('amplitudes_deg:=') for p in params):
            params = ('amplitudes_deg:=[20.0, 21.0]', *params)
        return node_with(CommanderNode, *params)

    return make


def set_param(node: Any, name: str, value: Any) -> Any:
    from rclpy.parameter import Parameter

    return node.set_parameters([Parameter(name, value=value)])[0]


def test_dynamic_parameters_take_effect_at_once(commander: Any) -> None:
    with commander() as node:
        supervisor = node.supervisor
        for name, value in (('answer_margin_s', 0.03), ('deviation_wait_s', 0.001)):
            assert set_param(node, name, value).successful
            assert getattr(supervisor, name) == value
        assert set_param(node, 'amplitude_step_interval', 3).successful
        assert supervisor.cycle.step_interval == 3
        assert set_param(node, 'amplitude_step_rungs', 2).successful
        assert supervisor.cycle.step_rungs == 2
        assert set_param(node, 'bias_gain', 0.3).successful
        assert supervisor.cycle.bias_gain == 0.3
        assert set_param(node, 'amplitude_deg', 21.0).successful
        assert supervisor.cycle.target_amplitude == pytest.approx(math.radians(21.0))
        assert set_param(node, 'feedback', 'interpolated').successful
        assert supervisor.feedback.value == 'interpolated'


def test_refused_values_say_why_and_change_nothing(commander: Any) -> None:
    with commander() as node:
        supervisor = node.supervisor
        result = set_param(node, 'amplitude_deg', 20.5)
        assert not result.successful
        assert result.reason == 'no table for 20.5 deg; the tables cover 20, 21 deg'
        assert supervisor.cycle.target_amplitude == pytest.approx(math.radians(20.0))
        result = set_param(node, 'feedback', 'bilinear')
        assert not result.successful and 'nearest, interpolated, online' in result.reason
        result = set_param(node, 'feedback', 'online')
        assert not result.successful and 'restart the commander' in result.reason
        assert supervisor.feedback.value == 'nearest'
        supervisor.set_tables((math.radians(20.0),))
        result = set_param(node, 'amplitude_deg', 21.0)
        assert not result.successful and 'the tables cover 20 deg' in result.reason
        for name in ('online_budget_s', 'state_timeout_s', 'swing_up_below_deg'):
            assert not set_param(node, name, 0.1).successful


@pytest.mark.parametrize(('param', 'message'), [
    ('amplitudes_deg:=[]', 'parameter amplitudes_deg was given no value (an empty list?)'),
    ('feedback:=bilinear', "feedback must be one of nearest, interpolated, online, got "
                           "'bilinear'"),
])
def test_bad_start_parameters_are_refused_with_a_sentence(commander: Any, param: str,
                                                          message: str) -> None:
    from sbj_ros.node_main import StartupError

    with pytest.raises(StartupError) as err, commander(param):
        pass
    assert message in str(err.value)
