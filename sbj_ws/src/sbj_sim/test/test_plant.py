"""The simulated plant: integrator, limiter, torque noise, pushes, sensors and the ball."""

from __future__ import annotations

import math
import shutil

import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest
from sbj_model import (
    DYNAMICS_FIELDS,
    dynamics,
    energy_function,
    integrator_step,
    load_params,
    mirror_state,
    natural_period,
    nominal_trajectory,
    paddle_kinematics,
    scaled,
)
from sbj_model.limits import LimitReason
from sbj_model.trajectory import PaddleTrajectory, TrajectoryBuffer
from sbj_sim.ball import ImpactEvent, paddle_pose
from sbj_sim.plant import (
    Plant,
    PlantConfig,
    PlantConfigError,
    PlantInputError,
    PlantTimeError,
    SampleBlock,
    SensorConfig,
    ServoModel,
    nominal_paddle_trajectory,
    parse_scale,
    plant_params,
    reason_counts,
)
from sbj_sim.plant_integrator import pendulum_step

DEG = math.pi / 180.0


@pytest.fixture(scope='module')
def params():
    return load_params()


@pytest.fixture(scope='module')
def nominal(params):
    return nominal_trajectory(params, 20.0 * DEG)


def _juggling_plant(params, nominal, config=None, half_swings=4):
    """Return a plant at tau before the left nominal impact (t = 0), paddle commanded."""
    constants = nominal.constants
    plant = Plant(params, config, initial_state=mirror_state(constants.state_before_right_strike),
                  t0=-params.tau)
    plant.command(nominal_paddle_trajectory(nominal, 0.0, half_swings))
    return plant


def _energies(params, states):
    energy = energy_function(params).map(states.shape[0])
    kinetic, potential = energy(states.T)
    return np.asarray(kinetic).ravel() + np.asarray(potential).ravel()


def _crossings(t, phi):
    """Return the times of the downward zero crossings of phi (linear interpolation)."""
    i = np.flatnonzero((phi[:-1] > 0.0) & (phi[1:] <= 0.0))
    return t[i] + (t[i + 1] - t[i]) * phi[i] / (phi[i] - phi[i + 1])


# ---- the integrator and the model


def test_energy_is_conserved_without_damping_with_the_paddle_held(params):
    undamped = scaled(params, c_d=0.0)
    plant = Plant(undamped, initial_state=[20.0 * DEG, 0.0, undamped.z_p_impact, 0.0])
    block = plant.advance(10.0)
    assert block.n_steps == 10_000
    energy = _energies(undamped, block.states)
    start = plant.energy(np.array([20.0 * DEG, 0.0, undamped.z_p_impact, 0.0]))
    assert np.max(np.abs(energy - start)) / abs(start) < 1e-6
    # Measured: 1.5e-14 relative to E and 2.4e-13 relative to the swing energy E - E(rest).
    rest = plant.energy(np.array([0.0, 0.0, undamped.z_p_impact, 0.0]))
    assert np.max(np.abs(energy - start)) / (start - rest) < 1e-9
    # No trajectory: the limiter holds the paddle, and says so every step.
    assert_array_equal(block.states[:, 2:], [[undamped.z_p_impact, 0.0]] * block.n_steps)
    assert block.clamps['stale'] == 10_000
    assert plant.summary().clamps['stale'] == 10_000


def test_plant_step_without_torque_is_the_model_integrator_step(params):
    dt = 1e-3
    model_step = integrator_step(params, dt)
    plant_step = pendulum_step(params, dt)
    rng = np.random.default_rng(1)
    for _ in range(20):
        s = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-2, 2), rng.uniform(0, 0.18),
                      rng.uniform(-2, 2)])
        u = rng.uniform(-20, 20)
        expected = np.asarray(model_step(s, u)).ravel()[:2]
        got = np.asarray(plant_step(s[:2], [s[2], s[3], u, 0.0])).ravel()
        assert_array_equal(got, expected)


