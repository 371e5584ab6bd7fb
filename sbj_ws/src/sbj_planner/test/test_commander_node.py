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


def _flat_answer(t: list[float], z: list[float], v: list[float], a: list[float]) -> Any:
    from sbj_interfaces.srv import GetPaddleTrajectory
    from sbj_ros.convert import to_time

    response = GetPaddleTrajectory.Response(success=True, knot_time_from_start=t,
                                            knot_positions=z, knot_velocities=v,
                                            knot_accelerations=a)
    response.trajectory.header.stamp = to_time(100.0)
    response.trajectory.joint_names = ['paddle_joint']
    return response


def test_a_flat_answer_becomes_the_plan_its_knots_say() -> None:
    from sbj_planner.commander_node import answer_plan

    plan = answer_plan(_flat_answer([0.0, 0.1, 0.2], [0.1, 0.11, 0.12], [0.1, 0.1, 0.1],
                                    [0.0, 0.0, 0.0]))
    assert not isinstance(plan, str)
    assert plan.t.tolist() == [100.0, 100.1, 100.2]
    assert plan.z.tolist() == [0.1, 0.11, 0.12]


@pytest.mark.parametrize(('knots', 'why'), [
    (([0.0, 0.1], [0.1], [0.0, 0.0], [0.0, 0.0]), 'the knot arrays differ in length'),
    (([0.0, 0.1], [0.1, math.nan], [0.0, 0.0], [0.0, 0.0]), 'finite position'),
    (([0.0, 0.1], [0.1, 0.1], [0.0, 0.0], [0.0, math.inf]), 'finite position'),
])
def test_a_flat_answer_that_cannot_be_a_plan_says_why(knots: Any, why: str) -> None:
    from sbj_planner.commander_node import answer_plan

    plan = answer_plan(_flat_answer(*knots))
    assert isinstance(plan, str) and why in plan


def test_a_flat_answer_for_another_joint_is_refused() -> None:
    from sbj_planner.commander_node import answer_plan

    response = _flat_answer([0.0, 0.1], [0.1, 0.1], [0.0, 0.0], [0.0, 0.0])
    response.trajectory.joint_names = ['elbow']
    plan = answer_plan(response)
    assert isinstance(plan, str) and "joint_names must be ['paddle_joint']" in plan
