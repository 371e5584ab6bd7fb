"""Juggling constraints and the striking motion, paper eqs. (10)-(21).

Sign convention used everywhere: the nominal swing runs from the LEFT impact (phi = +Phi,
phi' = 0) to the RIGHT impact (phi = -Phi, phi' = 0), t_F later. Time zero is the left nominal
impact t_i,l. The striking motion lasts from tau before to tau after each impact with the paddle
acceleration u = -g/2; the swing back is the mirror image phi -> -phi with the same z_p(t).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike
from scipy.integrate import solve_ivp

from sbj_model.errors import InfeasibleAmplitudeError, ParameterError, SolverError
from sbj_model.model import (
    FloatArray,
    StateTrajectory,
    dynamics,
    energy_function,
    integrate_constant_control,
    paddle_kinematics,
)
from sbj_model.params import ModelParams

#: Largest |tilt needed - c Phi| accepted; about 2 deg lets the ball miss the paddle (the
#: feasibility study of the nominal parameters).
MAX_TILT_ERROR_RAD = math.radians(1.0)


def striking_acceleration(params: ModelParams) -> float:
    """Return the paddle acceleration during the striking motion, -g/2 [m/s^2]."""
    return -0.5 * params.g


def _energy_profile(params: ModelParams, z_p: float) -> tuple[ca.Function, ca.Function]:
    # Potential V(phi) and the generalised inertia M(phi) = 2 E_kin(phi' = 1) at a locked paddle.
    energy = energy_function(params)
    phi = ca.SX.sym('phi')
    kinetic, _ = energy(ca.vertcat(phi, 1.0, z_p, 0.0))
    _, potential = energy(ca.vertcat(phi, 0.0, z_p, 0.0))
    inertia = ca.Function('inertia', [phi], [2.0 * kinetic])
    return inertia, ca.Function('potential', [phi], [potential, ca.hessian(potential, phi)[0]])


def small_amplitude_period(params: ModelParams, z_p: float | None = None) -> float:
    """Return the linearised period 2 pi sqrt(M(0) / V''(0)) [s] with the paddle locked at z_p."""
    z = params.z_p_impact if z_p is None else float(z_p)
    inertia, potential = _energy_profile(params, z)
    stiffness = float(potential(0.0)[1])
    if stiffness <= 0.0:
        raise ParameterError(f'the hanging position is not stable (d^2 E_pot/d phi^2 = '
                             f'{stiffness:.4g} J/rad^2 at z_p = {z} m): check the masses, d2 '
                             'and z0')
    return 2.0 * math.pi * math.sqrt(float(inertia(0.0)) / stiffness)


@functools.lru_cache(maxsize=512)
def natural_period(params: ModelParams, amplitude_rad: float, z_p: float | None = None) -> float:
    """Return T(Phi) [s]: the undamped period at amplitude Phi, u = 0, paddle locked at z_p.

    z_p defaults to z_p_impact, the definition every juggling constant uses. By symmetry
    T = 4 t_q, where t_q is the time from rest at phi = Phi to phi = 0, found by integrating
    eq. (7) (DOP853, rtol 1e-12) to that event. (An energy quadrature loses the small-amplitude
    swings to cancellation in V(Phi) - V(phi); the test suite uses it as a cross-check.)
    """
    amplitude = float(amplitude_rad)
    if not 0.0 < amplitude < 0.5 * math.pi:
        raise InfeasibleAmplitudeError(
            f'amplitude {math.degrees(amplitude):.4g} deg is outside (0, 90) deg, where the '
            'swing is defined', constraint='amplitude')
    z = params.z_p_impact if z_p is None else float(z_p)
    undamped = dynamics(dataclasses.replace(params, c_d=0.0))

    def rhs(_t: float, s: FloatArray) -> FloatArray:
        return np.asarray(undamped(s, 0.0), dtype=np.float64).ravel()

    def crossing(_t: float, s: FloatArray) -> float:
        return float(s[0])

    crossing.terminal = True  # type: ignore[attr-defined]
    crossing.direction = -1.0  # type: ignore[attr-defined]
    # Generous horizon: four small-amplitude periods; a swing that never returns is an error.
    horizon = 4.0 * small_amplitude_period(params, z)
    result = solve_ivp(rhs, (0.0, horizon), np.array([amplitude, 0.0, z, 0.0]),
                       method='DOP853', events=crossing, rtol=1e-12, atol=1e-14)
    if not result.success:
        raise SolverError(f'the period integration failed: {result.message}')
    if result.t_events[0].size == 0:
        raise InfeasibleAmplitudeError(
            f'the pendulum released at {math.degrees(amplitude):.4g} deg does not swing back '
            'through phi = 0', constraint='amplitude')
    return 4.0 * float(result.t_events[0][0])


def paddle_centre_x(params: ModelParams, phi: float, z_p: float) -> float:
    """Return the horizontal position [m] of the paddle centre P + (z0 + z_p) n at phi."""
    centre = paddle_kinematics(params)(np.array([phi, 0.0, z_p, 0.0]))[0]
    return float(centre[0])


@dataclasses.dataclass(frozen=True, eq=False)
class JugglingConstants:
    """The nominal juggling quantities at one amplitude, SI units; time zero at t_i,l.

    Attributes:
        amplitude: Phi [rad].
        period: T(Phi), undamped, u = 0, paddle locked at z_p_impact [s].
        flight_time: t_F = T / 2, eq. (10) [s].
        apex_height: H = g/2 (t_F/2)^2, eq. (11) [m].
        delta_x: horizontal distance between the paddle centres at +Phi and -Phi [m].
        ball_velocity: (x_b', z_b') before the right impact, eqs. (12)-(13) [m/s]; the
            horizontal component is counted along the direction of travel (paper's sign).
        ball_velocity_pivot_frame: the same velocity in the pivot frame (x right): the swing
            from phi = +Phi (x > 0) to phi = -Phi moves the ball towards -x [m/s].
        impact_speed: |v|, eq. (14) [m/s].
        paddle_velocity_at_impact: z_p,i' of eq. (16) [m/s], upward along n.
        tilt_needed: the paddle tilt reversing the ball's velocity, atan(2 dx / (g t_F^2))
            [rad].
        tilt: the paddle tilt c Phi at the impact [rad].
        transition_duration: t_F - 2 tau, from s_i,l^+ to s_i,r^- [s].
        impact_state_left, impact_state_right: s_i,l and s_i,r of eq. (18).
        state_after_left_strike: s_i,l^+ at t = tau, eq. (21).
        state_before_right_strike: s_i,r^- at t = t_F - tau, eq. (21).

    """

    amplitude: float
    period: float
    flight_time: float
    apex_height: float
    delta_x: float
    ball_velocity: tuple[float, float]
    ball_velocity_pivot_frame: tuple[float, float]
    impact_speed: float
    paddle_velocity_at_impact: float
    tilt_needed: float
    tilt: float
    transition_duration: float
    impact_state_left: FloatArray
    impact_state_right: FloatArray
    state_after_left_strike: FloatArray
    state_before_right_strike: FloatArray

    def __post_init__(self) -> None:
        for array in (self.impact_state_left, self.impact_state_right,
                      self.state_after_left_strike, self.state_before_right_strike):
            array.setflags(write=False)

    @property
    def tilt_error(self) -> float:
        """Return c Phi - tilt needed [rad]."""
        return self.tilt - self.tilt_needed


def paddle_velocity_at_impact(params: ModelParams, impact_speed: float) -> float:
    """Return z_p,i' = |v| (1 - e_z) / (1 + e_z) [m/s], eq. (16)."""
    return impact_speed * (1.0 - params.e_z) / (1.0 + params.e_z)


def state_after_strike(params: ModelParams, impact_state: ArrayLike) -> FloatArray:
    """Integrate eq. (7) for tau after the impact with u = -g/2; return the final state."""
    trajectory = integrate_constant_control(params, impact_state, striking_acceleration(params),
                                            params.tau)
    return np.array(trajectory.states[-1], dtype=np.float64)


def state_before_strike(params: ModelParams, impact_state: ArrayLike) -> FloatArray:
    """Integrate eq. (7) backward for tau before the impact with u = -g/2."""
    trajectory = integrate_constant_control(params, impact_state, striking_acceleration(params),
                                            -params.tau)
    return np.array(trajectory.states[-1], dtype=np.float64)


def striking_motion(params: ModelParams, impact_state: ArrayLike, *, n_samples: int = 51,
                    t_start: float | None = None, t_end: float | None = None
                    ) -> StateTrajectory:
    """Return the striking-motion states around one impact; t is relative to the impact.

    Integrates eq. (7) with u = -g/2 backward to t_start (default -tau) and forward to t_end
    (default +tau) from the impact state, with about n_samples samples in all.
    """
    start = -params.tau if t_start is None else float(t_start)
    end = params.tau if t_end is None else float(t_end)
    if not start <= 0.0 <= end:
        raise ValueError(f'need t_start <= 0 <= t_end, got {start} and {end}')
    u = striking_acceleration(params)
    span = max(end - start, 1e-300)
    n_back = max(2, round(n_samples * (-start) / span) + 1)
    n_forward = max(2, n_samples - n_back + 2)
    back = integrate_constant_control(params, impact_state, u, start, n_samples=n_back)
    forward = integrate_constant_control(params, impact_state, u, end, n_samples=n_forward)
    t = np.concatenate([back.t[::-1], forward.t[1:]])
    states = np.concatenate([back.states[::-1], forward.states[1:]])
    return StateTrajectory(t, states, np.full(t.size, u))


@functools.lru_cache(maxsize=256)
def juggling_constants(params: ModelParams, amplitude_rad: float) -> JugglingConstants:
    """Return the nominal juggling quantities at amplitude Phi [rad], eqs. (10)-(21)."""
    amplitude = float(amplitude_rad)
    period = natural_period(params, amplitude)
    flight_time = 0.5 * period
    apex_height = 0.5 * params.g * (0.5 * flight_time) ** 2
    delta_x = (paddle_centre_x(params, amplitude, params.z_p_impact)
               - paddle_centre_x(params, -amplitude, params.z_p_impact))
    ball_x_dot = delta_x / flight_time
    ball_z_dot = -0.5 * flight_time * params.g
    impact_speed = math.hypot(ball_x_dot, ball_z_dot)
    z_dot_impact = paddle_velocity_at_impact(params, impact_speed)
    left = np.array([amplitude, 0.0, params.z_p_impact, z_dot_impact])
    right = np.array([-amplitude, 0.0, params.z_p_impact, z_dot_impact])
    return JugglingConstants(
        amplitude=amplitude,
        period=period,
        flight_time=flight_time,
        apex_height=apex_height,
        delta_x=delta_x,
        ball_velocity=(ball_x_dot, ball_z_dot),
        ball_velocity_pivot_frame=(-ball_x_dot, ball_z_dot),
        impact_speed=impact_speed,
        paddle_velocity_at_impact=z_dot_impact,
        tilt_needed=math.atan(2.0 * delta_x / (params.g * flight_time**2)),
        tilt=params.c * amplitude,
        transition_duration=flight_time - 2.0 * params.tau,
        impact_state_left=left,
        impact_state_right=right,
        state_after_left_strike=state_after_strike(params, left),
        state_before_right_strike=state_before_strike(params, right),
    )


def _paddle_problems(params: ModelParams, z_dot_impact: float, *, reach: bool
                     ) -> list[tuple[str, str]]:
    """Return (constraint, message) for each paddle limit the striking motion breaks."""
    tau, u = params.tau, striking_acceleration(params)
    z_before = params.z_p_impact - z_dot_impact * tau + 0.5 * u * tau**2
    z_after = params.z_p_impact + z_dot_impact * tau + 0.5 * u * tau**2
    v_before = z_dot_impact - u * tau
    v_after = z_dot_impact + u * tau
    # z(t) is a parabola with its apex at t = z_dot_impact / (g/2), maybe inside the window.
    t_apex = z_dot_impact / -u
    z_top = params.z_p_impact + z_dot_impact**2 / (-2.0 * u) if -tau < t_apex < tau \
        else max(z_before, z_after)
    z_bottom = min(z_before, z_after)
    problems = []
    if z_bottom < params.z_p_min or z_top > params.z_p_max:
        problems.append((
            'stroke',
            f'the striking motion (u = -g/2 for {tau} s on each side of the impact, paddle '
            f'velocity {z_dot_impact:.4f} m/s at z_p_impact = {params.z_p_impact} m) needs '
            f'z_p from {z_bottom:.4f} to {z_top:.4f} m, outside the stroke '
            f'[{params.z_p_min}, {params.z_p_max}] m; raise e_z, shorten tau or move '
            'z_p_impact'))
    speed = max(abs(v_before), abs(v_after))
    if speed > params.v_max:
        problems.append((
            'speed',
            f'the striking motion reaches a paddle speed of {speed:.4f} m/s, above v_max = '
            f'{params.v_max} m/s; raise e_z or v_max'))
    if reach:
        # With |u| <= u_max the paddle overshoots by v^2 / (2 u_max) before it can turn.
        peak = z_after + math.copysign(v_after**2 / (2.0 * params.u_max), v_after)
        if not params.z_p_min <= peak <= params.z_p_max:
            problems.append((
                'paddle_reach_after_strike',
                f'after the left strike the paddle is at {z_after:.4f} m moving at '
                f'{v_after:.4f} m/s; braking at u_max = {params.u_max} m/s^2 it reaches '
                f'{peak:.4f} m, outside the stroke [{params.z_p_min}, {params.z_p_max}] m; '
                'raise e_z or u_max'))
        low = z_before - math.copysign(v_before**2 / (2.0 * params.u_max), v_before)
        if not params.z_p_min <= low <= params.z_p_max:
            problems.append((
                'paddle_reach_before_strike',
                f'the right strike starts at {z_before:.4f} m moving at {v_before:.4f} m/s; '
                f'accelerating at u_max = {params.u_max} m/s^2 the paddle must start that '
                f'run from {low:.4f} m, outside the stroke [{params.z_p_min}, '
                f'{params.z_p_max}] m; raise e_z or u_max'))
    return problems


def check_stroke(params: ModelParams) -> None:
    """Raise ParameterError if the stroke cannot hold the striking motion (small amplitudes).

    Uses the small-amplitude limit (T from the linearised pendulum, Delta x -> 0); the check at
    the actual amplitude is `check_amplitude`.
    """
    impact_speed = 0.25 * params.g * small_amplitude_period(params)
    problems = _paddle_problems(params, paddle_velocity_at_impact(params, impact_speed),
                                reach=False)
    if problems:
        raise ParameterError('; '.join(f'{message} (at the small-amplitude limit)'
                                       for _, message in problems))


def check_amplitude(params: ModelParams, amplitude_rad: float) -> JugglingConstants:
    """Return the juggling constants, or raise InfeasibleAmplitudeError naming the constraint.

    Checks what can be checked before solving (22): the swing exists, t_F > 2 tau, the
    striking motion fits the stroke and v_max, the paddle can reach the boundary states within
    u_max and the stroke, and the four-bar tilt c Phi matches the tilt the ball needs.
    """
    constants = juggling_constants(params, amplitude_rad)
    where = f'at amplitude {math.degrees(constants.amplitude):.4g} deg'
    if constants.transition_duration <= 0.0:
        raise InfeasibleAmplitudeError(
            f'{where} the flight time {constants.flight_time:.4f} s is shorter than the two '
            f'striking motions (2 tau = {2.0 * params.tau} s)', constraint='transition_duration')
    problems = _paddle_problems(params, constants.paddle_velocity_at_impact, reach=True)
    if problems:
        raise InfeasibleAmplitudeError(f'{where} {problems[0][1]}', constraint=problems[0][0])
    if abs(constants.tilt_error) > MAX_TILT_ERROR_RAD:
        raise InfeasibleAmplitudeError(
            f'{where} the paddle tilt c Phi = {math.degrees(constants.tilt):.3f} deg differs '
            f'from the tilt the ball needs, {math.degrees(constants.tilt_needed):.3f} deg, by '
            f'more than {math.degrees(MAX_TILT_ERROR_RAD):.1f} deg: the ball would leave the '
            'paddle', constraint='tilt')
    return constants