@pytest.mark.skipif(shutil.which('gcc') is None, reason='JIT needs gcc')
def test_jit_gives_the_same_states(params, nominal):
    a = _juggling_plant(params, nominal, PlantConfig(jit=False), 2)
    b = _juggling_plant(params, nominal, PlantConfig(jit=True), 2)
    assert_array_equal(a.advance(1.0).states, b.advance(1.0).states)


# ---- advancing


def test_advance_stops_exactly_at_step_boundaries(params):
    plant = Plant(params)
    assert plant.advance(0.0105).t[-1] == 0.010
    assert plant.t == 0.010 and plant.step_index == 10
    assert plant.advance(0.011).n_steps == 1
    assert plant.advance(0.011).n_steps == 0
    assert plant.advance(0.0119999999999).n_steps == 1  # within 1e-6 of a step: on it
    with pytest.raises(PlantTimeError, match='before now'):
        plant.advance(0.005)


def _run_in_spans(plant, spans):
    blocks = []
    for t_end in spans:
        blocks.append(plant.advance(t_end))
    return SampleBlock.concatenate(blocks)


@pytest.mark.parametrize('scenario', ['juggling', 'held'])
def test_chunking_does_not_change_the_result(params, nominal, scenario):
    sensors = SensorConfig(angle_noise_deg=0.01, paddle_noise_m=1e-6)

    def make(chunk_steps):
        config = PlantConfig(chunk_steps=chunk_steps, torque_noise_std=0.05, seed=7,
                             sensors=sensors)
        if scenario == 'juggling':
            plant = _juggling_plant(params, nominal, config, 3)
            plant.launch_ball(0.0, 1, nominal.constants.amplitude)
        else:  # the paddle held still, the pendulum swung by the torque noise and pushes
            plant = Plant(params, config, initial_state=[1.0 * DEG, 0.0, 0.1, 0.0])
        plant.push(0.5 * DEG, -3.0 * DEG, at=0.4003)
        plant.push(-0.2 * DEG, 1.0 * DEG, at=1.25)
        return plant

    one = make(5000).advance(2.2)
    rng = np.random.default_rng(3)
    spans = sorted([*rng.uniform(0.0, 2.2, size=25).tolist(), 1.25, 1.25, 2.2])
    many = _run_in_spans(make(7), spans)
    assert many.n_steps == one.n_steps
    assert_array_equal(many.states, one.states)
    assert_array_equal(many.setpoints, one.setpoints)
    assert_array_equal(many.torque, one.torque)
    assert_array_equal(many.measurements.phi, one.measurements.phi)
    assert_array_equal(many.measurements.z_p, one.measurements.z_p)
    assert_allclose(many.measurements.phi_dot, one.measurements.phi_dot, rtol=0, atol=1e-12)
    assert_allclose(many.measurements.z_p_dot, one.measurements.z_p_dot, rtol=0, atol=1e-12)
    assert [p.t for p in many.pushes] == [p.t for p in one.pushes] == [0.401, 1.25]
    assert [e.t for e in many.ball_events] == [e.t for e in one.ball_events]
    if scenario == 'juggling':
        assert len(one.impacts) == 3


def test_torque_noise_is_drawn_per_step_and_swings_the_pendulum(params):
    still = Plant(params, initial_state=[0.0, 0.0, params.z_p_impact, 0.0])
    block = still.advance(2.0)
    assert np.all(block.torque == 0.0)
    assert np.all(block.states[:, :2] == 0.0)  # hanging at rest, it stays there exactly
    noisy = Plant(params, PlantConfig(torque_noise_std=0.05, seed=3),
                  initial_state=[0.0, 0.0, params.z_p_impact, 0.0])
    block = noisy.advance(2.0)
    assert block.torque.std() == pytest.approx(0.05, rel=0.1)
    assert abs(block.torque.mean()) < 5.0 * 0.05 / math.sqrt(block.n_steps)
    # Measured: 0.013 deg at most over the 2 s (0.05 N m on 1 ms steps, a random walk).
    assert 0.005 * DEG < np.abs(block.states[:, 0]).max() < 0.05 * DEG
    # The same seed draws the same torques; another seed others.
    again = Plant(params, PlantConfig(torque_noise_std=0.05, seed=3),
                  initial_state=[0.0, 0.0, params.z_p_impact, 0.0]).advance(2.0)
    assert_array_equal(again.torque, block.torque)
    other = Plant(params, PlantConfig(torque_noise_std=0.05, seed=4),
                  initial_state=[0.0, 0.0, params.z_p_impact, 0.0]).advance(2.0)
    assert not np.array_equal(other.torque, block.torque)


