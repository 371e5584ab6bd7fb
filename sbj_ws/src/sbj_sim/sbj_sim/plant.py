"""The simulated SBJ plant: the "true" robot that the controller is judged on.

Pure (numpy, casadi, sbj_model, sbj_sim.ball): no rclpy. SI units inside; degrees only where a
name says `_deg`. The state is s = [phi, phi', z_p, z_p'] as in sbj_model.

`Plant` keeps the clock, the pushes and the chunks of steps, and hands each chunk to its parts,
one module each:

1. the actuator (`plant_actuator`): the paddle reference at every step end goes through the
   driver's limiter (and the servo, if any); the paddle's acceleration over a step is constant;
2. the integrator (`plant_integrator`): RK4 of the pendulum with that acceleration and the
   torque noise, from the paddle state at the start of the step, a whole chunk in one CasADi
   `mapaccum` call;
3. the ball coupling (`plant_ball`): the ball, if launched, stepped with the paddle poses at
   both ends of every step;
4. the sensors (`plant_sensors`): at every sensor sample the encoders quantise the true angle
   and paddle position and the velocity estimators run, as the driver's do.

What it is set up with is in `plant_config`, what it reports in `plant_results`, the true
robot's parameters in `true_robot`; this module re-exports their names, so `sbj_sim.plant`
stays the one import for users of the plant (the drive emulator among them). A push ends a
chunk; so does `PlantConfig.chunk_steps`.
"""

from __future__ import annotations

from collections.abc import Iterator
import math
import time

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sbj_model import ModelParams, NominalTrajectory, energy_function
from sbj_model.limits import LimiterState, LimiterStats, PaddleLimits, is_recoverable
from sbj_model.model import STATE_SIZE
from sbj_model.trajectory import PaddleTrajectory

from sbj_sim.ball import BallEvent, BallSimulator, BallState
from sbj_sim.plant_actuator import PaddleActuator
from sbj_sim.plant_ball import BallCoupling
from sbj_sim.plant_config import (
    PlantConfig,
    PlantConfigError,
    PlantError,
    PlantInputError,
    PlantTimeError,
    SensorConfig,
    ServoModel,
)
from sbj_sim.plant_integrator import PendulumIntegrator
from sbj_sim.plant_results import (
    LIMIT_REASONS,
    AppliedPush,
    Measurement,
    Measurements,
    PlantSummary,
    SampleBlock,
    reason_counts,
)
from sbj_sim.plant_sensors import PlantSensors
from sbj_sim.true_robot import parse_scale, plant_params

__all__ = [
    'LIMIT_REASONS',
    'AppliedPush',
    'Measurement',
    'Measurements',
    'Plant',
    'PlantConfig',
    'PlantConfigError',
    'PlantError',
    'PlantInputError',
    'PlantSummary',
    'PlantTimeError',
    'SampleBlock',
    'SensorConfig',
    'ServoModel',
    'nominal_paddle_trajectory',
    'parse_scale',
    'plant_params',
    'reason_counts',
]

FloatArray = NDArray[np.float64]

_TIME_TOL_STEPS = 1e-6  # a time within a millionth of a step of a boundary is on it


def nominal_paddle_trajectory(nominal: NominalTrajectory, first_impact_time: float,
                              half_swings: int) -> PaddleTrajectory:
    """Return the nominal paddle motion from tau before the first impact over half_swings.

    Every half-swing repeats the nominal one (the swing back has the same z_p(t)): strike
    around the impact, then the optimised transition to tau before the next impact. The knots
    are those of the piecewise-quadratic motion, without accelerations (cubic Hermite, exact).
    For benchmarks and kinematic tests.
    """
    if half_swings < 1:
        raise PlantConfigError(f'half_swings = {half_swings} must be at least 1')
    tau = float(nominal.strike_left.t[-1])
    t_flight = nominal.constants.flight_time
    base = np.concatenate([[-tau, 0.0], nominal.t])  # -tau .. t_F - tau
    z, v, _ = nominal.paddle_reference(base)
    times = [base[:-1] + j * t_flight for j in range(half_swings)]
    times.append(np.array([base[-1] + (half_swings - 1) * t_flight, t_flight + tau
                           + (half_swings - 1) * t_flight]))
    z_end, v_end, _ = nominal.paddle_reference(np.array([t_flight + tau]))
    t_all = np.concatenate(times)
    z_all = np.concatenate([np.tile(z[:-1], half_swings), [z[-1], z_end[0]]])
    v_all = np.concatenate([np.tile(v[:-1], half_swings), [v[-1], v_end[0]]])
    start = first_impact_time + t_all[0]
    return PaddleTrajectory(start, t_all - t_all[0], z_all, v_all)


