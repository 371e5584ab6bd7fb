"""Stability of the juggled ball: the impact map's facts and the simulated ball against them."""

from __future__ import annotations

import functools
import importlib
import math

import numpy as np
from numpy.testing import assert_allclose
import pytest
from sbj_sim.ball import BallSimulator, ImpactEvent, PaddlePose
from sbj_sim.ball_stability import (
    StrikeSetup,
    analyse,
    ball_after_impact,
    fixed_point,
    impact_map,
    main,
    map_jacobian,
    strike_setup,
    strike_setup_from_model,
)

DT = 1e-3
# The reference figures of the feasibility study (nominal parameters): t_F at 20 and 30 deg.
STUDY_FLIGHT_TIME = {20.0: 0.9375, 30.0: 0.9465}


@functools.cache
def _params():
    sbj_model = pytest.importorskip('sbj_model')
    load = getattr(sbj_model, 'load_params', None) \
        or importlib.import_module('sbj_model.params').load_params
    return load()


@functools.cache
def _result(amplitude_deg: float, kappa: float = 0.09, deceleration_g: float = 0.5,
            radius: float = 0.03):
    params = _params()
    setup = strike_setup_from_model(params, math.radians(amplitude_deg), kappa=kappa,
                                    deceleration=deceleration_g * params.g, radius=radius)
    return analyse(setup)


@pytest.mark.parametrize(('amplitude_deg', 'kappa', 'hold'),
                         [(20.0, 0.0, True), (20.0, 0.09, False), (30.0, 0.09, True),
                          (25.0, 0.2, False), (30.0, 0.5, False)])
def test_determinant_is_e_squared(amplitude_deg: float, kappa: float, hold: bool) -> None:
    params = _params()
    setup = strike_setup_from_model(params, math.radians(amplitude_deg), kappa=kappa,
                                    hold_pendulum=hold)
    result = analyse(setup)
    assert result.determinant == pytest.approx(params.e_z ** 2, abs=2e-6)
    # Hence the bound max |lambda| >= det^(1/4) = sqrt(e_z).
    assert result.max_abs_eigenvalue >= math.sqrt(params.e_z) - 1e-6


def test_fixed_point_is_a_fixed_point_of_the_exact_map() -> None:
    result = _result(25.0)
    point = np.array(result.fixed_point)
    assert_allclose(impact_map(result.setup, point), point, rtol=0.0, atol=1e-11)
    jac = np.array(result.jacobian)
    assert_allclose(map_jacobian(result.setup, point), jac, atol=1e-6)


@pytest.mark.parametrize('amplitude_deg', [20.0, 25.0, 30.0])
def test_flat_paddle_is_unstable(amplitude_deg: float) -> None:
    result = _result(amplitude_deg, kappa=0.0)
    assert 1.2 < result.max_abs_eigenvalue < 1.35  # feasibility study: 1.23 - 1.31
    assert not result.stable


@pytest.mark.parametrize('amplitude_deg', [20.0, 25.0, 30.0])
def test_default_curvature_is_stable(amplitude_deg: float) -> None:
    result = _result(amplitude_deg)
    assert result.stable
    assert result.max_abs_eigenvalue < 0.88  # feasibility study: worst 0.87 over 20 - 30 deg
    assert result.on_paddle and abs(result.impact_point) < 0.03
    assert abs(result.time_offset) < 1e-3


@pytest.mark.parametrize(('amplitude_deg', 'impact_point_mm'), [(20.0, -13.7), (30.0, 17.2)])
def test_point_ball_reproduces_the_study_impact_points(amplitude_deg: float,
                                                       impact_point_mm: float) -> None:
    # Feasibility study: 14 mm inside to 17 mm outside the centre, t_F of its figures.
    setup = strike_setup(_params(), math.radians(amplitude_deg),
                         STUDY_FLIGHT_TIME[amplitude_deg], radius=0.0)
    point = fixed_point(setup)
    assert 1e3 * point[1] == pytest.approx(impact_point_mm, abs=0.15)


def test_strong_curvature_is_violently_unstable() -> None:
    assert _result(25.0, kappa=0.5).max_abs_eigenvalue > 3.0
    # The focal length 1 / (4 kappa) falls below the apex height H ~ 1.09 m at kappa ~ 0.23.
    assert _result(25.0, kappa=0.25).max_abs_eigenvalue > 1.0


def test_half_g_deceleration_is_the_best_of_zero_to_g() -> None:
    amplitudes = (20.0, 30.0)

    def worst(deceleration_g: float) -> float:
        return max(_result(a, deceleration_g=deceleration_g).max_abs_eigenvalue
                   for a in amplitudes)

    best = worst(0.5)
    assert best < 0.88
    for other in (0.0, 0.3, 0.7):
        assert worst(other) > best
    assert worst(1.0) > 1.0


