import math

import numpy as np
import pytest
from sbj_model import juggling_constants, load_params, striking_acceleration
from sbj_planner.cycle import JugglingCycle, PaddlePlan, strike_plan, transition_plan
from sbj_planner.deviation import LEFT, RIGHT, Deviation
from sbj_planner.ladder import PAPER_AMPLITUDES_DEG, AmplitudeLadder
from sbj_planner.table_store import TableEntry

PARAMS = load_params()


def fake_nominal(amplitude: float) -> TableEntry:
    """A transition with the right duration and paddle boundary states (a straight cubic)."""
    c = juggling_constants(PARAMS, amplitude)
    t = np.linspace(0.0, c.transition_duration, 5)
    start, end = c.state_after_left_strike, c.state_before_right_strike
    states = np.zeros((5, 4))
    states[:, 2] = np.linspace(start[2], end[2], 5)
    states[:, 3] = np.linspace(start[3], end[3], 5)
    return TableEntry(t=t, states=states, controls=np.zeros(4), indices=(3, 3),
                      relaxed=False, final_error=(0.0, 0.0))


def make_cycle(target_deg: float = 20.0) -> JugglingCycle:
    return JugglingCycle(params=PARAMS, ladder=AmplitudeLadder.from_deg(PAPER_AMPLITUDES_DEG),
                         constants_of=lambda a: juggling_constants(PARAMS, a),
                         nominal_of=fake_nominal, target_amplitude=math.radians(target_deg))


def test_strike_plan_is_the_nominal_striking_motion():
    c = juggling_constants(PARAMS, math.radians(20))
    plan = strike_plan(PARAMS, c, 10.0 - PARAMS.tau, 10.0 + PARAMS.tau, 10.0)
    assert plan.t.tolist() == pytest.approx([9.95, 10.0, 10.05])
    assert plan.z[1] == pytest.approx(PARAMS.z_p_impact)
    assert plan.z_dot[1] == pytest.approx(c.paddle_velocity_at_impact)
    assert plan.z_ddot == pytest.approx(np.full(3, striking_acceleration(PARAMS)))
    # The strike's end is the table's start: s_i,l^+ (paddle part).
    assert plan.z[-1] == pytest.approx(c.state_after_left_strike[2], abs=1e-12)
    assert plan.z_dot[-1] == pytest.approx(c.state_after_left_strike[3], abs=1e-12)


def test_plan_covers_transition_strike_and_a_fallback_half_swing():
    cycle = make_cycle()
    first = cycle.first_impact(5.0, LEFT)
    request = cycle.request_for(first, Deviation(5.0, LEFT, first.amplitude, 0.0, 0.0, 0.001))
    plan = cycle.plan(request, None)
    t_f = juggling_constants(PARAMS, first.amplitude).flight_time
    assert plan.used_fallback and cycle.fallbacks == 1
    assert plan.paddle.start == pytest.approx(5.0 + PARAMS.tau)
    assert plan.paddle.end == pytest.approx(5.0 + 2 * t_f + PARAMS.tau)
    assert plan.next_impact.time == pytest.approx(5.0 + t_f)
    assert plan.next_impact.side == RIGHT and plan.next_impact.index == 1
    # Over every strike interval the knots obey the constant deceleration exactly.
    p = plan.paddle
    dt = np.diff(p.t)
    z_end = p.z[:-1] + p.z_dot[:-1] * dt + 0.5 * p.z_ddot[:-1] * dt**2
    strike = p.z_ddot[:-1] == striking_acceleration(PARAMS)
    assert np.count_nonzero(strike) == 4
    np.testing.assert_allclose(z_end[strike], p.z[1:][strike], atol=1e-12)


def test_transition_from_a_table_is_used_as_given():
    cycle = make_cycle()
    first = cycle.first_impact(0.0, RIGHT)
    request = cycle.request_for(first, Deviation(0.0, RIGHT, first.amplitude, 1e-3, 0.0, 0.001))
    transition = transition_plan(fake_nominal(first.amplitude), PARAMS.tau,
                                 striking_acceleration(PARAMS))
    plan = cycle.plan(request, transition)
    assert not plan.used_fallback
    np.testing.assert_array_equal(plan.paddle.t[:5], transition.t)


def test_amplitude_steps_every_tenth_impact_and_rebases_the_deviation():
    cycle = make_cycle()
    assert cycle.set_target(math.radians(22.0)) is None
    impact = cycle.first_impact(0.0, LEFT)
    seen = []
    for _ in range(30):
        request = cycle.request_for(impact, Deviation(impact.time, impact.side,
                                                      impact.amplitude, 0.0, 0.0, 0.001))
        seen.append((round(math.degrees(request.amplitude), 6),
                     round(math.degrees(request.delta_phi), 6)))
        impact = cycle.plan(request, None).next_impact
    assert seen[8] == (20.0, 0.0)
    assert seen[9] == (21.0, -1.0)  # the 10th impact activates the next table
    assert seen[10] == (21.0, 0.0)
    assert seen[19] == (22.0, -1.0)
    assert seen[29] == (22.0, 0.0)


@pytest.mark.parametrize('bad', [23.7, 45.0, math.nan])
def test_uncovered_target_is_refused_and_nothing_changes(bad):
    cycle = make_cycle()
    reason = cycle.set_target(math.radians(bad))
    assert reason is not None and 'tables cover 20, 21' in reason
    assert cycle.target_amplitude == pytest.approx(math.radians(20.0))


def test_plans_that_do_not_join_are_refused():
    a = PaddlePlan(np.array([0.0, 1.0]), np.zeros(2), np.zeros(2), np.zeros(2))
    b = PaddlePlan(np.array([1.5, 2.0]), np.zeros(2), np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match='do not join'):
        a.then(b)