def _initial_state(params: ModelParams, limits: PaddleLimits,
                   initial_state: ArrayLike | None) -> FloatArray:
    """Return the checked start state (default: at rest, the paddle at z_p_impact)."""
    if initial_state is None:
        return np.array([0.0, 0.0, params.z_p_impact, 0.0])
    state = np.array(initial_state, dtype=float).reshape(-1)
    if state.shape != (STATE_SIZE,) or not np.all(np.isfinite(state)):
        raise PlantConfigError(f'initial_state must be 4 finite numbers [phi, phi\', '
                               f'z_p, z_p\'], got {initial_state!r}')
    if not is_recoverable(limits, LimiterState(float(state[2]), float(state[3]))):
        raise PlantConfigError(f'the initial paddle state z_p = {state[2]} m, z_p\' = '
                               f'{state[3]} m/s cannot stop inside the stroke '
                               f'[{params.z_p_min}, {params.z_p_max}] m within |u| <= '
                               f'{params.u_max} m/s^2; start it inside, slower')
    return state


class Plant:
    """The simulated robot: pendulum, paddle, torque noise, pushes, ball and sensors.

    Advance it with `advance(t_end)`; between calls command paddle trajectories, push or
    launch the ball. Time is t0 + k / physics_rate_hz after k steps.
    """

    def __init__(self, params: ModelParams, config: PlantConfig | None = None, *,
                 initial_state: ArrayLike | None = None, t0: float = 0.0) -> None:
        self.params = params
        self.config = config = PlantConfig() if config is None else config
        self.limits = PaddleLimits(params.z_p_min, params.z_p_max, params.v_max, params.u_max)
        state = _initial_state(params, self.limits, initial_state)
        if not math.isfinite(t0):
            raise PlantConfigError(f't0 = {t0} must be finite')
        self._t0 = float(t0)
        self._rate = config.physics_rate_hz
        self._dt = config.dt
        self._k = 0
        self._x = state[:2].copy()  # pendulum [phi, phi']
        self._paddle = (float(state[2]), float(state[3]))
        self._actuator = PaddleActuator(self.limits, LimiterState(*self._paddle), config)
        # Independent streams, so that the draws of one do not depend on how many the others
        # made (or on how the steps are chunked).
        torque_seed, angle_seed, paddle_seed = np.random.SeedSequence(config.seed).spawn(3)
        self._integrator = PendulumIntegrator(params, config,
                                              np.random.default_rng(torque_seed))
        self._sensors = PlantSensors(config, self._t0, np.random.default_rng(angle_seed),
                                     np.random.default_rng(paddle_seed))
        self._ball = BallCoupling(params, config.ball)
        self._energy = energy_function(params)
        self._pushes_due: list[tuple[int, float, float]] = []  # (step index, dphi, dphi')
        self._pushes_applied: list[AppliedPush] = []  # since the last block
        self._push_count = 0
        self._timings = dict.fromkeys(('setpoints', 'integrator', 'ball', 'sensors'), 0.0)

    # ---- clock and state

    @property
    def t(self) -> float:
        """Return the plant time [s] (always a step boundary)."""
        return self._t0 + self._k / self._rate

    @property
    def step_index(self) -> int:
        """Return the number of physics steps taken."""
        return self._k

    @property
    def dt(self) -> float:
        """Return the physics step [s]."""
        return self._dt

    @property
    def state(self) -> FloatArray:
        """Return the true state [phi, phi', z_p, z_p'] now (a copy)."""
        return np.array([self._x[0], self._x[1], self._paddle[0], self._paddle[1]])

    @property
    def limiter_stats(self) -> LimiterStats:
        """Return the command limiter's running statistics."""
        return self._actuator.limiter_stats

    @property
    def ball(self) -> BallSimulator | None:
        """Return the ball simulator, or None before launch_ball."""
        return self._ball.ball

    def _steps_until(self, t: float) -> int:
        """Return the number of steps from now to the last boundary at or before t."""
        steps = (t - self._t0) * self._rate - self._k
        return math.floor(steps + _TIME_TOL_STEPS)

    def energy(self, state: ArrayLike | None = None) -> float:
        """Return E_kin + E_pot [J] of the plant's model in a state (default: now)."""
        s = self.state if state is None else np.asarray(state, dtype=float)
        kinetic, potential = self._energy(s)
        return float(kinetic) + float(potential)

    def timings(self) -> dict[str, float]:
        """Return the wall time spent in each phase of advance() so far [s]."""
        return dict(self._timings)

    def summary(self) -> PlantSummary:
        """Return the running totals."""
        servo = self._actuator.servo_stats
        return PlantSummary(self.t, self._k, self._actuator.limiter_stats.as_dict(),
                            {} if servo is None else servo.as_dict(), self._push_count,
                            self._ball.impacts, self._ball.drops)

    # ---- inputs

    def command(self, trajectory: PaddleTrajectory) -> None:
        """Queue a paddle trajectory beginning at or after now (see TrajectoryBuffer.accept).

        With interpolation 'cubic' a trajectory with accelerations is rebuilt without them:
        PaddleTrajectory interpolates quintic when accelerations are given, which does not
        reproduce a piecewise-quadratic motion whose acceleration jumps at the knots.

        Raises:
            sbj_model.trajectory.TrajectoryRejectedError: it begins before now.

        """
        self._actuator.command(trajectory, self.t)

    def clear_trajectories(self) -> None:
        """Drop every queued trajectory: the limiter brakes the paddle to a hold."""
        self._actuator.clear()

    def reference(self, times: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Return the commanded z_p [m], z_p' [m/s] at times [s]; NaN where none covers them.

        The vector form of TrajectoryBuffer.sample on the plant's buffer (equal to rounding).
        """
        return self._actuator.reference(times)

    def push(self, delta_phi: float, delta_phi_dot: float, *, at: float | None = None) -> None:
        """Add (delta_phi [rad], delta_phi_dot [rad/s]) to the pendulum at a step boundary.

        Without `at` the push acts now (the plant is at a step boundary): the next step starts
        from the pushed state. With `at` [s] it acts at the first boundary at or after that
        time, after the state there has been recorded and sampled.

        Raises:
            PlantInputError: the push is not finite.
            PlantTimeError: `at` is before now.

        """
        if not (math.isfinite(delta_phi) and math.isfinite(delta_phi_dot)):
            raise PlantInputError(f'push ({delta_phi}, {delta_phi_dot}) is not finite')
        if at is None:
            self._apply_push(float(delta_phi), float(delta_phi_dot))
            return
        k = self._k + math.ceil((at - self._t0) * self._rate - self._k - _TIME_TOL_STEPS)
        if k < self._k:
            raise PlantTimeError(f'push at {at} s is before now ({self.t} s); give a time '
                                 'from now on, or no time to push now')
        if k == self._k:
            self._apply_push(float(delta_phi), float(delta_phi_dot))
            return
        self._pushes_due.append((k, float(delta_phi), float(delta_phi_dot)))
        self._pushes_due.sort(key=lambda item: item[0])

    def _apply_push(self, delta_phi: float, delta_phi_dot: float) -> None:
        self._x[0] += delta_phi
        self._x[1] += delta_phi_dot
        self._push_count += 1
        self._pushes_applied.append(AppliedPush(self.t, delta_phi, delta_phi_dot))

    def launch_ball(self, first_impact_time: float, side: int, amplitude: float, *,
                    flight_time: float | None = None) -> BallState:
        """Put a ball on its nominal trajectory to meet the nominal impact at first_impact_time.

        side +1 is the impact at phi = +amplitude [rad]; flight_time defaults to t_F of the
        plant's parameters at that amplitude. The ball replaces any earlier one.
        """
        if not first_impact_time >= self.t:
            raise PlantTimeError(f'first impact at {first_impact_time} s is before now '
                                 f'({self.t} s); launch for a later impact')
        return self._ball.launch(self.t, first_impact_time, side, amplitude, flight_time)

    def remove_ball(self) -> None:
        """Take the ball away (a hand catching it); its counts so far stay in the summary."""
        self._ball.remove()

    # ---- advancing

    def advance(self, t_end: float) -> SampleBlock:
        """Advance to the last step boundary at or before t_end [s]; return what happened.

        A t_end within a millionth of a step of a boundary counts as on it.

        Raises:
            PlantTimeError: t_end is before now.

        """
        if not math.isfinite(t_end):
            raise PlantTimeError(f't_end = {t_end} is not finite')
        n = self._steps_until(t_end)
        if n < 0:
            raise PlantTimeError(f't_end = {t_end} s is before now ({self.t} s)')
        return self.advance_steps(n)

    def advance_steps(self, n: int) -> SampleBlock:
        """Advance by n physics steps; return what happened."""
        if n < 0:
            raise PlantTimeError(f'cannot advance by {n} steps')
        blocks = [self._run_chunk(steps) for steps in self._chunks(self._k + n)]
        if not blocks:
            blocks.append(self._run_chunk(0))
        elif self._pushes_applied:
            # Pushes at the final boundary: report them with this block.
            blocks.append(self._run_chunk(0))
        return blocks[0] if len(blocks) == 1 else SampleBlock.concatenate(blocks)

    def advance_driven(self, acceleration: float, n: int = 1) -> None:
        """Advance n physics steps with the paddle driven from outside at a constant acceleration.

        For a world whose paddle another model moves (the drive emulator's axis): from the
        paddle's state now it moves at `acceleration` [m/s^2] for n steps. The command
        limiter, servo and sensor model are bypassed (nothing is commanded or measured, which
        makes a step several times cheaper than `advance_steps`); pushes, the torque noise and
        the ball act as in `advance_steps`. The motion is not limited here: it must be one
        the robot can make.

        Raises:
            PlantTimeError: n is negative.
            PlantInputError: acceleration is not finite (a ValueError).

        """
        if n < 0:
            raise PlantTimeError(f'cannot advance by {n} steps')
        if not math.isfinite(acceleration):
            raise PlantInputError(f'acceleration={acceleration} is not finite')
        for steps in self._chunks(self._k + n):
            z0, v0 = self._paddle
            k = np.arange(1, steps + 1)
            elapsed = k / self._rate
            times = self._t0 + (self._k + k) / self._rate
            self._integrate(times, z0 + (v0 + 0.5 * acceleration * elapsed) * elapsed,
                            v0 + acceleration * elapsed, np.full(steps, acceleration))
        self._pushes_applied.clear()
        driven = LimiterState(*self._paddle)
        if is_recoverable(self.limits, driven):
            # A later command starts from where the paddle was driven to (setpoint and motor).
            self._actuator.driven_to(driven)

    def _chunks(self, target: int) -> Iterator[int]:
        """Yield the steps of the chunks up to step `target`, pushes applied between.

        A chunk ends at the next push or after `chunk_steps`; the caller advances the plant
        by its steps before taking the next.
        """
        while True:
            while self._pushes_due and self._pushes_due[0][0] <= self._k:
                _, delta_phi, delta_phi_dot = self._pushes_due.pop(0)
                self._apply_push(delta_phi, delta_phi_dot)
            if self._k >= target:
                return
            steps = min(target - self._k, self.config.chunk_steps)
            if self._pushes_due:
                steps = min(steps, self._pushes_due[0][0] - self._k)
            yield steps

    def _run_chunk(self, n: int) -> SampleBlock:
        clock = time.perf_counter
        started = clock()
        k0 = self._k
        times = self._t0 + np.arange(k0 + 1, k0 + n + 1) / self._rate
        paddle = self._actuator.steps(times, self._paddle)
        self._timings['setpoints'] += clock() - started
        states, tau, events = self._integrate(times, paddle.positions, paddle.velocities,
                                              paddle.accelerations)
        after_ball = clock()
        measurements = self._sensors.measure(k0, states)
        pushes = tuple(self._pushes_applied)
        self._pushes_applied.clear()
        self._timings['sensors'] += clock() - after_ball
        return SampleBlock(times, states, paddle.setpoints, tau, paddle.reasons,
                           paddle.servo_reasons, measurements, tuple(events), pushes)

    def _integrate(self, times: FloatArray, pos: list[float] | FloatArray,
                   vel: list[float] | FloatArray, acc: list[float] | FloatArray
                   ) -> tuple[FloatArray, FloatArray, list[BallEvent]]:
        """Integrate the pendulum (and step the ball) over the steps ending at times."""
        clock = time.perf_counter
        started = clock()
        n = times.size
        states = np.empty((n, STATE_SIZE))
        tau = self._integrator.torques(n)
        if n:
            states[:, :2] = self._integrator.integrate(self._x, self._paddle, pos, vel, acc,
                                                       tau)
            states[:, 2] = pos
            states[:, 3] = vel
        after_integrator = clock()
        events: list[BallEvent] = []
        if n and self._ball.in_play:
            events = self._ball.step(self.t, self.state, times, states)
        if n:
            self._x = states[-1, :2].copy()
            self._paddle = (float(states[-1, 2]), float(states[-1, 3]))
        self._k += n
        timings = self._timings
        timings['integrator'] += after_integrator - started
        timings['ball'] += clock() - after_integrator
        return states, tau, events
