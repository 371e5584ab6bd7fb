"""The simulator node in process: bad requests are refused with a reason, the physics lives on."""

from __future__ import annotations

import math
import time
from typing import Any

import pytest

pytestmark = pytest.mark.ros


@pytest.fixture
def sim_node(node_with: Any) -> Any:
    """Return sim_node(): the simulator with a ball from the first impact on."""
    from sbj_sim.sim_node import SimNode

    return lambda: node_with(SimNode, 'ball:=true', 'ball_from_impact:=0')


def test_a_past_or_impossible_impact_schedule_is_refused_and_the_physics_goes_on(
        sim_node: Any) -> None:
    from sbj_interfaces.msg import ImpactSchedule
    from sbj_ros.convert import to_time

    with sim_node() as node:
        now = node.get_clock().now().nanoseconds * 1e-9
        node.on_schedule(ImpactSchedule(impact_time=to_time(now - 5.0), side=1,
                                        amplitude=math.radians(20.0), impact_index=3))
        assert node.drop_in.pending is None
        node.on_schedule(ImpactSchedule(impact_time=to_time(now + 1.0), side=1,
                                        amplitude=0.0, impact_index=4))
        node.on_schedule(ImpactSchedule(impact_time=to_time(now + 1.0), side=7,
                                        amplitude=math.radians(20.0), impact_index=5))
        assert node.drop_in.pending is None
        t0 = node.plant.t
        deadline = time.monotonic() + 5.0
        while node.plant.t < t0 + 0.2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert node.plant.t >= t0 + 0.2 and node.physics_error is None
        assert node.physics.is_alive()


@pytest.mark.parametrize('offset_s', [3600.0, -3600.0, 2.0**31])
def test_a_push_time_far_from_now_is_refused(sim_node: Any, offset_s: float) -> None:
    from sbj_interfaces.srv import ApplyPush
    from sbj_ros.convert import to_time

    with sim_node() as node:
        now = node.get_clock().now().nanoseconds * 1e-9
        at = min(now + offset_s, 2.0**31 - 1)
        response = node.on_push(ApplyPush.Request(delta_phi=0.01, delta_phi_dot=0.0,
                                                  at=to_time(at)), ApplyPush.Response())
        assert not response.success
        assert 'is not within a minute of now' in response.message


def test_pushes_that_would_swing_past_45_deg_are_refused(sim_node: Any) -> None:
    from sbj_interfaces.srv import ApplyPush

    with sim_node() as node:
        answers = []
        for _ in range(3):
            response = node.on_push(ApplyPush.Request(delta_phi=math.radians(14.0),
                                                      delta_phi_dot=0.0), ApplyPush.Response())
            answers.append(response)
        # From 20 deg: the first push may reach 34 deg, the second 48 deg: refused.
        assert answers[0].success
        assert not answers[1].success and 'past 45 deg' in answers[1].message
        assert not answers[2].success
        assert node.stats['pushes'] == 1


def test_the_first_sample_after_a_scheduled_impact_is_published_at_once(sim_node: Any) -> None:
    from sbj_interfaces.msg import ImpactSchedule
    from sbj_ros.convert import to_seconds, to_time

    published: list[float] = []
    with sim_node() as node:
        real_publish = node.states.publish

        def keep(msg: Any) -> None:
            published.append(to_seconds(msg.header.stamp))
            real_publish(msg)

        node.states.publish = keep
        deadline = time.monotonic() + 5.0
        while not published and time.monotonic() < deadline:
            time.sleep(0.01)
        # Between two 200 Hz samples: 2.3 ms after one of them.
        impact = published[-1] + 0.2023
        node.on_schedule(ImpactSchedule(impact_time=to_time(impact), side=1,
                                        amplitude=math.radians(20.0), impact_index=9))
        while (not published or published[-1] < impact + 0.02) \
                and time.monotonic() < deadline:
            time.sleep(0.01)
    after = [t for t in published if t >= impact]
    assert after, published[-10:]
    # One physics step (1 ms) after the impact, not the next 200 Hz sample 2.7 ms later.
    assert after[0] - impact < 0.0021, [round(t - impact, 4) for t in published[-12:]]
