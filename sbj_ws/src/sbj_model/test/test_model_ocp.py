"""The transition problems (22) and (27): boundary states, limits, replay, solver agreement."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.testing import assert_allclose
import pytest
import sbj_model as sm

NOMINAL = sm.load_params()
AMPLITUDES_DEG = [20.0, 25.0, 30.0]


def perturbed_start(amplitude_deg: float, delta_phi_deg: float,
                    delta_phi_dot_deg: float) -> np.ndarray:
    """Return s~_i,l^+ of the paper's (25): strike from a perturbed impact state."""
    c = sm.juggling_constants(NOMINAL, math.radians(amplitude_deg))
    delta = np.radians([delta_phi_deg, delta_phi_dot_deg, 0.0, 0.0])
    return sm.state_after_strike(NOMINAL, c.impact_state_left + delta)


@pytest.mark.parametrize('amplitude_deg', AMPLITUDES_DEG)
def test_nominal_trajectory_meets_boundary_states_and_limits(amplitude_deg: float) -> None:
    nominal = sm.nominal_trajectory(NOMINAL, math.radians(amplitude_deg))
    c = nominal.constants
    assert nominal.success and nominal.status is sm.SolveStatus.SOLVED
    assert_allclose(nominal.states[0], c.state_after_left_strike, rtol=0, atol=1e-8)
    assert_allclose(nominal.states[-1], c.state_before_right_strike, rtol=0, atol=1e-8)
    assert np.max(np.abs(nominal.controls)) <= NOMINAL.u_max
    assert np.all(nominal.states[:, 2] >= NOMINAL.z_p_min)
    assert np.all(nominal.states[:, 2] <= NOMINAL.z_p_max)
    assert nominal.t[0] == pytest.approx(NOMINAL.tau)
    assert nominal.t[-1] == pytest.approx(c.flight_time - NOMINAL.tau)
    # The paddle speed over the whole swing, strikes included, stays well below v_max.
    _, speed, _ = nominal.paddle_reference(np.linspace(-NOMINAL.tau,
                                                       c.flight_time + NOMINAL.tau, 4001))
    assert np.max(np.abs(speed)) < 0.5 * NOMINAL.v_max


@pytest.mark.parametrize('amplitude_deg', AMPLITUDES_DEG)
def test_replayed_controls_reach_the_right_boundary_state(amplitude_deg: float) -> None:
    nominal = sm.nominal_trajectory(NOMINAL, math.radians(amplitude_deg))
    c = nominal.constants
    replay = sm.simulate_piecewise_constant(NOMINAL, c.state_after_left_strike,
                                            nominal.transition.t, nominal.controls,
                                            rtol=1e-10, atol=1e-12)
    error_deg = np.degrees(replay[-1, :2] - c.state_before_right_strike[:2])
    assert np.all(np.abs(error_deg) < 1e-4), error_deg
    assert_allclose(replay[-1, 2:], c.state_before_right_strike[2:], atol=1e-10)


@pytest.mark.parametrize('amplitude_deg', AMPLITUDES_DEG)
def test_ipopt_and_fatrop_agree_on_the_nominal_cost(amplitude_deg: float) -> None:
    costs = {solver: sm.nominal_trajectory(NOMINAL, math.radians(amplitude_deg),
                                           solver=solver).cost
             for solver in ('ipopt', 'fatrop')}
    assert costs['ipopt'] == pytest.approx(costs['fatrop'], rel=1e-6)


def test_nominal_at_20_deg_matches_the_feasibility_study() -> None:
    # The feasibility study's figures are for the paper's bounds exactly: no planning reserve.
    nominal = sm.nominal_trajectory(NOMINAL, math.radians(20.0), acceleration_reserve=0.0,
                                    stroke_reserve=0.0)
    assert nominal.cost == pytest.approx(63.7, abs=0.1)
    assert np.max(np.abs(nominal.controls)) == pytest.approx(NOMINAL.u_max, abs=1e-6)
    assert 0.015 < np.min(nominal.states[:, 2]) < 0.03
    assert 0.14 < np.max(nominal.states[:, 2]) < 0.155
    assert nominal.cost == pytest.approx(nominal.transition.control_effort)
    reserved = sm.nominal_trajectory(NOMINAL, math.radians(20.0))
    assert np.max(np.abs(reserved.controls)) == pytest.approx(
        sm.planning_acceleration_limit(NOMINAL), abs=1e-6)
    assert nominal.cost < reserved.cost < nominal.cost + 0.5
    assert nominal.cost == pytest.approx(
        np.sum(nominal.controls**2) * nominal.constants.transition_duration / 60, rel=1e-12)


def test_compiled_problem_is_shared_across_amplitudes_and_calls() -> None:
    first = sm.transition_problem(NOMINAL, math.radians(20.0))
    second = sm.transition_problem(NOMINAL, math.radians(30.0))
    assert first._nlp is second._nlp
    assert first.duration != second.duration
    other = sm.transition_problem(sm.scaled(NOMINAL, m1=1.05), math.radians(20.0))
    assert other._nlp is not first._nlp


def test_warm_start_reuses_the_solution() -> None:
    problem = sm.transition_problem(NOMINAL, math.radians(20.0), solver='ipopt')
    start = problem.constants.state_after_left_strike
    cold = problem.solve(start)
    warm = problem.solve(start, warm_start=cold.warm_start)
    assert warm.success
    assert warm.iterations < cold.iterations
    assert warm.cost == pytest.approx(cold.cost, rel=1e-9)
    neighbour = problem.solve(perturbed_start(20.0, 1 / 6, 1.0), warm_start=cold.warm_start)
    assert neighbour.success