def test_push_changes_the_state_by_exactly_the_given_amounts(params):
    plant = Plant(params, initial_state=[10.0 * DEG, 0.0, 0.1, 0.0])
    with pytest.raises(PlantInputError, match='not finite'):
        plant.push(math.nan, 0.0)
    plant.advance(0.3)
    before = plant.state
    plant.push(0.01, -0.2)
    after = plant.state
    assert after[0] == before[0] + 0.01 and after[1] == before[1] - 0.2
    assert_array_equal(after[2:], before[2:])
    block = plant.advance(0.31)
    assert [(p.t, p.delta_phi, p.delta_phi_dot) for p in block.pushes] == [(0.3, 0.01, -0.2)]
    # The steps from the push on are those of a plant started in the pushed state.
    fresh = Plant(params, initial_state=after, t0=0.3)
    assert_array_equal(fresh.advance(0.31).states, block.states)


def test_scheduled_push_acts_after_the_boundary_is_recorded(params):
    scheduled = Plant(params, initial_state=[10.0 * DEG, 0.0, 0.1, 0.0])
    scheduled.push(0.02, 0.1, at=0.2)
    block = scheduled.advance(0.4)
    by_hand = Plant(params, initial_state=[10.0 * DEG, 0.0, 0.1, 0.0])
    until = by_hand.advance(0.2)
    assert_array_equal(block.states[:200], until.states)  # the state at 0.2 before the push
    by_hand.push(0.02, 0.1)
    assert_array_equal(block.states[200:], by_hand.advance(0.4).states)
    assert scheduled.summary().pushes == 1
    with pytest.raises(PlantTimeError, match='before now'):
        scheduled.push(0.0, 0.1, at=0.1)


def test_a_driven_paddle_swings_the_pendulum_as_a_commanded_one(params):
    # Held still, driving and commanding are the same physics (one integrator).
    commanded = Plant(params, initial_state=[10.0 * DEG, 0.0, 0.1, 0.0])
    driven = Plant(params, initial_state=[10.0 * DEG, 0.0, 0.1, 0.0])
    for plant in (commanded, driven):
        plant.push(0.01, 0.0, at=0.15)
    commanded.advance_steps(300)
    driven.advance_driven(0.0, 300)
    assert_array_equal(driven.state, commanded.state)
    assert driven.t == commanded.t and driven.summary().pushes == 1
    # Driven at constant acceleration, the paddle moves exactly so, and the swing responds.
    accelerating = Plant(params, initial_state=[10.0 * DEG, 0.0, 0.1, 0.0])
    accelerating.advance_driven(2.0, 200)
    z, v = accelerating.state[2:]
    assert z == pytest.approx(0.1 + 0.5 * 2.0 * 0.2**2, abs=1e-12)
    assert v == pytest.approx(2.0 * 0.2, abs=1e-12)
    held = Plant(params, initial_state=[10.0 * DEG, 0.0, 0.1, 0.0])
    held.advance_steps(200)
    assert abs(accelerating.state[1] - held.state[1]) > 1e-4  # the paddle's reaction
    with pytest.raises(PlantTimeError, match='cannot advance'):
        accelerating.advance_driven(0.0, -1)
    with pytest.raises(ValueError, match='not finite'):
        accelerating.advance_driven(math.nan)


# ---- the paddle


def _malicious_trajectories(start):
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 0.5, 0.003)
    wild = PaddleTrajectory(start, t, rng.uniform(-0.3, 0.5, t.size),
                            rng.uniform(-30.0, 30.0, t.size), rng.uniform(-500, 500, t.size))
    # Far outside the stroke, moving fast; it ends at 1.0 s and the next begins at 1.2 s.
    away = PaddleTrajectory(start + 0.5, [0.0, 0.5], [0.9, -0.7], [8.0, -8.0])
    late = PaddleTrajectory(start + 1.2, [0.0, 0.3], [0.18, 0.18], [0.0, 0.0])
    return wild, away, late