def _strike_schedule(setup: StrikeSetup):
    """Alternate the nominal striking motion: +Phi at even multiples of t_F, -Phi at odd."""
    motions = {}

    def paddle(t: float) -> PaddlePose:
        k = round(t / setup.flight_time)
        if k not in motions:
            motions[k] = setup.paddle(1 if k % 2 == 0 else -1, k * setup.flight_time)
        return motions[k](t)

    return paddle


def _simulate_map_states(setup: StrikeSetup, start: np.ndarray, n: int) -> np.ndarray:
    """Run the ball at 1 kHz from a post-impact map state; return the next n map states."""
    sim = BallSimulator(setup.ball_config(), ball_after_impact(setup, start))
    paddle = _strike_schedule(setup)
    impacts: list[ImpactEvent] = []
    t = sim.t
    while len(impacts) < n:
        events = sim.step(t, t + DT, paddle)
        t += DT
        for event in events:
            assert isinstance(event, ImpactEvent), event
            impacts.append(event)
    states = []
    for j, hit in enumerate(impacts[:n], start=1):
        side = 1 if j % 2 == 0 else -1
        states.append([hit.t - j * setup.flight_time, side * hit.x_paddle,
                       side * hit.velocity_after[0], hit.velocity_after[1]])
    return np.array(states)


@pytest.mark.parametrize('amplitude_deg', [20.0, 30.0])
def test_ball_under_the_nominal_strikes_repeats_with_period_t_f(amplitude_deg: float) -> None:
    result = _result(amplitude_deg)
    star = np.array(result.fixed_point)
    states = _simulate_map_states(result.setup, star, 6)
    assert_allclose(states, np.tile(star, (6, 1)), rtol=0.0, atol=1e-8)


def test_perturbed_ball_decays_at_the_rate_of_the_eigenvalues() -> None:
    result = _result(25.0)
    star = np.array(result.fixed_point)
    jac = np.array(result.jacobian)
    delta = np.array([2e-4, 3e-3, 1e-2, -1e-2])
    n = 12
    states = _simulate_map_states(result.setup, star + delta, n)
    deviations = np.vstack([delta, states - star])
    predicted = np.array([np.linalg.matrix_power(jac, j) @ delta for j in range(n + 1)])
    scale = np.array([1e-3, 1e-2, 1e-1, 1e-1])  # s, m, m/s, m/s: comparable sizes
    error = np.linalg.norm((deviations - predicted) / scale, axis=1)
    size = np.linalg.norm(predicted / scale, axis=1)
    assert np.all(error <= 0.05 * size)
    # The dominant mode shrinks by exactly |lambda_1| per impact (left eigenvector).
    eigenvalues, left = np.linalg.eig(jac.T)
    k = int(np.argmax(np.abs(eigenvalues)))
    modes = deviations @ left[:, k]
    ratio = abs(modes[10]) / abs(modes[0])
    assert ratio == pytest.approx(result.max_abs_eigenvalue ** 10, rel=0.05)
    # The deviation itself, in metres (time x impact speed, velocity x 0.1 s), shrinks by
    # |lambda|^10 over 10 impacts within a factor of 3. The dominant pair turns by about 90 deg
    # per impact and its eigenvectors are far from orthogonal, so compare the envelopes over
    # one turn (4 impacts).
    metres = np.linalg.norm(deviations * np.array([5.5, 1.0, 0.1, 0.1]), axis=1)
    decay = metres[10:14].max() / metres[0:4].max()
    assert result.max_abs_eigenvalue ** 10 / 3.0 < decay < 3.0 * result.max_abs_eigenvalue ** 10


def test_cli_writes_the_figure_and_prints_the_table(tmp_path, capsys) -> None:
    out = tmp_path / 'stability.png'
    rc = main(['-o', str(out), '--amplitudes-deg', '25', '--kappa-max', '0.3',
               '--kappa-step', '0.1', '--deceleration-max-g', '1.0'])
    assert rc == 0
    assert out.stat().st_size > 10_000
    text = capsys.readouterr().out
    assert 'curvature sweep' in text and 'deceleration sweep' in text
    assert '0.4900' in text  # det at the chosen kappa


def test_cli_errors(tmp_path, capsys) -> None:
    assert main(['--kappa-step', '0']) == 1
    assert 'kappa-step' in capsys.readouterr().err
    assert main(['--params', str(tmp_path / 'missing.yaml')]) == 1
    assert 'missing.yaml' in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main(['--amplitudes-deg', 'twenty'])
    assert exit_info.value.code == 2