@pytest.mark.parametrize('solver', ['fatrop', 'ipopt'])
def test_relaxed_problem_from_the_nominal_start_is_the_nominal(solver: sm.ocp.SolverName
                                                               ) -> None:
    nominal = sm.transition_problem(NOMINAL, math.radians(20.0), solver=solver)
    relaxed = sm.transition_problem(NOMINAL, math.radians(20.0), solver=solver, relaxed=True)
    start = nominal.constants.state_after_left_strike
    exact = nominal.solve(start)
    soft = relaxed.solve(start)
    assert soft.success
    # The soft final constraint trades a few thousandths of a degree for less effort.
    assert soft.cost <= exact.cost + 1e-6
    assert np.max(np.abs(np.degrees(soft.final_error))) < 0.01


def test_relaxed_problem_when_the_exact_one_is_infeasible() -> None:
    # Losing 0.5 deg and 3 deg/s at the impact cannot be recovered in one swing.
    start = perturbed_start(20.0, -0.5, -3.0)
    exact = sm.transition_problem(NOMINAL, math.radians(20.0), solver='fatrop').solve(start)
    assert not exact.success
    assert exact.status is not sm.SolveStatus.SOLVED
    costs = {}
    for solver in ('fatrop', 'ipopt'):
        problem = sm.transition_problem(NOMINAL, math.radians(20.0), solver=solver,
                                        relaxed=True)
        soft = problem.solve(start)
        assert soft.success
        assert_allclose(soft.states[0], start, atol=1e-8)
        assert_allclose(soft.states[-1, 2:], problem.target_state[2:], atol=1e-8)
        assert np.max(np.abs(soft.controls)) <= NOMINAL.u_max
        # Q_f = diag(1e4, 1e4) on the final error in degrees and degrees per second.
        error_deg = np.degrees(soft.final_error)
        assert soft.cost == pytest.approx(
            soft.control_effort + 1e4 * float(np.sum(error_deg**2)), rel=1e-9)
        assert 0.1 < np.max(np.abs(error_deg)) < 2.0
        costs[solver] = soft.cost
    assert costs['ipopt'] == pytest.approx(costs['fatrop'], rel=1e-6)


@pytest.mark.parametrize(('amplitude_deg', 'changes', 'constraint'), [
    (40.0, {}, 'tilt'),
    (20.0, {'e_z': 0.60}, 'paddle_reach_before_strike'),
    (20.0, {'z_p_max': 0.13}, 'stroke'),
    (20.0, {'z_p_max': 0.14}, 'paddle_reach_after_strike'),
])
def test_nominal_trajectory_refuses_what_cannot_be_juggled(amplitude_deg: float,
                                                          changes: dict[str, float],
                                                          constraint: str) -> None:
    params = dataclasses.replace(NOMINAL, **changes)
    with pytest.raises(sm.InfeasibleAmplitudeError) as info:
        sm.nominal_trajectory(params, math.radians(amplitude_deg))
    assert info.value.constraint == constraint


def test_infeasible_transition_raises_a_named_error() -> None:
    # Damping the paddle cannot make up for: the kinematic checks pass, (22) has no solution.
    params = dataclasses.replace(NOMINAL, c_d=0.5)
    with pytest.raises(sm.InfeasibleAmplitudeError) as info:
        sm.nominal_trajectory(params, math.radians(20.0))
    assert info.value.constraint == 'transition'
    assert 'found no paddle motion' in str(info.value)


def test_paddle_reference_is_exact_and_continuous() -> None:
    nominal = sm.nominal_trajectory(NOMINAL, math.radians(25.0))
    z, v, u = nominal.paddle_reference(nominal.t)
    assert_allclose(z, nominal.states[:, 2], atol=1e-9)
    assert_allclose(v, nominal.states[:, 3], atol=1e-9)
    assert_allclose(u[:-1], nominal.controls)
    for strike in (nominal.strike_left, nominal.strike_right):
        z, v, u = nominal.paddle_reference(strike.t)
        assert_allclose(z, strike.states[:, 2], atol=1e-9)
        assert_allclose(v, strike.states[:, 3], atol=1e-9)
        # At a joint u is the next piece's (right-continuous); inside a strike it is -g/2.
        assert_allclose(u[1:-1], -NOMINAL.g / 2)
    with pytest.raises(ValueError, match='covers'):
        nominal.paddle_reference([nominal.constants.flight_time + 1.0])


def test_interval_count_is_configurable() -> None:
    coarse = sm.nominal_trajectory(NOMINAL, math.radians(20.0), n_intervals=40)
    fine = sm.nominal_trajectory(NOMINAL, math.radians(20.0))
    assert coarse.controls.shape == (40,) and coarse.states.shape == (41, 4)
    assert coarse.cost == pytest.approx(fine.cost, rel=5e-3)


@pytest.mark.parametrize(('kwargs', 'words'), [
    ({'solver': 'snopt'}, 'unknown solver'),
    ({'n_intervals': 1}, 'n_intervals >= 2'),
    ({'substeps': 0}, 'substeps >= 1'),
])
def test_bad_problem_arguments(kwargs: dict[str, object], words: str) -> None:
    with pytest.raises(ValueError, match=words):
        sm.transition_problem(NOMINAL, math.radians(20.0), **kwargs)  # type: ignore[arg-type]