@pytest.mark.parametrize('servo', [None, ServoModel(), ServoModel(feedforward=False)])
def test_paddle_stays_within_the_limits_and_clamps_are_counted(params, servo):
    plant = Plant(params, PlantConfig(servo=servo, interpolation='as_given'))
    for trajectory in _malicious_trajectories(0.0):
        plant.command(trajectory)
    block = plant.advance(2.0)
    for z_p, z_dot, u in ((block.setpoints[:, 0], block.setpoints[:, 1], block.setpoints[:, 2]),
                          (block.states[:, 2], block.states[:, 3], None)):
        assert z_p.min() >= params.z_p_min and z_p.max() <= params.z_p_max
        assert np.abs(z_dot).max() <= params.v_max
        if u is not None:
            assert np.abs(u).max() <= params.u_max * (1.0 + 1e-12)
    accelerations = np.diff(np.concatenate([[0.0], block.states[:, 3]])) / plant.dt
    assert np.abs(accelerations).max() <= params.u_max * (1.0 + 1e-9)
    clamps = block.clamps
    for reason in ('position', 'velocity', 'acceleration', 'stale'):
        assert clamps[reason] > 0, reason
    assert clamps['stale'] >= 190  # the gap from 1.0 to 1.2 s, and after 1.5 s
    summary = plant.summary().clamps
    assert summary['cycles'] == 2000
    assert all(summary[name] == count for name, count in clamps.items())
    assert summary['clamped'] == np.count_nonzero(block.reasons)
    if servo is not None:
        assert plant.summary().servo_clamps['cycles'] == 2000


def test_servo_with_feedforward_follows_a_feasible_setpoint_exactly(params):
    t = np.linspace(0.0, 2.0, 201)
    omega = 2.0 * math.pi * 1.5
    trajectory = PaddleTrajectory(0.0, t, 0.1 + 0.05 * np.sin(omega * t),
                                  0.05 * omega * np.cos(omega * t))
    exact = Plant(params, PlantConfig(servo=ServoModel()), initial_state=[0, 0, 0.1, 0])
    exact.command(trajectory)
    lagging = Plant(params, PlantConfig(servo=ServoModel(feedforward=False)),
                    initial_state=[0, 0, 0.1, 0])
    lagging.command(trajectory)
    a, b = exact.advance(2.0), lagging.advance(2.0)
    assert_allclose(a.states[:, 2], a.setpoints[:, 0], rtol=0, atol=1e-12)
    error = np.abs(b.states[:, 2] - b.setpoints[:, 0]).max()
    assert 1e-4 < error < 5e-3  # a 30 Hz servo without feedforward lags (measured 2.1 mm)


def test_reference_is_the_trajectory_buffer_sampled(params):
    plant = Plant(params)
    buffer = TrajectoryBuffer()
    rng = np.random.default_rng(5)
    for begin, length in ((0.0, 1.0), (0.5, 0.7), (1.5, 0.4), (1.6, 0.2)):
        t = np.linspace(0.0, length, 9)
        trajectory = PaddleTrajectory(begin, t, rng.uniform(0.05, 0.15, 9),
                                      rng.uniform(-0.5, 0.5, 9))
        plant.command(trajectory)
        buffer.accept(trajectory, 0.0)
    times = np.arange(-0.1, 2.2, 1e-3)
    z, v = plant.reference(times)
    for i, t_abs in enumerate(times.tolist()):
        expected = buffer.sample(t_abs)
        if expected is None:
            assert math.isnan(z[i]) and math.isnan(v[i]), t_abs
        else:
            assert z[i] == pytest.approx(expected.position, abs=1e-15)
            assert v[i] == pytest.approx(expected.velocity, abs=1e-13)


