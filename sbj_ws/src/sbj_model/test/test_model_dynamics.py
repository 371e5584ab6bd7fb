"""The dynamics: Lagrange derivation against independent derivations, energy, symmetry, RK4."""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
from numpy.testing import assert_allclose
import pytest
import sbj_model as sm
from scipy.integrate import solve_ivp

NOMINAL = sm.load_params()
# Uneven changes (scaling all masses, inertias and c_d together leaves phi'' unchanged).
OTHER = sm.scaled(NOMINAL, m1=1.3, lc1=0.8, I2=2.0, m3=0.7, d2=1.5, z0=1.4, c_d=3.0, c=0.8)


def closed_form_phi_ddot(p: sm.ModelParams, phi: np.ndarray, phi_dot: np.ndarray,
                         z_p: np.ndarray, z_p_dot: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Hand-derived f_phi: M phi'' + M_phi phi'^2 / 2 + M_z z' phi' + B u + V_phi = -c_d phi'.

    With alpha = (1 - c) phi and r = z0 + z_p, from |e_r| = |n| = 1, e_t . m = cos alpha,
    e_t . n = sin alpha, n . m = 0 (e_t = de_r/dphi, m = -dn/dtheta):
      M = m1 lc1^2 + I1 + m2 (l1^2 + c^2 d2^2 - 2 c l1 d2 cos alpha) + I2 c^2
          + m3 (l1^2 + c^2 r^2 - 2 c l1 r cos alpha) + I3 c^2
      B = m3 l1 sin alpha (the phi'-z' coupling), independent of z_p
      V = -g ((m1 lc1 + m2 l1 + m3 l1) cos phi - (m2 d2 + m3 r) cos(c phi))
    """
    c, l1 = p.c, p.l1
    alpha = (1.0 - c) * phi
    r = p.z0 + z_p
    w = p.m2 * p.d2 + p.m3 * r
    inertia = (p.m1 * p.lc1**2 + p.I1 + p.m2 * (l1**2 + c**2 * p.d2**2) + p.I2 * c**2
               + p.m3 * (l1**2 + c**2 * r**2) + p.I3 * c**2 - 2.0 * c * l1 * w * np.cos(alpha))
    d_inertia_d_phi = 2.0 * c * l1 * (1.0 - c) * w * np.sin(alpha)
    d_inertia_d_z = 2.0 * p.m3 * c**2 * r - 2.0 * c * l1 * p.m3 * np.cos(alpha)
    coupling = p.m3 * l1 * np.sin(alpha)
    d_potential = p.g * ((p.m1 * p.lc1 + (p.m2 + p.m3) * l1) * np.sin(phi)
                         - w * c * np.sin(c * phi))
    rest = (0.5 * d_inertia_d_phi * phi_dot**2 + d_inertia_d_z * z_p_dot * phi_dot
            + coupling * u + d_potential + p.c_d * phi_dot)
    return -rest / inertia


def cartesian_lagrange(p: sm.ModelParams) -> ca.Function:
    """Derive f_phi again, literally from the geometry's Cartesian vectors (slow but plain)."""
    s = ca.SX.sym('s', 4)
    u = ca.SX.sym('u')
    phi_ddot = ca.SX.sym('phi_ddot')
    phi, phi_dot, z_p, z_p_dot = s[0], s[1], s[2], s[3]
    theta = p.c * phi
    e_r = ca.vertcat(ca.sin(phi), -ca.cos(phi))
    n = ca.vertcat(-ca.sin(theta), ca.cos(theta))
    coms = (p.lc1 * e_r, p.l1 * e_r + p.d2 * n, p.l1 * e_r + (p.z0 + z_p) * n)
    q, q_dot = ca.vertcat(phi, z_p), ca.vertcat(phi_dot, z_p_dot)
    kinetic = 0.5 * (p.I1 + (p.I2 + p.I3) * p.c**2) * phi_dot**2
    potential = 0.0
    for mass, com in zip((p.m1, p.m2, p.m3), coms, strict=True):
        v = ca.jacobian(com, q) @ q_dot
        kinetic += 0.5 * mass * ca.dot(v, v)
        potential += p.g * mass * com[1]
    momentum = ca.gradient(kinetic, phi_dot)
    rate = ca.jacobian(momentum, s) @ ca.vertcat(phi_dot, phi_ddot, z_p_dot, u)
    residual = rate - ca.gradient(kinetic, phi) + ca.gradient(potential, phi) + p.c_d * phi_dot
    solution = -ca.substitute(residual, phi_ddot, 0.0) / ca.jacobian(residual, phi_ddot)
    return ca.Function('cartesian', [s, u], [solution])


def random_states(count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    low = np.array([-0.8, -4.0, -0.05, -3.0, -25.0])
    high = np.array([0.8, 4.0, 0.25, 3.0, 25.0])
    return rng.uniform(low, high, size=(count, 5))


@pytest.mark.parametrize('params', [NOMINAL, OTHER], ids=['nominal', 'uneven'])
def test_lagrange_derivation_matches_hand_derived_closed_form(params: sm.ModelParams) -> None:
    samples = random_states(300, seed=1)
    f = sm.dynamics(params).map(samples.shape[0])
    s_dot = np.asarray(f(samples[:, :4].T, samples[:, 4:].T))
    expected = closed_form_phi_ddot(params, *samples.T)
    assert_allclose(s_dot[1], expected, rtol=1e-10, atol=1e-10)
    assert_allclose(s_dot[0], samples[:, 1], rtol=0, atol=0)
    assert_allclose(s_dot[2], samples[:, 3], rtol=0, atol=0)
    assert_allclose(s_dot[3], samples[:, 4], rtol=0, atol=0)


@pytest.mark.parametrize('params', [NOMINAL, OTHER], ids=['nominal', 'uneven'])
def test_lagrange_derivation_matches_cartesian_derivation(params: sm.ModelParams) -> None:
    samples = random_states(200, seed=2)
    ours = sm.dynamics(params).map(samples.shape[0])(samples[:, :4].T, samples[:, 4:].T)
    plain = cartesian_lagrange(params).map(samples.shape[0])(samples[:, :4].T,
                                                             samples[:, 4:].T)
    assert_allclose(np.asarray(ours)[1], np.asarray(plain).ravel(), rtol=1e-10, atol=1e-10)


def test_parametric_dynamics_and_scalar_api_agree() -> None:
    theta = sm.dynamics_vector(OTHER)
    for row in random_states(20, seed=3):
        s, u = row[:4], row[4]
        expected = float(closed_form_phi_ddot(OTHER, *row))
        assert sm.phi_ddot(OTHER, *row) == pytest.approx(expected, rel=1e-10, abs=1e-10)
        value = float(sm.dynamics_parametric()(s, u, theta)[1])
        assert value == pytest.approx(expected, rel=1e-10, abs=1e-10)


def test_uniform_mass_scaling_leaves_phi_ddot_unchanged() -> None:
    factors = dict.fromkeys(('m1', 'm2', 'm3', 'I1', 'I2', 'I3', 'c_d'), 1.37)
    heavy = sm.scaled(NOMINAL, **factors)
    for row in random_states(10, seed=4):
        assert sm.phi_ddot(heavy, *row) == pytest.approx(sm.phi_ddot(NOMINAL, *row), rel=1e-12)


def test_swing_back_is_the_mirror_image() -> None:
    f = sm.dynamics(NOMINAL)
    for row in random_states(20, seed=5):
        s, u = row[:4], row[4]
        forward = np.asarray(f(s, u)).ravel()
        mirrored = np.asarray(f(sm.mirror_state(s), u)).ravel()
        assert_allclose(mirrored, [-forward[0], -forward[1], forward[2], forward[3]],
                        rtol=1e-12, atol=1e-12)


def test_energies_match_the_closed_form() -> None:
    p = NOMINAL
    s = np.array([0.3, -1.1, 0.07, 0.4])
    kinetic, potential = sm.energies(p, s)
    alpha, r = (1 - p.c) * s[0], p.z0 + s[2]
    inertia = (p.m1 * p.lc1**2 + p.I1 + p.m2 * (p.l1**2 + p.c**2 * p.d2**2) + p.I2 * p.c**2
               + p.m3 * (p.l1**2 + p.c**2 * r**2) + p.I3 * p.c**2
               - 2 * p.c * p.l1 * (p.m2 * p.d2 + p.m3 * r) * math.cos(alpha))
    expected_kinetic = (0.5 * inertia * s[1]**2 + p.m3 * p.l1 * math.sin(alpha) * s[1] * s[3]
                        + 0.5 * p.m3 * s[3]**2)
    expected_potential = -p.g * ((p.m1 * p.lc1 + (p.m2 + p.m3) * p.l1) * math.cos(s[0])
                                 - (p.m2 * p.d2 + p.m3 * r) * math.cos(p.c * s[0]))
    assert kinetic == pytest.approx(expected_kinetic, rel=1e-12)
    assert potential == pytest.approx(expected_potential, rel=1e-12)


def total_energy(params: sm.ModelParams, states: np.ndarray) -> np.ndarray:
    kinetic, potential = sm.energy_function(params).map(states.shape[0])(states.T)
    return np.asarray(kinetic).ravel() + np.asarray(potential).ravel()


def locked_swing(params: sm.ModelParams, amplitude_rad: float, duration: float,
                 samples: int) -> np.ndarray:
    f = sm.dynamics(params)
    result = solve_ivp(lambda _t, s: np.asarray(f(s, 0.0)).ravel(), (0.0, duration),
                       [amplitude_rad, 0.0, params.z_p_impact, 0.0], method='DOP853',
                       t_eval=np.linspace(0.0, duration, samples), rtol=1e-13, atol=1e-13)
    assert result.success
    return np.asarray(result.y.T)


def test_energy_is_conserved_without_damping_over_ten_periods() -> None:
    undamped = dataclasses.replace(NOMINAL, c_d=0.0)
    amplitude = math.radians(25.0)
    period = sm.natural_period(undamped, amplitude)
    states = locked_swing(undamped, amplitude, 10.0 * period, 2001)
    energy = total_energy(undamped, states)
    # Relative to the swing energy (above the hanging rest state), the strict reading.
    _, rest = sm.energies(undamped, [0.0, 0.0, undamped.z_p_impact, 0.0])
    swing = energy[0] - rest
    assert np.max(np.abs(energy - energy[0])) / swing < 1e-9
    assert np.min(states[:, 0]) == pytest.approx(-amplitude, abs=1e-9)


def test_energy_decreases_monotonically_with_damping() -> None:
    states = locked_swing(NOMINAL, math.radians(25.0), 10.0, 4001)
    energy = total_energy(NOMINAL, states)
    assert np.all(np.diff(energy) < 1e-12)
    assert energy[-1] < energy[0] - 0.1
    # The rate matches the damping power -c_d phi'^2.
    f = sm.dynamics(NOMINAL)
    s = states[700]
    s_dot = np.asarray(f(s, 0.0)).ravel()
    symbol = ca.SX.sym('s', 4)
    kinetic, potential = sm.energy_function(NOMINAL)(symbol)
    gradient = ca.Function('gradient', [symbol], [ca.gradient(kinetic + potential, symbol)])
    power = float(np.dot(np.asarray(gradient(s)).ravel(), s_dot))
    assert power == pytest.approx(-NOMINAL.c_d * s[1] ** 2, rel=1e-9)


@pytest.mark.parametrize('substeps', [1, 2])
def test_rk4_step_is_fourth_order_accurate(substeps: int) -> None:
    s0 = np.array([0.35, -0.2, 0.13, 0.6])
    u = 7.0
    exact = sm.integrate_constant_control(NOMINAL, s0, u, 0.02).states[-1]
    errors = []
    for dt in (0.02, 0.01):
        step = sm.integrator_step(NOMINAL, dt, substeps)
        s = s0
        for _ in range(round(0.02 / dt)):
            s = np.asarray(step(s, u)).ravel()
        errors.append(np.max(np.abs(s - exact)))
    assert errors[0] < 1e-7
    assert 12.0 < errors[0] / errors[1] < 20.0  # 2^4 = 16
    # The paddle is a double integrator: RK4 is exact for it.
    step = sm.integrator_step(NOMINAL, 0.02, substeps)
    s = np.asarray(step(s0, u)).ravel()
    assert s[2] == pytest.approx(s0[2] + s0[3] * 0.02 + 0.5 * u * 0.02**2, abs=1e-15)


def test_integrator_step_is_cached_per_configuration() -> None:
    assert sm.integrator_step(NOMINAL, 0.001, 1) is sm.integrator_step(NOMINAL, 0.001, 1)
    assert sm.dynamics(NOMINAL) is sm.dynamics(dataclasses.replace(NOMINAL))


def test_paddle_kinematics_follow_the_reference_geometry() -> None:
    p = NOMINAL
    s = np.array([0.3, 0.5, 0.1, 0.2])
    centre, velocity, normal, theta, theta_dot = sm.paddle_kinematics(p)(s)
    th = p.c * s[0]
    e_r = np.array([math.sin(s[0]), -math.cos(s[0])])
    n = np.array([-math.sin(th), math.cos(th)])
    assert_allclose(np.asarray(centre).ravel(), p.l1 * e_r + (p.z0 + s[2]) * n, atol=1e-15)
    assert_allclose(np.asarray(normal).ravel(), n, atol=1e-15)
    assert float(theta) == pytest.approx(th)
    assert float(theta_dot) == pytest.approx(p.c * s[1])
    h = 1e-6
    ahead = np.asarray(sm.paddle_kinematics(p)(s + h * np.array([s[1], 0.0, s[3], 0.0]))[0])
    assert_allclose(np.asarray(velocity).ravel(), (ahead.ravel() - np.asarray(centre).ravel())
                    / h, rtol=1e-5)


def test_piecewise_simulation_matches_the_rk4_step_on_a_fine_grid() -> None:
    grid = np.linspace(0.0, 0.2, 11)
    controls = np.linspace(-15.0, 15.0, 10)
    s0 = np.array([0.3, -0.1, 0.1, 0.5])
    accurate = sm.simulate_piecewise_constant(NOMINAL, s0, grid, controls)
    step = sm.integrator_step(NOMINAL, 0.02, 8)
    s = s0
    for u in controls:
        s = np.asarray(step(s, u)).ravel()
    assert_allclose(accurate[-1], s, atol=1e-10)


def test_pivot_torque_enters_through_the_generalised_inertia() -> None:
    """Check tau / M(phi, z_p) against finite differences of the model's energies."""
    params = NOMINAL
    energy = sm.energy_function(params)
    inertia = sm.pivot_inertia(params)
    f = sm.torque_dynamics(params)
    rng = np.random.default_rng(2)
    for _ in range(10):
        phi, phi_dot = rng.uniform(-0.6, 0.6), rng.uniform(-2.0, 2.0)
        z, z_dot = rng.uniform(0.0, 0.18), rng.uniform(-1.0, 1.0)
        # M is the phi'-phi' entry of the quadratic form E_kin: d2 E_kin / d phi'^2.
        h = 1e-3
        kinetic = [float(energy([phi, phi_dot + k * h, z, z_dot])[0]) for k in (-1, 0, 1)]
        second = (kinetic[0] - 2.0 * kinetic[1] + kinetic[2]) / h**2
        assert float(inertia(phi, z)) == pytest.approx(second, rel=1e-6)
        # The torque's power: with z_p' = 0 the paddle does no work, so along the dynamics
        # dE/dt = (tau - c_d phi') phi' for any u and tau (a directional difference of E).
        u, tau = rng.uniform(-20.0, 20.0), rng.uniform(-5.0, 5.0)
        s = np.array([phi, phi_dot, z, 0.0])
        s_dot = np.asarray(f(s, u, tau)).ravel()
        eps = 1e-6

        def total(x: np.ndarray) -> float:
            kin, pot = energy(x)
            return float(kin) + float(pot)

        power = (total(s + eps * s_dot) - total(s - eps * s_dot)) / (2.0 * eps)
        assert power == pytest.approx((tau - params.c_d * phi_dot) * phi_dot, rel=1e-6,
                                      abs=1e-8)
        # And the identity itself against the model without torque; tau = 0 is the model.
        without = np.asarray(sm.dynamics(params)(s, u)).ravel()
        assert s_dot[1] - without[1] == pytest.approx(tau / float(inertia(phi, z)), rel=1e-12)
        assert np.array_equal(np.asarray(f(s, u, 0.0)).ravel(), without)
