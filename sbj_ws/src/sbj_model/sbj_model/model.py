"""The SBJ dynamics (paper Section II): Lagrange's equation for phi, written once in CasADi.

The state is s = [phi, phi', z_p, z_p'] (rad, rad/s, m, m/s) and the input u = z_p'' (m/s^2),
paper eq. (6). The paddle position is prescribed, so Lagrange's equation (3) in the single
coordinate phi gives phi'' = f_phi(phi, phi', z_p, z_p', u), eq. (5), and s' = f_s(s, u), eq. (7).
Every consumer (OCP, simulator, checks) calls the CasADi Functions built here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import dataclasses
import functools
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from sbj_model.errors import SolverError
from sbj_model.params import ModelParams

FloatArray = NDArray[np.float64]

#: The parameters the dynamics depend on, in the order of `dynamics_parametric`'s vector.
DYNAMICS_FIELDS: tuple[str, ...] = (
    'g', 'c', 'l1', 'm1', 'lc1', 'I1', 'm2', 'd2', 'I2', 'm3', 'z0', 'I3', 'c_d')

STATE_SIZE = 4


# Kinematics. Every position is a sum of arms L * u(beta), u(beta) = [cos beta, sin beta], with
# beta = (phi or theta) + quarter * pi/2: e_r(phi) = u(phi - pi/2), n(theta) = u(theta + pi/2).
# Dot products of arms are then L_i L_j cos(beta_i - beta_j): |u| = 1 and the angle between
# the frames, phi - theta = (1 - c) phi, enter exactly, instead of as sin^2 + cos^2 and
# cos(phi) cos(theta) + sin(phi) sin(theta), which CasADi cannot simplify. The same Lagrange
# derivation on the plain Cartesian vectors gives an f_phi twice as long (227 against 112
# instructions) and a transition solve three times slower; the tests compare the two.
_PHI, _THETA = 'phi', 'theta'
_ARM = tuple[Any, str, int]  # (length, frame, quarter turns)


def _cos_shifted(x: Any, quarter: int) -> Any:
    """Return cos(x + quarter * pi/2) exactly."""
    return (ca.cos(x), -ca.sin(x), -ca.cos(x), ca.sin(x))[quarter % 4]


def _frame_angle(p: Mapping[str, Any], frame: str, phi: Any) -> Any:
    return phi if frame == _PHI else p['c'] * phi


def _frame_rate(p: Mapping[str, Any], frame: str) -> Any:
    return 1.0 if frame == _PHI else p['c']


def _body_arms(p: Mapping[str, Any], z_p: Any) -> tuple[list[_ARM], list[_ARM], list[_ARM]]:
    """Return the COM positions of K1, K2, K3 as arms (K3's COM is the paddle centre)."""
    e_r, n = (_PHI, -1), (_THETA, 1)
    com1 = [(p['lc1'], *e_r)]
    com2 = [(p['l1'], *e_r), (p['d2'], *n)]
    com3 = [(p['l1'], *e_r), (p['z0'] + z_p, *n)]
    return com1, com2, com3


def _arm_cartesian(p: Mapping[str, Any], arms: list[_ARM], phi: Any) -> Any:
    x = sum(length * _cos_shifted(_frame_angle(p, frame, phi), quarter)
            for length, frame, quarter in arms)
    y = sum(length * _cos_shifted(_frame_angle(p, frame, phi), quarter - 1)
            for length, frame, quarter in arms)
    return ca.vertcat(x, y)


def _arm_velocity(p: Mapping[str, Any], arms: list[_ARM], s: ca.SX) -> list[_ARM]:
    """Return a point's velocity as arms: d/dt L u(beta) = L' u(beta) + L beta' u(beta + pi/2)."""
    velocity: list[_ARM] = []
    for length, frame, quarter in arms:
        if isinstance(length, ca.SX) and ca.depends_on(length, s[2]):
            velocity.append((ca.jacobian(length, s[2]) * s[3], frame, quarter))
        velocity.append((length * _frame_rate(p, frame) * s[1], frame, quarter + 1))
    return velocity


def _arm_cosine(p: Mapping[str, Any], a: _ARM, b: _ARM, phi: Any) -> Any:
    """Return cos(beta_a - beta_b); exact constants when both arms turn with the same frame."""
    quarter = a[2] - b[2]
    if a[1] == b[1]:
        return (1.0, 0.0, -1.0, 0.0)[quarter % 4]
    relative = (1.0 - p['c']) * phi  # phi - theta
    # cos(-x + q pi/2) = cos(x - q pi/2)
    return _cos_shifted(relative, quarter if a[1] == _PHI else -quarter)


def _arm_norm_squared(p: Mapping[str, Any], arms: list[_ARM], phi: Any) -> Any:
    total: Any = 0.0
    for i, arm in enumerate(arms):
        total = total + arm[0] ** 2
        for other in arms[i + 1:]:
            cosine = _arm_cosine(p, arm, other, phi)
            if not (isinstance(cosine, float) and cosine == 0.0):
                total = total + 2.0 * arm[0] * other[0] * cosine
    return total


def _body_positions(p: Mapping[str, Any], phi: Any, z_p: Any
                    ) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    """Return the COMs of K1, K2, K3 (K3's is the paddle centre) and the paddle normal n."""
    com1, com2, com3 = _body_arms(p, z_p)
    normal = _arm_cartesian(p, [(1.0, _THETA, 1)], phi)
    return (_arm_cartesian(p, com1, phi), _arm_cartesian(p, com2, phi),
            _arm_cartesian(p, com3, phi), normal)


def _energy_expressions(p: Mapping[str, Any], s: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Return E_kin and E_pot of K1, K2, K3 from their kinematics (values may be symbolic)."""
    phi, phi_dot = s[0], s[1]
    bodies = _body_arms(p, s[2])
    masses = (p['m1'], p['m2'], p['m3'])
    inertias = (p['I1'], p['I2'], p['I3'])
    rates = (phi_dot, p['c'] * phi_dot, p['c'] * phi_dot)  # K1 turns with phi, K2/K3 with theta
    kinetic: Any = 0.0
    potential: Any = 0.0
    for arms, mass, inertia, rate in zip(bodies, masses, inertias, rates, strict=True):
        velocity = _arm_velocity(p, arms, s)
        kinetic = kinetic + 0.5 * mass * _arm_norm_squared(p, velocity, phi) \
            + 0.5 * inertia * rate**2
        potential = potential + p['g'] * mass * _arm_cartesian(p, arms, phi)[1]
    return kinetic, potential


def _phi_ddot_expression(p: Mapping[str, Any], s: ca.SX, u: ca.SX) -> ca.SX:
    """Return f_phi from Lagrange's equation (3) with the damping torque -c_d phi'."""
    phi, phi_dot, z_p_dot = s[0], s[1], s[3]
    phi_ddot = ca.SX.sym('phi_ddot')
    kinetic, potential = _energy_expressions(p, s)
    momentum = ca.gradient(kinetic, phi_dot)
    # d/dt over (phi, phi', z_p, z_p') with z_p'' = u.
    momentum_rate = ca.jacobian(momentum, s) @ ca.vertcat(phi_dot, phi_ddot, z_p_dot, u)
    # The paper's (4) has +c_d phi'; that pumps energy in, so the sign is flipped.
    residual = (momentum_rate - ca.gradient(kinetic, phi) + ca.gradient(potential, phi)
                + p['c_d'] * phi_dot)
    # The residual is affine in phi'': residual = M phi'' + rest.
    inertia = ca.jacobian(residual, phi_ddot)
    rest = ca.substitute(residual, phi_ddot, ca.SX(0))
    # Common subexpressions of the symbolic derivatives are merged: a shorter f_phi is a faster
    # OCP, because every RK4 stage and its Hessian evaluate it.
    return ca.cse(ca.simplify(-rest / inertia))


def _values(params: ModelParams) -> dict[str, float]:
    return {name: float(getattr(params, name)) for name in DYNAMICS_FIELDS}


@functools.lru_cache(maxsize=64)
def dynamics(params: ModelParams) -> ca.Function:
    """Return f_s of eq. (7) as a CasADi Function (s[4], u) -> s'[4], SI units."""
    s = ca.SX.sym('s', STATE_SIZE)
    u = ca.SX.sym('u')
    phi_ddot = _phi_ddot_expression(_values(params), s, u)
    return ca.Function('sbj_dynamics', [s, u], [ca.vertcat(s[1], phi_ddot, s[3], u)],
                       ['s', 'u'], ['s_dot'])


@functools.lru_cache(maxsize=1)
def dynamics_parametric() -> ca.Function:
    """Return f_s as a Function (s[4], u, theta) -> s' with theta ordered as DYNAMICS_FIELDS."""
    s = ca.SX.sym('s', STATE_SIZE)
    u = ca.SX.sym('u')
    theta = ca.SX.sym('theta', len(DYNAMICS_FIELDS))
    symbols = {name: theta[i] for i, name in enumerate(DYNAMICS_FIELDS)}
    phi_ddot = _phi_ddot_expression(symbols, s, u)
    return ca.Function('sbj_dynamics_parametric', [s, u, theta],
                       [ca.vertcat(s[1], phi_ddot, s[3], u)], ['s', 'u', 'theta'], ['s_dot'])


def dynamics_vector(params: ModelParams) -> FloatArray:
    """Return the parameter vector theta of `dynamics_parametric` for these parameters."""
    return np.array([getattr(params, name) for name in DYNAMICS_FIELDS], dtype=float)


@functools.lru_cache(maxsize=64)
def energy_function(params: ModelParams) -> ca.Function:
    """Return a Function s[4] -> (E_kin [J], E_pot [J]); E_pot is zero at the pivot height."""
    s = ca.SX.sym('s', STATE_SIZE)
    kinetic, potential = _energy_expressions(_values(params), s)
    return ca.Function('sbj_energies', [s], [kinetic, potential], ['s'],
                       ['kinetic', 'potential'])


@functools.lru_cache(maxsize=64)
def pivot_inertia(params: ModelParams) -> ca.Function:
    """Return M(phi, z_p) [kg m^2]: the generalised inertia of phi, 2 E_kin at phi' = 1, z_p' = 0.

    The kinetic energy is a quadratic form in (phi', z_p'), so M is its phi'-phi' entry, the
    coefficient of phi'' in Lagrange's equation (3): a torque tau on phi adds tau / M to phi''.
    """
    phi = ca.SX.sym('phi')
    z_p = ca.SX.sym('z_p')
    kinetic, _ = energy_function(params)(ca.vertcat(phi, 1.0, z_p, 0.0))
    return ca.Function('sbj_pivot_inertia', [phi, z_p], [2.0 * kinetic], ['phi', 'z_p'], ['M'])


@functools.lru_cache(maxsize=64)
def torque_dynamics(params: ModelParams) -> ca.Function:
    """Return f_s with a pivot torque: (s[4], u, tau [N m]) -> f_s(s, u) + [0, tau / M, 0, 0].

    The model's input for a disturbance torque (the simulator's torque noise); with tau = 0 it
    is `dynamics` exactly.
    """
    s = ca.SX.sym('s', STATE_SIZE)
    u = ca.SX.sym('u')
    tau = ca.SX.sym('tau')
    inertia = pivot_inertia(params)(s[0], s[2])
    s_dot = dynamics(params)(s, u) + ca.vertcat(0.0, tau / inertia, 0.0, 0.0)
    return ca.Function('sbj_torque_dynamics', [s, u, tau], [s_dot], ['s', 'u', 'tau'],
                       ['s_dot'])


def energies(params: ModelParams, s: ArrayLike) -> tuple[float, float]:
    """Return (kinetic, potential) energy [J] of the three bodies in state s."""
    kinetic, potential = energy_function(params)(np.asarray(s, dtype=float))
    return float(kinetic), float(potential)


@functools.lru_cache(maxsize=64)
def paddle_kinematics(params: ModelParams) -> ca.Function:
    """Return a Function s[4] -> (centre[2] m, velocity[2] m/s, normal[2], theta, theta').

    The paddle centre is P + (z0 + z_p) n in the pivot frame (x right, y up); its velocity
    includes the rotation terms; theta = c phi is the paddle tilt.
    """
    s = ca.SX.sym('s', STATE_SIZE)
    values = _values(params)
    _, _, centre, normal = _body_positions(values, s[0], s[2])
    velocity = ca.jacobian(centre, ca.vertcat(s[0], s[2])) @ ca.vertcat(s[1], s[3])
    return ca.Function('sbj_paddle_kinematics', [s],
                       [centre, velocity, normal, values['c'] * s[0], values['c'] * s[1]],
                       ['s'], ['centre', 'velocity', 'normal', 'theta', 'theta_dot'])


def phi_ddot(params: ModelParams, phi: float, phi_dot: float, z_p: float, z_p_dot: float,
             u: float) -> float:
    """Return the pendulum acceleration f_phi [rad/s^2] of eq. (5)."""
    s_dot = dynamics(params)(np.array([phi, phi_dot, z_p, z_p_dot], dtype=float), float(u))
    return float(s_dot[1])


def rk4_expression(f: ca.Function, s: Any, u: Any, dt: Any, substeps: int) -> Any:
    """Return the RK4 map of f over dt in `substeps` equal steps, u held (symbolic or not)."""
    h = dt / substeps
    for _ in range(substeps):
        k1 = f(s, u)
        k2 = f(s + 0.5 * h * k1, u)
        k3 = f(s + 0.5 * h * k2, u)
        k4 = f(s + h * k3, u)
        s = s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return s


@functools.lru_cache(maxsize=64)
def integrator_step(params: ModelParams, dt: float, substeps: int = 1) -> ca.Function:
    """Return the fixed-step RK4 map (s, u) -> s(t + dt), u constant over the step."""
    if dt <= 0.0 or substeps < 1:
        raise ValueError(f'integrator_step needs dt > 0 and substeps >= 1, got {dt}, {substeps}')
    s = ca.SX.sym('s', STATE_SIZE)
    u = ca.SX.sym('u')
    s_next = rk4_expression(dynamics(params), s, u, float(dt), int(substeps))
    return ca.Function('sbj_rk4_step', [s, u], [s_next], ['s', 'u'], ['s_next'])


@functools.lru_cache(maxsize=64)
def integrator_step_dt(params: ModelParams, substeps: int = 1) -> ca.Function:
    """Return the RK4 map (s, u, dt) -> s(t + dt) with the step length as an input."""
    s = ca.SX.sym('s', STATE_SIZE)
    u = ca.SX.sym('u')
    dt = ca.SX.sym('dt')
    s_next = rk4_expression(dynamics(params), s, u, dt, int(substeps))
    return ca.Function('sbj_rk4_step_dt', [s, u, dt], [s_next], ['s', 'u', 'dt'], ['s_next'])


@dataclasses.dataclass(frozen=True, eq=False)
class StateTrajectory:
    """Sampled states s(t) [N, 4] at times t [N] (s), with the input u(t) [N] (m/s^2)."""

    t: FloatArray
    states: FloatArray
    controls: FloatArray

    def __post_init__(self) -> None:
        for array in (self.t, self.states, self.controls):
            array.setflags(write=False)


def _rhs(params: ModelParams) -> Any:
    f = dynamics(params)

    def rhs(_t: float, s: FloatArray, u: float) -> FloatArray:
        return np.asarray(f(s, u), dtype=float).ravel()

    return rhs


def integrate_constant_control(params: ModelParams, s0: ArrayLike, u: float, duration: float,
                               *, n_samples: int = 2, rtol: float = 1e-12,
                               atol: float = 1e-13) -> StateTrajectory:
    """Integrate eq. (7) accurately from s0 with constant u; a negative duration runs backward.

    Returns samples at n_samples equally spaced times from 0 to duration (DOP853, dense
    output).
    """
    s0 = np.asarray(s0, dtype=float).reshape(STATE_SIZE)
    times = np.linspace(0.0, float(duration), max(int(n_samples), 2))
    if duration == 0.0:
        states = np.repeat(s0[None, :], times.size, axis=0)
        return StateTrajectory(times, states, np.full(times.size, float(u)))
    result = solve_ivp(_rhs(params), (0.0, float(duration)), s0, method='DOP853',
                       t_eval=times, args=(float(u),), rtol=rtol, atol=atol)
    if not result.success:
        raise SolverError(f'the ODE integration of the SBJ dynamics failed: {result.message}')
    return StateTrajectory(times, result.y.T.copy(), np.full(times.size, float(u)))


def simulate_piecewise_constant(params: ModelParams, s0: ArrayLike, t_grid: Sequence[float],
                                controls: Sequence[float], *, rtol: float = 1e-10,
                                atol: float = 1e-12) -> FloatArray:
    """Integrate eq. (7) accurately with u = controls[k] on [t_grid[k], t_grid[k+1]].

    Each interval is one solve_ivp call (DOP853), so the control steps are never smoothed.
    Returns the states at the grid times, shape [len(t_grid), 4].
    """
    grid = np.asarray(t_grid, dtype=float)
    u = np.asarray(controls, dtype=float)
    if grid.ndim != 1 or u.shape != (grid.size - 1,):
        raise ValueError(f'need len(controls) == len(t_grid) - 1, got {u.shape} and {grid.shape}')
    rhs = _rhs(params)
    states = np.empty((grid.size, STATE_SIZE))
    states[0] = np.asarray(s0, dtype=float).reshape(STATE_SIZE)
    for k in range(u.size):
        result = solve_ivp(rhs, (grid[k], grid[k + 1]), states[k], method='DOP853',
                           args=(float(u[k]),), rtol=rtol, atol=atol)
        if not result.success:
            raise SolverError(f'the ODE integration failed on interval {k}: {result.message}')
        states[k + 1] = result.y[:, -1]
    return states


def mirror_state(s: ArrayLike) -> FloatArray:
    """Return the mirrored state [-phi, -phi', z_p, z_p'] (swing back: phi -> -phi)."""
    mirrored = np.array(s, dtype=float)
    mirrored[..., :2] *= -1.0
    return mirrored
