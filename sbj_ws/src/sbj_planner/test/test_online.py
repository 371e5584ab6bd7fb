"""Online re-planning of (27): answers, deadline, mirroring, the push of V.C (about 10 s)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from sbj_model import (
    juggling_constants,
    load_params,
    simulate_piecewise_constant,
    state_after_strike,
    transition_problem,
)
from sbj_planner.cycle import ScheduledImpact, TransitionRequest
from sbj_planner.deviation import LEFT, RIGHT
from sbj_planner.errors import SelectionError
from sbj_planner.online import (
    DEFAULT_BUDGET_S,
    MIN_ITERATIONS,
    OnlinePlanner,
    OnlineSource,
    Outcome,
    TimingSummary,
)

PARAMS = load_params()
AMPLITUDE = math.radians(20.0)
TYPICAL = (math.radians(0.3), math.radians(-2.0))
PUSH_VC = (math.radians(3.9), math.radians(-53.5))


@pytest.fixture(scope='module')
def planner() -> OnlinePlanner:
    planner = OnlinePlanner(PARAMS, [AMPLITUDE])
    warm = planner.prewarm()
    assert all(s.outcome in (Outcome.SOLVED, Outcome.DEADLINE_MISSED) for s in warm)
    return planner


def request(side: int, delta_phi: float, delta_phi_dot: float) -> TransitionRequest:
    impact = ScheduledImpact(index=3, time=10.0, side=side, amplitude=AMPLITUDE)
    return TransitionRequest(impact=impact, amplitude=AMPLITUDE, side=side,
                             delta_phi=delta_phi, delta_phi_dot=delta_phi_dot)


def test_typical_deviation_is_answered_within_the_budget(planner: OnlinePlanner) -> None:
    # The machine is shared: one of three answers must come in time (each takes about 10 ms).
    results = [planner.plan(AMPLITUDE, LEFT, *TYPICAL) for _ in range(3)]
    in_time = [r for r in results if r.entry is not None]
    assert in_time, [r.stats for r in results]
    best = min(in_time, key=lambda r: r.stats.elapsed_s)
    assert best.stats.elapsed_s <= DEFAULT_BUDGET_S
    assert best.stats.outcome is Outcome.SOLVED and best.stats.iterations <= 30
    entry = best.entry
    assert entry is not None and entry.relaxed and entry.indices == (-1, -1)
    n = planner.n_intervals
    assert entry.t.shape == (n + 1,) and entry.states.shape == (n + 1, 4)
    assert entry.controls.shape == (n,)
    # It starts at s_i,l^+ of the perturbed impact state (25), and ends at the nominal paddle
    # state of s_i,r^-.
    constants = juggling_constants(PARAMS, AMPLITUDE)
    impact = constants.impact_state_left + np.array([*TYPICAL, 0.0, 0.0])
    np.testing.assert_allclose(entry.states[0], state_after_strike(PARAMS, impact), atol=1e-9)
    np.testing.assert_allclose(entry.states[-1, 2:], constants.state_before_right_strike[2:],
                               atol=1e-7)
    assert np.max(np.abs(entry.controls)) <= PARAMS.u_max
    # Replayed with an accurate integrator, the controls reach the recorded end.
    replay = simulate_piecewise_constant(PARAMS, entry.states[0], entry.t, entry.controls)
    np.testing.assert_allclose(np.degrees(replay[-1, :2]), np.degrees(entry.states[-1, :2]),
                               atol=1e-4)


def test_a_deadline_miss_returns_none_and_is_counted(planner: OnlinePlanner) -> None:
    hurried = OnlinePlanner(PARAMS, [AMPLITUDE], budget_s=1e-6)
    source = OnlineSource(hurried)
    assert source.select(request(LEFT, *TYPICAL)) is None
    assert source.fallbacks == 1 and source.answers == 0
    assert source.last is not None and source.last.stats.deadline_missed
    summary = hurried.summary()
    assert summary.count == 1 and summary.deadline_missed == 1 and summary.solved == 0


def test_right_side_is_the_mirror_image(planner: OnlinePlanner) -> None:
    slow = OnlinePlanner(PARAMS, [AMPLITUDE], budget_s=1.0)
    left = slow.plan(AMPLITUDE, LEFT, *TYPICAL).entry
    # A fresh planner, so that both solves start from the same default guess.
    right = OnlinePlanner(PARAMS, [AMPLITUDE], budget_s=1.0).plan(AMPLITUDE, RIGHT,
                                                                    *TYPICAL).entry
    assert left is not None and right is not None
    np.testing.assert_array_equal(right.controls, left.controls)
    np.testing.assert_array_equal(right.states[:, 2:], left.states[:, 2:])
    np.testing.assert_array_equal(right.states[:, :2], -left.states[:, :2])
    assert right.final_error == left.final_error
    # A swing from the RIGHT starts at the mirror image of s_i,l^+: phi near -Phi.
    np.testing.assert_array_equal(right.states[0, :2], -slow.start_state(AMPLITUDE, *TYPICAL)[:2])
    assert right.states[0, 0] < -0.9 * AMPLITUDE


def test_push_of_section_vc_solves_and_reduces_the_deviation() -> None:
    slow = OnlinePlanner(PARAMS, [AMPLITUDE], budget_s=1.0)
    result = slow.plan(AMPLITUDE, LEFT, *PUSH_VC)
    assert result.stats.outcome is Outcome.SOLVED, result.stats
    assert result.stats.iterations <= 30
    entry = result.entry
    assert entry is not None
    # No paddle motion cancels the push in one half-swing: the relaxed answer leaves a large,
    # Q_f-weighted error, but a smaller one than the push made.
    error_deg = np.degrees(entry.final_error)
    assert 1.0 < abs(error_deg[1]) < abs(math.degrees(PUSH_VC[1]))
    assert np.max(np.abs(entry.controls)) <= PARAMS.u_max
    assert PARAMS.z_p_min <= entry.states[:, 2].min() <= entry.states[:, 2].max() <= \
        PARAMS.z_p_max


def test_online_source_answers_a_cycle_request(planner: OnlinePlanner) -> None:
    slow = OnlinePlanner(PARAMS, [AMPLITUDE], budget_s=1.0)
    source = OnlineSource(slow)
    entry = source.select(request(RIGHT, *TYPICAL))
    assert entry is not None and source.answers == 1 and source.fallbacks == 0
    assert entry.states[0, 0] < 0.0


def test_a_table_entry_starts_the_solve_unless_clamped(planner: OnlinePlanner) -> None:
    slow = OnlinePlanner(PARAMS, [AMPLITUDE], budget_s=1.0)
    plain = slow.plan(AMPLITUDE, RIGHT, *TYPICAL)
    assert plain.entry is not None and plain.stats.guess == 'default'
    guided = slow.plan(AMPLITUDE, RIGHT, *TYPICAL, guess_entry=plain.entry)
    assert guided.entry is not None and guided.stats.guess == 'entry'
    np.testing.assert_allclose(guided.entry.states, plain.entry.states, atol=1e-6)
    clamped = dataclasses.replace(plain.entry, clamped=True)
    # Instead of a clamped entry: the previous answer, close to this deviation.
    assert slow.plan(AMPLITUDE, RIGHT, *TYPICAL, guess_entry=clamped).stats.guess == 'last'
    # Not the previous answer for a deviation far from it: the default guess.
    far = slow.plan(AMPLITUDE, LEFT, *PUSH_VC, guess_entry=clamped)
    assert far.stats.guess == 'default' and far.entry is not None
    near_far = slow.plan(AMPLITUDE, LEFT, PUSH_VC[0] - 0.005, PUSH_VC[1] + 0.08)
    assert near_far.stats.guess == 'last' and near_far.entry is not None


def test_an_entry_of_another_grid_is_resampled_as_the_starting_point(
        planner: OnlinePlanner) -> None:
    entry = OnlinePlanner(PARAMS, [AMPLITUDE], budget_s=1.0).plan(AMPLITUDE, RIGHT,
                                                                    *TYPICAL).entry
    assert entry is not None
    coarse = transition_problem(PARAMS, AMPLITUDE, relaxed=True, n_intervals=30)
    w = OnlinePlanner._primal_of(coarse, entry, RIGHT)
    states = w[:-4].reshape(30, 5)
    # Every other node of the 60-interval answer, in the LEFT frame; u held on each interval.
    np.testing.assert_allclose(states[:, :4], -entry.states[:-1:2] * [1, 1, -1, -1],
                               atol=1e-12)
    # u at the middle of each coarse interval: one of its two fine intervals.
    pairs = entry.controls.reshape(30, 2)
    assert np.all((states[:, 4] == pairs[:, 0]) | (states[:, 4] == pairs[:, 1]))


def test_the_iteration_cap_follows_the_time_per_iteration(planner: OnlinePlanner) -> None:
    assert planner.iteration_s is not None and planner.iteration_s > 0.0
    capped = OnlinePlanner(PARAMS, [AMPLITUDE], budget_s=1.0)
    assert capped.iteration_cap() == capped.max_iter
    capped.iteration_s = 1.0
    assert capped.iteration_cap() == MIN_ITERATIONS
    # The V.C push needs about 23 iterations: cut at 10 it fails, and the caller is told.
    result = capped.plan(AMPLITUDE, LEFT, *PUSH_VC)
    assert result.entry is None
    assert result.stats.outcome is Outcome.FAILED and result.stats.iteration_cap == 10
    assert capped.summary().failed == 1
    capped.iteration_s = 1e-4
    assert capped.iteration_cap() == capped.max_iter


def test_jit_build_is_the_same_nlp_as_the_sx_build() -> None:
    start = state_after_strike(PARAMS, juggling_constants(PARAMS, AMPLITUDE).impact_state_left
                               + np.array([*TYPICAL, 0.0, 0.0]))
    sx = transition_problem(PARAMS, AMPLITUDE, relaxed=True).solve(start)
    jit = transition_problem(PARAMS, AMPLITUDE, relaxed=True, jit=True).solve(start)
    assert sx.success and jit.success
    np.testing.assert_allclose(jit.states, sx.states, atol=1e-9)
    np.testing.assert_allclose(jit.controls, sx.controls, atol=1e-7)


def test_primal_guess_round_trips_and_is_checked() -> None:
    problem = transition_problem(PARAMS, AMPLITUDE, relaxed=True, jit=True)
    nominal = problem.solve(problem.constants.state_after_left_strike)
    w = problem.primal_vector(nominal.states, nominal.controls)
    np.testing.assert_array_equal(w, nominal.warm_start.x)
    again = problem.solve(problem.constants.state_after_left_strike, primal_guess=w,
                          plugin_options={'mu_init': 10.0})
    assert again.success
    with pytest.raises(ValueError, match='not both'):
        problem.solve(nominal.states[0], nominal.warm_start, primal_guess=w)
    with pytest.raises(ValueError, match='primal_guess has'):
        problem.solve(nominal.states[0], primal_guess=w[:-1])
    with pytest.raises(ValueError, match='need states'):
        problem.primal_vector(nominal.states[1:], nominal.controls)


@pytest.mark.parametrize(('args', 'message'), [
    ((math.radians(23.7), LEFT, 0.0, 0.0), 'no online problem for 23.7 deg'),
    ((AMPLITUDE, 0, 0.0, 0.0), 'side must be'),
    ((AMPLITUDE, LEFT, math.nan, 0.0), 'must be finite'),
])
def test_bad_requests_are_refused(planner: OnlinePlanner, args: tuple, message: str) -> None:
    with pytest.raises(SelectionError, match=message):
        planner.plan(*args)


@pytest.mark.parametrize(('kwargs', 'message'), [
    ({'amplitudes_rad': []}, 'at least one'),
    ({'budget_s': -0.001}, 'budget_s'),
    ({'solver': 'snopt'}, 'unknown solver'),
    ({'max_iter': 5}, 'max_iter'),
])
def test_bad_settings_are_refused(kwargs: dict, message: str) -> None:
    settings = {'amplitudes_rad': [AMPLITUDE], **kwargs}
    with pytest.raises(ValueError, match=message):
        OnlinePlanner(PARAMS, **settings)


def test_timing_summary_needs_solves() -> None:
    with pytest.raises(ValueError, match='no solves'):
        TimingSummary.of([])