def test_commanded_accelerations_are_interpolated_cubic(params):
    """A piecewise-quadratic motion with knot accelerations is reproduced exactly (cubic)."""
    knots = np.array([0.0, 0.1, 0.25, 0.4])
    u = np.array([5.0, -10.0, 8.0])
    z, v = [0.1], [0.0]
    for k in range(3):
        h = knots[k + 1] - knots[k]
        z.append(z[-1] + v[-1] * h + 0.5 * u[k] * h**2)
        v.append(v[-1] + u[k] * h)
    with_acc = PaddleTrajectory(0.0, knots, np.array(z), np.array(v), np.append(u, u[-1]))
    assert with_acc.quintic  # what trajectory.py does when accelerations are given
    times = np.arange(1, 400) * 1e-3
    k = np.searchsorted(knots, times, side='right') - 1
    h = times - knots[k]
    exact_z = np.array(z)[k] + np.array(v)[k] * h + 0.5 * u[k] * h**2
    cubic = Plant(params, initial_state=[0.0, 0.0, 0.1, 0.0])
    cubic.command(with_acc)
    assert_allclose(cubic.reference(times)[0], exact_z, rtol=0, atol=1e-15)
    block = cubic.advance(0.399)
    assert_allclose(block.setpoints[:, 0], exact_z, rtol=0, atol=1e-14)
    # The step acceleration is that of the interval holding the step (ending at times).
    step_interval = np.searchsorted(knots, times - 0.5e-3, side='right') - 1
    assert_allclose(block.setpoints[:, 2], u[step_interval], rtol=0, atol=1e-7)
    assert block.clamps == dict.fromkeys(block.clamps, 0)
    as_given = Plant(params, PlantConfig(interpolation='as_given'),
                     initial_state=[0.0, 0.0, 0.1, 0.0])
    as_given.command(with_acc)
    assert np.abs(as_given.reference(times)[0] - exact_z).max() > 1e-5


# ---- parameters


@pytest.mark.parametrize(('text', 'expected'), [
    ('', {}),
    ('   ', {}),
    ('m1=1.05', {'m1': 1.05}),
    (' m1 = 1.05 , c_d=0.95 ', {'m1': 1.05, 'c_d': 0.95}),
    ('c_d=0,I3=2e-1', {'c_d': 0.0, 'I3': 0.2}),
])
def test_parse_scale_accepts(text, expected):
    assert parse_scale(text) == expected


@pytest.mark.parametrize(('text', 'message'), [
    ('m1=1.05,,c_d=0.95', r'scale item 2 of 3 .* is empty; remove the extra comma'),
    ('m1=1.05,', r'item 2 of 2 .* is empty'),
    ('m1', r'has no "="; write name=factor'),
    ('mass=1.1', r"unknown parameter 'mass'.*the valid names are g, c, l1, m1,"),
    ('z_pimpact=1.05', r"unknown parameter 'z_pimpact' \(did you mean 'z_p_impact'\?\)"),
    ('m1=abc', r"factor 'abc' of 'm1' is not a number"),
    ('m1=', r"factor '' of 'm1' is not a number"),
    ('m1=-1', r'must be a finite number >= 0'),
    ('m1=inf', r'must be a finite number >= 0'),
    ('m1=1,m1=2', r"'m1' is scaled twice"),
])
def test_parse_scale_rejects_with_a_message(text, message):
    with pytest.raises(PlantConfigError, match=message):
        parse_scale(text)


def test_plant_params_scales_the_nominal_file(params):
    assert plant_params() == params
    assert plant_params(scale='m1=1.05,c_d=0.95') == scaled(params, m1=1.05, c_d=0.95)
    with pytest.raises(PlantConfigError, match=r"'m1'.*must be positive"):
        plant_params(scale='m1=0')


def _free_period(params):
    plant = Plant(params, initial_state=[20.0 * DEG, 0.0, params.z_p_impact, 0.0])
    block = plant.advance(4.0)
    crossings = _crossings(block.t, block.states[:, 0])
    return crossings[1] - crossings[0]


