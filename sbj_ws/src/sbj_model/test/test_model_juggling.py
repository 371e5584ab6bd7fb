"""Juggling constants and the striking motion: the feasibility study's figures, errors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.testing import assert_allclose
import pytest
import sbj_model as sm
from scipy.integrate import quad

NOMINAL = sm.load_params()

# The feasibility study's figures (nominal parameters): amplitude, T, H, Delta x, ball
# velocity, paddle velocity, tilt needed.
FIGURES = [
    (20.0, 1.8750, 1.0767, 0.5605, (0.598, -4.594), 0.8175, 7.415),
    (30.0, 1.8929, 1.0973, 0.8176, (0.864, -4.638), 0.8325, 10.551),
]


@pytest.mark.parametrize(('amplitude_deg', 'period', 'apex', 'delta_x', 'ball', 'paddle',
                          'tilt_deg'), FIGURES)
def test_feasibility_study_figures_are_reproduced(amplitude_deg: float, period: float, apex: float,
                                      delta_x: float, ball: tuple[float, float], paddle: float,
                                      tilt_deg: float) -> None:
    c = sm.juggling_constants(NOMINAL, math.radians(amplitude_deg))
    assert c.period == pytest.approx(period, abs=1e-4)
    assert c.flight_time == pytest.approx(period / 2, abs=1e-4)
    assert c.apex_height == pytest.approx(apex, abs=1e-4)
    assert c.delta_x == pytest.approx(delta_x, abs=1e-4)
    assert_allclose(c.ball_velocity, ball, atol=1e-3)
    assert c.ball_velocity_pivot_frame == pytest.approx((-ball[0], ball[1]), abs=1e-3)
    assert c.impact_speed == pytest.approx(math.hypot(*ball), abs=2e-3)
    assert c.paddle_velocity_at_impact == pytest.approx(paddle, abs=1e-4)
    assert math.degrees(c.tilt_needed) == pytest.approx(tilt_deg, abs=1e-3)
    assert math.degrees(c.tilt) == pytest.approx(0.36 * amplitude_deg, abs=1e-12)


def test_half_period_at_20_deg_is_the_tuned_value() -> None:
    # d2 was tuned so that t_F(20 deg) = 0.9375 s (64 impacts in 60 s).
    c = sm.juggling_constants(NOMINAL, math.radians(20.0))
    assert c.flight_time == pytest.approx(0.9375, abs=1e-6)


def quadrature_period(params: sm.ModelParams, amplitude: float) -> float:
    """T = 4 int_0^Phi dphi / phi'(phi), phi = Phi sin(psi): an independent route to T."""
    z = params.z_p_impact

    def potential(phi: float) -> float:
        return sm.energies(params, [phi, 0.0, z, 0.0])[1]

    def inertia(phi: float) -> float:
        return 2.0 * sm.energies(params, [phi, 1.0, z, 0.0])[0]

    top = potential(amplitude)

    def integrand(psi: float) -> float:
        phi = amplitude * math.sin(psi)
        return amplitude * math.cos(psi) / math.sqrt(2 * (top - potential(phi)) / inertia(phi))

    value, *_ = quad(integrand, 0.0, math.pi / 2, epsabs=1e-12, epsrel=1e-12, limit=200,
                     full_output=1)
    return 4.0 * value


@pytest.mark.parametrize('amplitude_deg', [10.0, 20.0, 30.0])
def test_period_agrees_with_energy_quadrature(amplitude_deg: float) -> None:
    amplitude = math.radians(amplitude_deg)
    assert sm.natural_period(NOMINAL, amplitude) == pytest.approx(
        quadrature_period(NOMINAL, amplitude), abs=1e-8)


def test_period_uses_the_impact_paddle_position_and_ignores_damping() -> None:
    amplitude = math.radians(20.0)
    period = sm.natural_period(NOMINAL, amplitude)
    assert period == sm.natural_period(NOMINAL, amplitude, NOMINAL.z_p_impact)
    assert period == pytest.approx(
        sm.natural_period(dataclasses.replace(NOMINAL, c_d=0.5), amplitude), abs=1e-12)
    # The stroke shifts T by about 1.3 % (feasibility study): the definition matters.
    spread = (sm.natural_period(NOMINAL, amplitude, NOMINAL.z_p_min)
              - sm.natural_period(NOMINAL, amplitude, NOMINAL.z_p_max))
    assert 0.01 < abs(spread) / period < 0.016
    assert sm.small_amplitude_period(NOMINAL) == pytest.approx(
        sm.natural_period(NOMINAL, math.radians(0.2)), rel=1e-5)