def test_true_robot_with_a_heavier_side_link_changes_the_period(params):
    undamped = scaled(params, c_d=0.0)
    heavier = scaled(undamped, m1=1.05)
    nominal_period, heavier_period = _free_period(undamped), _free_period(heavier)
    # The plant's period is the model's T(Phi) (undamped, paddle locked at z_p_impact).
    assert nominal_period == pytest.approx(natural_period(undamped, 20.0 * DEG), abs=2e-6)
    assert heavier_period == pytest.approx(natural_period(heavier, 20.0 * DEG), abs=2e-6)
    # Measured: 4.7 ms a period shorter (the heavier links raise the gravity torque more than
    # the inertia), 2.3 ms of t_F, about 0.5 deg/s of phi' per swing.
    assert nominal_period - heavier_period > 3e-3


def test_uniform_scale_of_masses_inertias_and_damping_leaves_phi_ddot(params, nominal):
    names = ('m1', 'm2', 'm3', 'I1', 'I2', 'I3', 'c_d')
    assert set(names) <= set(DYNAMICS_FIELDS)
    uniform = scaled(params, **dict.fromkeys(names, 1.3))
    f, g = dynamics(params), dynamics(uniform)
    rng = np.random.default_rng(6)
    for _ in range(50):
        s = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-2, 2), rng.uniform(0, 0.18),
                      rng.uniform(-2, 2)])
        u = rng.uniform(-20, 20)
        a, b = float(f(s, u)[1]), float(g(s, u)[1])
        assert b == pytest.approx(a, rel=1e-12, abs=1e-12)
    first = _juggling_plant(params, nominal).advance(1.8)
    second = _juggling_plant(uniform, nominal).advance(1.8)
    assert_allclose(second.states, first.states, rtol=0, atol=1e-10)
    uneven = _juggling_plant(scaled(params, m1=1.3), nominal).advance(1.8)
    assert np.abs(uneven.states[:, 0] - first.states[:, 0]).max() > 1e-3


# ---- sensors


def test_quantised_samples_are_within_half_a_count(params, nominal):
    plant = _juggling_plant(params, nominal, PlantConfig(sensors=SensorConfig()))
    block = plant.advance(3.0)
    m = block.measurements
    assert len(m) == block.n_steps
    assert_array_equal(m.t, block.t)
    assert_array_equal(m.true_states, block.states)
    resolution = 2.0 * math.pi / 2**16
    assert np.abs(m.phi - m.true_states[:, 0]).max() <= 0.5 * resolution * (1 + 1e-9)
    assert np.abs(m.z_p - m.true_states[:, 2]).max() <= 0.5e-6 * (1 + 1e-9)
    settled = m.t > m.t[0] + 0.1
    phi_dot_error = (m.phi_dot - m.true_states[:, 1])[settled] / DEG
    z_dot_error = (m.z_p_dot - m.true_states[:, 3])[settled]
    # Measured (window 40, quadratic, 2^16 counts/rev): 0.15 deg/s RMS, 0.66 deg/s at most.
    assert np.sqrt(np.mean(phi_dot_error**2)) < 0.25
    assert np.abs(phi_dot_error).max() < 1.0
    # Paddle (window 10, 1 um): 3.2 mm/s RMS, 43 mm/s at most, next to the knots where the
    # acceleration jumps by up to 40 m/s^2.
    assert np.sqrt(np.mean(z_dot_error**2)) < 5e-3
    assert np.abs(z_dot_error).max() < 0.06


def test_exact_velocity_gives_the_vector_estimates(params, nominal):
    """exact_velocity runs the estimators sample by sample: the same fit, to rounding."""
    blocks = []
    for exact in (False, True):
        sensors = SensorConfig(angle_noise_deg=0.01, paddle_noise_m=1e-6, exact_velocity=exact)
        plant = _juggling_plant(params, nominal, PlantConfig(sensors=sensors, seed=5), 2)
        blocks.append(SampleBlock.concatenate([plant.advance(t) for t in (0.013, 0.4, 1.0)]))
    vector, exact = (block.measurements for block in blocks)
    assert_array_equal(vector.phi, exact.phi)
    assert_array_equal(vector.z_p, exact.z_p)
    assert_allclose(vector.phi_dot, exact.phi_dot, rtol=0, atol=1e-9)
    assert_allclose(vector.z_p_dot, exact.z_p_dot, rtol=0, atol=1e-9)


def test_noisy_samples_at_500_hz(params, nominal):
    sensors = SensorConfig(rate_hz=500.0, angle_noise_deg=0.01, paddle_noise_m=1e-6,
                           velocity_window=20)
    plant = _juggling_plant(params, nominal, PlantConfig(sensors=sensors, seed=11))
    block = plant.advance(3.0)
    m = block.measurements
    assert_allclose(np.diff(m.t), 2e-3, rtol=0, atol=1e-12)
    resolution = 2.0 * math.pi / 2**16
    error = m.phi - m.true_states[:, 0]
    sigma = 0.01 * DEG
    assert np.abs(error).max() < 0.5 * resolution + 5.0 * sigma
    assert error.std() == pytest.approx(math.hypot(sigma, resolution / math.sqrt(12)), rel=0.1)
    settled = m.t > m.t[0] + 0.1
    phi_dot_error = (m.phi_dot - m.true_states[:, 1])[settled] / DEG
    # Measured (window 20 at 500 Hz, 0.01 deg of noise): 0.79 deg/s RMS, 2.7 deg/s at most.
    assert np.sqrt(np.mean(phi_dot_error**2)) < 1.2
    assert np.abs(phi_dot_error).max() < 4.0


# ---- the ball


def test_paddle_pose_and_paddle_kinematics_agree(params):
    kinematics = paddle_kinematics(params)
    rng = np.random.default_rng(10)
    for _ in range(50):
        s = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-2, 2), rng.uniform(0, 0.18),
                      rng.uniform(-2, 2)])
        centre, velocity, _normal, theta, theta_dot = kinematics(s)
        pose = paddle_pose(params, *s)
        got = np.concatenate([np.asarray(centre).ravel(), np.asarray(velocity).ravel(),
                              [float(theta), float(theta_dot)]])
        expected = [pose.x, pose.y, pose.vx, pose.vy, pose.theta, pose.theta_dot]
        assert_allclose(got, expected, rtol=0, atol=1e-12)


def test_launched_ball_meets_the_nominal_impacts(params, nominal):
    """The pendulum swings free from s_i,l^- under the kinematic nominal paddle motion."""
    plant = _juggling_plant(params, nominal, half_swings=4)
    constants = nominal.constants
    plant.launch_ball(0.0, 1, constants.amplitude)
    block = plant.advance(3.0 * constants.flight_time + 0.2)
    impacts = [e for e in block.ball_events if isinstance(e, ImpactEvent)]
    assert len(impacts) == len(block.ball_events) == 4
    assert impacts[0].t == pytest.approx(0.0, abs=1e-4)  # measured: 0 to 1e-10 s
    nominal_times = np.arange(4) * constants.flight_time
    # Measured: 0, +0.85, +0.36, -1.04 ms (the 60 mm ball settles onto its own orbit).
    assert_allclose([e.t for e in impacts], nominal_times, rtol=0, atol=3e-3)
    assert plant.summary().ball_impacts == 4 and plant.summary().ball_drops == 0
    with pytest.raises(PlantTimeError, match='before now'):
        plant.launch_ball(0.0, 1, constants.amplitude)


def test_config_errors_say_what_to_do(params):
    with pytest.raises(PlantConfigError, match='at least 1000 Hz'):
        PlantConfig(physics_rate_hz=500)
    with pytest.raises(PlantConfigError, match='does not divide the physics rate'):
        PlantConfig(sensors=SensorConfig(rate_hz=300.0))
    with pytest.raises(PlantConfigError, match='cannot stop inside the stroke'):
        Plant(params, initial_state=[0.0, 0.0, 0.17, 2.0])
    with pytest.raises(PlantConfigError, match='bandwidth'):
        PlantConfig(servo=ServoModel(bandwidth_hz=200.0))


def test_reasons_are_flag_values():
    # SampleBlock.reasons stores LimitReason values; the counts split combined flags.
    both = (LimitReason.POSITION | LimitReason.ACCELERATION).value
    counts = reason_counts([0, both, LimitReason.STALE.value])
    assert counts == {'position': 1, 'velocity': 0, 'acceleration': 1, 'non_finite': 0,
                      'stale': 1}