@pytest.mark.parametrize('amplitude_deg', [20.0, 25.0, 30.0])
def test_boundary_states_come_from_the_striking_motion(amplitude_deg: float) -> None:
    p = NOMINAL
    c = sm.juggling_constants(p, math.radians(amplitude_deg))
    z_dot = c.paddle_velocity_at_impact
    assert_allclose(c.impact_state_left, [c.amplitude, 0.0, p.z_p_impact, z_dot])
    assert_allclose(c.impact_state_right, [-c.amplitude, 0.0, p.z_p_impact, z_dot])
    # The paddle decelerates at g/2 through the strike: exact parabolas.
    tau, a = p.tau, -p.g / 2
    assert c.state_after_left_strike[2] == pytest.approx(
        p.z_p_impact + z_dot * tau + a * tau**2 / 2, abs=1e-12)
    assert c.state_after_left_strike[3] == pytest.approx(z_dot + a * tau, abs=1e-12)
    assert c.state_before_right_strike[2] == pytest.approx(
        p.z_p_impact - z_dot * tau + a * tau**2 / 2, abs=1e-12)
    assert c.state_before_right_strike[3] == pytest.approx(z_dot - a * tau, abs=1e-12)
    # Integrating s_i,r^- forward for tau lands on s_i,r.
    back = sm.state_after_strike(p, c.state_before_right_strike)
    assert_allclose(back, c.impact_state_right, atol=1e-10)
    assert c.transition_duration == pytest.approx(c.flight_time - 2 * tau)
    # The pendulum keeps swinging towards -Phi after the left impact.
    assert c.state_after_left_strike[1] < 0.0 < c.state_after_left_strike[0]


def test_striking_motion_is_mirror_symmetric_and_spans_two_tau() -> None:
    c = sm.juggling_constants(NOMINAL, math.radians(25.0))
    left = sm.striking_motion(NOMINAL, c.impact_state_left, n_samples=41)
    right = sm.striking_motion(NOMINAL, c.impact_state_right, n_samples=41)
    assert left.t[0] == pytest.approx(-NOMINAL.tau)
    assert left.t[-1] == pytest.approx(NOMINAL.tau)
    assert np.all(np.diff(left.t) > 0)
    assert_allclose(right.states, sm.mirror_state(left.states), atol=1e-10)
    assert_allclose(left.controls, -NOMINAL.g / 2)
    assert_allclose(left.states[-1], c.state_after_left_strike, atol=1e-10)
    assert_allclose(right.states[0], c.state_before_right_strike, atol=1e-10)
    zero = int(np.argmin(np.abs(left.t)))
    assert_allclose(left.states[zero], c.impact_state_left, atol=1e-12)


def test_perturbed_impact_state_strike_for_the_table_builder() -> None:
    c = sm.juggling_constants(NOMINAL, math.radians(20.0))
    perturbed = c.impact_state_left + np.radians([0.5, -3.0, 0.0, 0.0])
    after = sm.state_after_strike(NOMINAL, perturbed)
    direct = sm.integrate_constant_control(NOMINAL, perturbed, -NOMINAL.g / 2, NOMINAL.tau)
    assert_allclose(after, direct.states[-1], atol=1e-13)
    assert_allclose(after[2:], c.state_after_left_strike[2:], atol=1e-12)
    assert after[0] > c.state_after_left_strike[0]


@pytest.mark.parametrize(('amplitude_deg', 'changes', 'constraint', 'words'), [
    (0.0, {}, 'amplitude', 'outside (0, 90) deg'),
    (-5.0, {}, 'amplitude', 'outside (0, 90) deg'),
    (95.0, {}, 'amplitude', 'outside (0, 90) deg'),
    (40.0, {}, 'tilt', 'the ball needs'),
    (20.0, {'e_z': 0.60}, 'paddle_reach_before_strike', 'raise e_z or u_max'),
    (20.0, {'e_z': 0.30}, 'stroke', 'outside the stroke'),
    (20.0, {'tau': 0.5}, 'transition_duration', 'shorter than the two striking motions'),
    (20.0, {'v_max': 0.9}, 'speed', 'above v_max'),
])
def test_infeasible_amplitude_names_the_constraint(amplitude_deg: float,
                                                   changes: dict[str, float],
                                                   constraint: str, words: str) -> None:
    params = dataclasses.replace(NOMINAL, **changes)
    with pytest.raises(sm.InfeasibleAmplitudeError) as info:
        sm.check_amplitude(params, math.radians(amplitude_deg))
    assert info.value.constraint == constraint
    assert words in str(info.value)
    assert isinstance(info.value, sm.ModelError)


@pytest.mark.parametrize('amplitude_deg', [5.0, 20.0, 25.0, 30.0, 35.0])
def test_juggleable_amplitudes_pass_the_checks(amplitude_deg: float) -> None:
    constants = sm.check_amplitude(NOMINAL, math.radians(amplitude_deg))
    assert abs(constants.tilt_error) < sm.MAX_TILT_ERROR_RAD


def test_stroke_check_at_load_uses_the_small_amplitude_limit() -> None:
    sm.check_stroke(NOMINAL)
    with pytest.raises(sm.ParameterError, match='small-amplitude limit'):
        sm.check_stroke(dataclasses.replace(NOMINAL, e_z=0.3))
