"""The transition optimal control problems: nominal (22) and relaxed (27) of the paper.

Transcription: direct multiple shooting. The decision variables are the states at N + 1 nodes
and a piecewise-constant u on the N intervals, ordered stage-wise (x0, u0, x1, u1, ..., x_N);
the constraints are, stage by stage, the continuity x_k+1 - F(x_k, u_k) = 0, then the initial
state (stage 0) and the final state (stage N); |u| <= u_max and the stroke are variable bounds.
That is the layout fatrop's structure detection reads. F is `substeps` fixed RK4 steps of the
model's dynamics, the same step the simulator uses. Why this choice: with u constant on an
interval the cost sum u_k^2 dt is the exact integral, z_p is integrated exactly (it is
quadratic in time), and the only discretisation error is RK4's on the pendulum, which at N = 60
and one substep is 1e-5 deg/s at the right boundary when the controls are replayed with an
adaptive integrator (a table entry replays faithfully in the simulator); collocation would add
states and hide the stage structure, and more substeps double the solve time for an error
nobody can measure. The whole NLP is one SX expression; the exact Hessian of the RK4 steps is
most of the solve time.

The NLP is parametric in p = [s_start (4), s_target (4), duration (1)], so one compiled solver
per (parameters, N, substeps, solver, relaxed) serves every amplitude and every initial state;
it is built once with `ca.nlpsol`, cached, and reused for every solve. A second solver instance
with warm-start options is built on the first warm-started solve. Solves on one problem object
are not thread-safe.

`jit=True` (for online re-planning) builds the same NLP, same variables, constraints, objective
and bounds, as an MX graph in which the N RK4 steps are one `map` of a single stage Function that
is compiled to C together with its derivatives (gcc, about 2 s once per process). The Hessian of
the Lagrangian then costs about 0.25 ms an evaluation instead of 1.4 ms; solutions agree with the
SX build to 1e-13.

`compiled=True` (the table build) is the same MX graph with the stage taken from the disk cache
of `sbj_model.compiled_code`: the stage and its one-direction derivatives compiled once per
machine (about 1.3 s), then loaded in milliseconds by every later process; without a C
compiler it warns and builds the SX NLP. Solutions agree with the SX build to solver tolerance
(1e-13 on the nominal problem, measured).
"""

from __future__ import annotations

from collections.abc import Mapping
import dataclasses
import enum
import functools
import math
import os
import tempfile
import time
from typing import Any, Literal
import warnings

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from sbj_model.compiled_code import CompiledCodeWarning, CompilerMissingError, compiled_function
from sbj_model.errors import InfeasibleAmplitudeError, SolverError
from sbj_model.juggling import JugglingConstants, check_amplitude, striking_motion
from sbj_model.model import STATE_SIZE, FloatArray, StateTrajectory, integrator_step_dt
from sbj_model.params import ModelParams

SolverName = Literal['fatrop', 'ipopt']
SOLVERS: tuple[str, ...] = ('fatrop', 'ipopt')

DEFAULT_INTERVALS = 60
DEFAULT_SUBSTEPS = 1
#: Fraction of u_max the planner leaves to the limiter (see planning_acceleration_limit).
PLANNING_ACCELERATION_RESERVE = 0.02
#: Stroke the planner leaves at each end [m]: z_p is bounded at the nodes only, and between
#: two nodes a quadratic piece can bulge past a node value by up to v^2 / (2 u).
PLANNING_STROKE_RESERVE = 0.001
#: Q_f of eq. (28): weights of the final pendulum error measured in deg and deg/s.
Q_F_DEG = (1.0e4, 1.0e4)

_STAGE = STATE_SIZE + 1
_P_START = slice(0, STATE_SIZE)
_P_TARGET = slice(STATE_SIZE, 2 * STATE_SIZE)
_P_DURATION = 2 * STATE_SIZE
_N_P = 2 * STATE_SIZE + 1
_TOLERANCE = 1e-10
_BOUND_RELAXATION = 1e-8
# The relaxed objective spans 60 to 1e7 (1e4 per squared degree); fatrop does not scale the
# NLP and fails from large deviations (the push of Section V.C) unless it is scaled down.
_RELAXED_OBJECTIVE_SCALE = 1e-2
#: C compiler flags of the jit build; -O2 compiles the stage functions in about 2 s.
_JIT_FLAGS = ('-O2',)
#: How many levels of derivatives of the stage function the jit build compiles (the Hessian of
#: the Lagrangian is a forward derivative of a reverse one).
_JIT_DERIVATIVE_DEPTH = 3


class SolveStatus(enum.Enum):
    """Outcome of one NLP solve."""

    SOLVED = 'solved'
    INFEASIBLE = 'infeasible'
    MAX_ITERATIONS = 'max_iterations'
    FAILED = 'failed'


@dataclasses.dataclass(frozen=True, eq=False)
class WarmStart:
    """Primal and dual values of a previous solve, to start the next one from."""

    x: FloatArray
    lam_x: FloatArray
    lam_g: FloatArray

    def __post_init__(self) -> None:
        for array in (self.x, self.lam_x, self.lam_g):
            array.setflags(write=False)


@dataclasses.dataclass(frozen=True, eq=False)
class TransitionSolution:
    """One solve of the transition problem; times from the start of the transition.

    Attributes:
        t: node times [N + 1] (s), from 0 to the transition duration.
        states: s at the nodes [N + 1, 4].
        controls: u on the intervals [N] (m/s^2), constant on [t_k, t_k+1].
        cost: the NLP objective (for the relaxed problem it includes the final-error term).
        control_effort: integral of u^2 (m^2/s^3).
        status, return_status: outcome, and the solver's own status string.
        success: True when the solver converged.
        solve_time_s: wall time of the solver call.
        final_error: (phi, phi') at the end minus the target (rad, rad/s).
        iterations: solver iterations.
        warm_start: primal and dual solution, to warm-start a neighbouring solve.

    """

    t: FloatArray
    states: FloatArray
    controls: FloatArray
    cost: float
    control_effort: float
    status: SolveStatus
    return_status: str
    success: bool
    solve_time_s: float
    final_error: tuple[float, float]
    iterations: int
    warm_start: WarmStart

    def __post_init__(self) -> None:
        for array in (self.t, self.states, self.controls):
            array.setflags(write=False)


def _solver_options(solver: str, n_constraints: int, *, warm: bool,
                    max_iter: int | None = None) -> dict[str, Any]:
    if solver == 'ipopt':
        ipopt: dict[str, Any] = {'print_level': 0, 'sb': 'yes', 'tol': _TOLERANCE,
                                 'constr_viol_tol': _TOLERANCE}
        if max_iter is not None:
            ipopt['max_iter'] = max_iter
        if warm:
            # Start from the given primal-dual point close to the central path.
            ipopt.update({'warm_start_init_point': 'yes', 'mu_init': 1e-6,
                          'warm_start_bound_push': 1e-9, 'warm_start_mult_bound_push': 1e-9,
                          'warm_start_slack_bound_push': 1e-9})
        return {'print_time': False, 'ipopt': ipopt}
    if solver == 'fatrop':
        fatrop: dict[str, Any] = {'print_level': 0, 'tol': _TOLERANCE}
        if max_iter is not None:
            fatrop['max_iter'] = max_iter
        if warm:
            # fatrop has no warm_start_init_point; a small initial barrier and bound push keep
            # it near x0 (measured: a re-solve in 4 instead of 10 iterations, a neighbouring
            # table entry in 8).
            fatrop.update({'mu_init': 1e-6, 'bound_push': 1e-6, 'bound_frac': 1e-6})
        # 'auto' reads the stage structure off the constraint Jacobian: it needs every row
        # tagged as equality or not, the variables ordered x0, u0, x1, u1, ..., x_N, and the
        # gap-closing rows written as x_k+1 - F(x_k, u_k) (coefficient +1 on x_k+1).
        return {'print_time': False, 'structure_detection': 'auto',
                'equality': [True] * n_constraints, 'fatrop': fatrop}
    raise ValueError(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}")


def planning_acceleration_limit(params: ModelParams,
                                reserve: float | None = None) -> float:
    """Return the |u| bound of the transition problems: u_max less a reserve [m/s^2].

    The paddle's limiter runs on the 1 kHz control grid; a plan at exactly u_max whose
    acceleration steps between two grid points needs a little more than u_max in one cycle
    to stay on track, so the limiter would clamp it (57 times a half-swing, measured). Planning
    with PLANNING_ACCELERATION_RESERVE of u_max in hand leaves the limiter that headroom.
    """
    fraction = PLANNING_ACCELERATION_RESERVE if reserve is None else reserve
    return params.u_max * (1.0 - fraction)


def _bounds(params: ModelParams, n: int, reserves: tuple[float, float]
            ) -> tuple[FloatArray, FloatArray]:
    lbx = np.full(n * _STAGE + STATE_SIZE, -np.inf)
    ubx = np.full(n * _STAGE + STATE_SIZE, np.inf)
    lbx[2::_STAGE] = params.z_p_min + reserves[1]
    ubx[2::_STAGE] = params.z_p_max - reserves[1]
    u_plan = planning_acceleration_limit(params, reserves[0])
    lbx[STATE_SIZE::_STAGE] = -u_plan
    ubx[STATE_SIZE::_STAGE] = u_plan
    # Both solvers relax every bound by 1e-8 max(1, |bound|); fatrop does not project the result
    # back (it returned |u| = u_max + 2e-7) and IPOPT's projection leaves 1e-10. Tightening by
    # the relaxation makes the returned trajectory respect the true limits, with both solvers
    # seeing the same NLP.
    for bound, sign in ((lbx, 1.0), (ubx, -1.0)):
        finite = np.isfinite(bound)
        bound[finite] += sign * _BOUND_RELAXATION * np.maximum(1.0, np.abs(bound[finite]))
    return lbx, ubx


class _CompiledNlp:
    """One parametric NLP and its solver instances (cold, and warm when first needed)."""

    def __init__(self, nlp: dict[str, ca.SX] | dict[str, ca.MX], solver: str, lbx: FloatArray,
                 ubx: FloatArray, guess: ca.Function, *, objective_scale: float) -> None:
        self._nlp = nlp
        self.objective_scale = objective_scale
        self.solver_name = solver
        self.lbx, self.ubx = lbx, ubx
        self.lbg = np.zeros(nlp['g'].numel())
        self.ubg = self.lbg.copy()
        self.guess = guess
        self._solvers: dict[tuple[bool, int | None, tuple[tuple[str, Any], ...]],
                            ca.Function] = {}
        self.solver(warm=False)

    def solver(self, *, warm: bool, max_iter: int | None = None,
               plugin_options: Mapping[str, Any] | None = None) -> ca.Function:
        """Return the solver instance, building it on first use.

        plugin_options are merged last into the plugin's own options (the 'fatrop' or 'ipopt'
        dict); each distinct set is one more cached instance.
        """
        extra = tuple(sorted((plugin_options or {}).items()))
        key = (warm, max_iter, extra)
        if key not in self._solvers:
            options = _solver_options(self.solver_name, self._nlp['g'].numel(), warm=warm,
                                      max_iter=max_iter)
            options[self.solver_name].update(dict(extra))
            name = (f'sbj_transition_{self.solver_name}{"_warm" if warm else ""}'
                    f'{"" if max_iter is None else f"_{max_iter}"}'
                    f'{f"_{len(self._solvers)}" if extra else ""}')
            self._solvers[key] = ca.nlpsol(name, self.solver_name, self._nlp, options)
        return self._solvers[key]


@functools.lru_cache(maxsize=32)
def _compiled_nlp(params: ModelParams, n_intervals: int, substeps: int, solver: str,
                  relaxed: bool, reserves: tuple[float, float], jit: bool = False,
                  compiled: bool = False) -> _CompiledNlp:
    n = n_intervals
    if jit:
        return _compiled_nlp_jit(params, n, substeps, solver, relaxed, reserves)
    if compiled:
        try:
            return _compiled_nlp_cached(params, n, substeps, solver, relaxed, reserves)
        except CompilerMissingError as err:
            warnings.warn(f'transition problem: {err}; solving with the uncompiled (SX) '
                          'functions, about five times slower', CompiledCodeWarning,
                          stacklevel=2)
    step = integrator_step_dt(params, substeps)
    w = ca.SX.sym('w', n * _STAGE + STATE_SIZE)
    p = ca.SX.sym('p', _N_P)
    dt = p[_P_DURATION] / n
    xs, us = _stages(w, n)
    nlp, scale = _transcription(w, p, [step(xs[k], us[k], dt) for k in range(n)], relaxed)
    lbx, ubx = _bounds(params, n, reserves)
    return _CompiledNlp(nlp, solver, lbx, ubx, _initial_guess_function(params, n, substeps),
                        objective_scale=scale)


def _stages(w: Any, n: int) -> tuple[list[Any], list[Any]]:
    """Return the node states x_0..x_N and controls u_0..u_N-1 of the stage-wise vector w."""
    xs = [w[k * _STAGE:k * _STAGE + STATE_SIZE] for k in range(n + 1)]
    us = [w[k * _STAGE + STATE_SIZE] for k in range(n)]
    return xs, us


def _transcription(w: Any, p: Any, next_states: list[Any], relaxed: bool
                   ) -> tuple[dict[str, Any], float]:
    """Return the NLP dict and its objective scale, given F(x_k, u_k) for k = 0..N-1.

    Rows stage by stage (continuity, then the initial state after stage 0, the final state
    last), as fatrop's structure detection reads them; SX or MX alike.
    """
    n = len(next_states)
    xs, us = _stages(w, n)
    dt = p[_P_DURATION] / n
    constraints = []
    for k in range(n):
        constraints.append(xs[k + 1] - next_states[k])
        if k == 0:
            constraints.append(xs[0] - p[_P_START])
    target = p[_P_TARGET]
    effort = dt * ca.sumsqr(ca.vertcat(*us))
    if relaxed:
        constraints.append(xs[n][2:] - target[2:])
        error_deg = (180.0 / math.pi) * (xs[n][:2] - target[:2])
        objective = (effort + Q_F_DEG[0] * error_deg[0] ** 2 + Q_F_DEG[1] * error_deg[1] ** 2)
        scale = _RELAXED_OBJECTIVE_SCALE
    else:
        constraints.append(xs[n] - target)
        objective = effort
        scale = 1.0
    return {'x': w, 'p': p, 'f': scale * objective, 'g': ca.vertcat(*constraints)}, scale


def _jit_options(depth: int) -> dict[str, Any]:
    # Temporary C files go to the system's temporary folder: a node's working directory may
    # not be writable.
    options: dict[str, Any] = {
        'jit': True, 'compiler': 'shell',
        'jit_options': {'flags': list(_JIT_FLAGS), 'verbose': False,
                        'directory': tempfile.gettempdir() + os.sep}}
    if depth > 0:
        options['der_options'] = _jit_options(depth - 1)
    return options


def _compiled_nlp_jit(params: ModelParams, n: int, substeps: int, solver: str, relaxed: bool,
                      reserves: tuple[float, float]) -> _CompiledNlp:
    """Return the NLP of `_compiled_nlp` as MX with one mapped, C-compiled RK4 stage."""
    step = integrator_step_dt(params, substeps)
    s_sym, u_sym, dt_sym = ca.SX.sym('s', STATE_SIZE), ca.SX.sym('u'), ca.SX.sym('dt')
    try:
        stage = ca.Function('sbj_transition_stage', [s_sym, u_sym, dt_sym],
                            [step(s_sym, u_sym, dt_sym)], ['s', 'u', 'dt'], ['s_next'],
                            _jit_options(_JIT_DERIVATIVE_DEPTH))
    except RuntimeError as err:
        raise SolverError(f'the jit build of the transition problem needs a C compiler (gcc) '
                          f'on the PATH; install one or use jit=False ({err})') from err
    w = ca.MX.sym('w', n * _STAGE + STATE_SIZE)
    p = ca.MX.sym('p', _N_P)
    xs, us = _stages(w, n)
    mapped = stage.map(n, 'serial')(ca.horzcat(*xs[:n]), ca.horzcat(*us), p[_P_DURATION] / n)
    nlp, scale = _transcription(w, p, [mapped[:, k] for k in range(n)], relaxed)
    lbx, ubx = _bounds(params, n, reserves)
    try:
        return _CompiledNlp(nlp, solver, lbx, ubx, _initial_guess_function(params, n, substeps),
                            objective_scale=scale)
    except RuntimeError as err:
        raise SolverError(f'the jit build of the transition problem failed to compile its '
                          f'derivatives; check the C compiler (gcc) or use jit=False ({err})'
                          ) from err


def _stage_function(params: ModelParams, substeps: int) -> ca.Function:
    """Return the RK4 stage (s, u, dt) -> s_next as one SX Function (what gets compiled)."""
    step = integrator_step_dt(params, substeps)
    s_sym, u_sym, dt_sym = ca.SX.sym('s', STATE_SIZE), ca.SX.sym('u'), ca.SX.sym('dt')
    return ca.Function('sbj_transition_stage', [s_sym, u_sym, dt_sym],
                       [step(s_sym, u_sym, dt_sym)], ['s', 'u', 'dt'], ['s_next'])


def _compiled_nlp_cached(params: ModelParams, n: int, substeps: int, solver: str,
                         relaxed: bool, reserves: tuple[float, float]) -> _CompiledNlp:
    """Return the NLP of `_compiled_nlp` as MX over the disk-cached compiled stage."""
    stage = compiled_function(_stage_function(params, substeps))
    w = ca.MX.sym('w', n * _STAGE + STATE_SIZE)
    p = ca.MX.sym('p', _N_P)
    xs, us = _stages(w, n)
    mapped = stage.map(n, 'serial')(ca.horzcat(*xs[:n]), ca.horzcat(*us), p[_P_DURATION] / n)
    nlp, scale = _transcription(w, p, [mapped[:, k] for k in range(n)], relaxed)
    lbx, ubx = _bounds(params, n, reserves)
    return _CompiledNlp(nlp, solver, lbx, ubx, _initial_guess_function(params, n, substeps),
                        objective_scale=scale)


def _initial_guess_function(params: ModelParams, n: int, substeps: int) -> ca.Function:
    """Return (s_start, s_target, duration) -> (w, ...) a dynamically consistent first guess.

    The paddle follows the cubic through both boundary paddle states (u at the interval
    midpoints, clipped to u_max); the pendulum follows from integrating that input.
    """
    step = integrator_step_dt(params, substeps)
    start = ca.SX.sym('start', STATE_SIZE)
    target = ca.SX.sym('target', STATE_SIZE)
    duration = ca.SX.sym('duration')
    dt = duration / n
    z0, v0, z1, v1 = start[2], start[3], target[2], target[3]
    # z(t) = z0 + v0 t + a t^2 + b t^3 meeting (z1, v1) at t = duration.
    a = (3.0 * (z1 - z0) - (2.0 * v0 + v1) * duration) / duration**2
    b = (2.0 * (z0 - z1) + (v0 + v1) * duration) / duration**3
    s = start
    parts = []
    for k in range(n):
        t_mid = (k + 0.5) * dt
        u = ca.fmin(ca.fmax(2.0 * a + 6.0 * b * t_mid, -params.u_max), params.u_max)
        parts += [s, u]
        s = step(s, u, dt)
    parts.append(s)
    return ca.Function('sbj_transition_guess', [start, target, duration], [ca.vertcat(*parts)])


def _status(stats: dict[str, Any]) -> SolveStatus:
    if stats.get('success', False):
        return SolveStatus.SOLVED
    text = f"{stats.get('return_status', '')} {stats.get('unified_return_status', '')}".lower()
    if 'infeasib' in text:
        return SolveStatus.INFEASIBLE
    if 'maximum' in text or 'max_iter' in text or 'limited' in text:
        return SolveStatus.MAX_ITERATIONS
    return SolveStatus.FAILED


class TransitionProblem:
    """The compiled transition problem (22), or (27) when relaxed, at one amplitude.

    `solve(initial_state)` links initial_state at the end of the left strike to s_i,r^- (the
    whole state, or for the relaxed problem the paddle state plus the weighted final pendulum
    error) over t_F - 2 tau. The NLP behind it is shared by every problem object with the same
    parameters, N, substeps, solver and relaxation.
    """

    def __init__(self, params: ModelParams, constants: JugglingConstants, *, n_intervals: int,
                 substeps: int, solver: str, relaxed: bool,
                 reserves: tuple[float, float] = (PLANNING_ACCELERATION_RESERVE,
                                                  PLANNING_STROKE_RESERVE),
                 jit: bool = False, compiled: bool = False) -> None:
        self.params = params
        self.constants = constants
        self.n_intervals = n_intervals
        self.substeps = substeps
        self.solver = solver
        self.relaxed = relaxed
        self.duration = constants.transition_duration
        self.target_state = constants.state_before_right_strike.copy()
        self.target_state.setflags(write=False)
        self.t = np.linspace(0.0, self.duration, n_intervals + 1)
        self.t.setflags(write=False)
        self.jit = jit
        self.compiled = compiled
        self._nlp = _compiled_nlp(params, n_intervals, substeps, solver, relaxed, reserves,
                                  jit, compiled)

    def parameter_vector(self, initial_state: ArrayLike) -> FloatArray:
        """Return the NLP parameter p = [initial_state, target, duration]."""
        start = np.asarray(initial_state, dtype=float).reshape(STATE_SIZE)
        return np.concatenate([start, self.target_state, [self.duration]])

    def initial_guess(self, initial_state: ArrayLike) -> FloatArray:
        """Return the default primal starting point for a solve from initial_state."""
        p = self.parameter_vector(initial_state)
        guess = self._nlp.guess(p[_P_START], p[_P_TARGET], p[_P_DURATION])
        guess_array: FloatArray = np.asarray(guess, dtype=np.float64).ravel()
        return np.clip(guess_array, self._nlp.lbx, self._nlp.ubx)

    def primal_vector(self, states: ArrayLike, controls: ArrayLike) -> FloatArray:
        """Return the NLP's primal vector of a trajectory: states [N + 1, 4], controls [N]."""
        n = self.n_intervals
        x = np.asarray(states, dtype=float)
        u = np.asarray(controls, dtype=float)
        if x.shape != (n + 1, STATE_SIZE) or u.shape != (n,):
            raise ValueError(f'need states [{n + 1}, {STATE_SIZE}] and controls [{n}], got '
                             f'{x.shape} and {u.shape}')
        w = np.empty(n * _STAGE + STATE_SIZE)
        for k in range(n):
            w[k * _STAGE:k * _STAGE + STATE_SIZE] = x[k]
            w[k * _STAGE + STATE_SIZE] = u[k]
        w[n * _STAGE:] = x[n]
        return w

    def solve(self, initial_state: ArrayLike, warm_start: WarmStart | None = None, *,
              max_iter: int | None = None, primal_guess: ArrayLike | None = None,
              plugin_options: Mapping[str, Any] | None = None) -> TransitionSolution:
        """Solve from initial_state (the state at t_i,l^+), optionally warm-started.

        max_iter caps the solver's iterations (a capped solve that stops reports FAILED).
        primal_guess (a `primal_vector`, no duals) replaces the default starting point of a
        solve with the cold options; it excludes warm_start. plugin_options override the
        solver plugin's options (for example fatrop's mu_init and tol).
        """
        p = self.parameter_vector(initial_state)
        args: dict[str, Any] = {'p': p, 'lbx': self._nlp.lbx, 'ubx': self._nlp.ubx,
                                'lbg': self._nlp.lbg, 'ubg': self._nlp.ubg}
        if warm_start is not None and primal_guess is not None:
            raise ValueError('give warm_start (primal and dual) or primal_guess, not both')
        if warm_start is not None:
            args['x0'] = warm_start.x
            args['lam_x0'] = warm_start.lam_x
            args['lam_g0'] = warm_start.lam_g
        elif primal_guess is not None:
            guess = np.asarray(primal_guess, dtype=float).ravel()
            if guess.shape != self._nlp.lbx.shape:
                raise ValueError(f'primal_guess has {guess.size} values, the NLP has '
                                 f'{self._nlp.lbx.size}; build it with primal_vector')
            args['x0'] = np.clip(guess, self._nlp.lbx, self._nlp.ubx)
        else:
            args['x0'] = self.initial_guess(initial_state)
        solver = self._nlp.solver(warm=warm_start is not None, max_iter=max_iter,
                                  plugin_options=plugin_options)
        started = time.perf_counter()
        result = solver(**args)
        elapsed = time.perf_counter() - started
        stats = solver.stats()
        w = np.asarray(result['x'], dtype=float).ravel()
        n = self.n_intervals
        states = np.stack([w[k * _STAGE:k * _STAGE + STATE_SIZE] for k in range(n + 1)])
        controls = w[STATE_SIZE:n * _STAGE:_STAGE].copy()
        dt = self.duration / n
        status = _status(stats)
        return TransitionSolution(
            t=self.t.copy(),
            states=states,
            controls=controls,
            cost=float(result['f']) / self._nlp.objective_scale,
            control_effort=float(dt * np.sum(controls**2)),
            status=status,
            return_status=str(stats.get('return_status', '')),
            success=status is SolveStatus.SOLVED,
            solve_time_s=elapsed,
            final_error=(float(states[-1, 0] - self.target_state[0]),
                         float(states[-1, 1] - self.target_state[1])),
            iterations=int(stats.get('iter_count', -1)),
            warm_start=WarmStart(w, np.asarray(result['lam_x'], dtype=float).ravel(),
                                 np.asarray(result['lam_g'], dtype=float).ravel()),
        )


def transition_problem(params: ModelParams, amplitude_rad: float, *,
                       n_intervals: int = DEFAULT_INTERVALS, solver: SolverName = 'fatrop',
                       relaxed: bool = False, substeps: int = DEFAULT_SUBSTEPS,
                       acceleration_reserve: float = PLANNING_ACCELERATION_RESERVE,
                       stroke_reserve: float = PLANNING_STROKE_RESERVE,
                       jit: bool = False, compiled: bool = False) -> TransitionProblem:
    """Return the compiled transition problem (22), or (27) if relaxed, at amplitude Phi [rad].

    The reserves (fraction of u_max, metres of stroke at each end) keep the plans a little
    inside the paddle's limits for the limiter's discrete-time tracking; 0 gives the paper's
    bounds exactly. jit compiles the stage dynamics and their derivatives to C (see the module
    docstring; raises SolverError without a C compiler). compiled takes the compiled stage from
    the disk cache instead (no compile after the first process; without a C compiler it warns
    and uses the SX build). Raises InfeasibleAmplitudeError when a juggling constraint fails
    before any solve.
    """
    if not (0.0 <= acceleration_reserve < 0.5 and 0.0 <= stroke_reserve < 0.02):
        raise ValueError(f'reserves must lie in [0, 0.5) of u_max and [0, 0.02) m, got '
                         f'{acceleration_reserve} and {stroke_reserve}')
    if solver not in SOLVERS:
        raise ValueError(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}")
    if n_intervals < 2 or substeps < 1:
        raise ValueError(f'need n_intervals >= 2 and substeps >= 1, got {n_intervals}, '
                         f'{substeps}')
    constants = check_amplitude(params, amplitude_rad)
    return TransitionProblem(params, constants, n_intervals=int(n_intervals),
                             substeps=int(substeps), solver=solver, relaxed=bool(relaxed),
                             reserves=(float(acceleration_reserve), float(stroke_reserve)),
                             jit=bool(jit), compiled=bool(compiled))


@dataclasses.dataclass(frozen=True, eq=False)
class NominalTrajectory:
    """The nominal swing from the left impact (t = 0) to the right impact (t = t_F), SI units.

    Attributes:
        constants: the juggling constants at this amplitude.
        transition: the optimised transition; its times are shifted here by tau.
        t, states, controls: the transition on its grid, t from tau to t_F - tau.
        strike_left, strike_right: the striking motions on [-tau, tau] and
            [t_F - tau, t_F + tau], u = -g/2.
        cost: integral of u^2 over the transition (m^2/s^3).
        status, success, solve_time_s: outcome of the solve.

    """

    constants: JugglingConstants
    transition: TransitionSolution
    t: FloatArray
    states: FloatArray
    controls: FloatArray
    strike_left: StateTrajectory
    strike_right: StateTrajectory
    cost: float
    status: SolveStatus
    success: bool
    solve_time_s: float

    def __post_init__(self) -> None:
        self.t.setflags(write=False)

    def paddle_reference(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Return the exact paddle z_p, z_p', u at times t in [-tau, t_F + tau].

        The paddle motion is piecewise quadratic: u = -g/2 in the strikes and u_k on the
        transition intervals.
        """
        times = np.atleast_1d(np.asarray(t, dtype=float))
        tau = self.strike_left.t[-1]
        t_flight = self.constants.flight_time
        if np.any(times < -tau - 1e-12) or np.any(times > t_flight + tau + 1e-12):
            raise ValueError(f'paddle_reference covers [{-tau}, {t_flight + tau}] s only')
        u_strike = float(self.strike_left.controls[0])
        knots_t = np.concatenate([[-tau], self.t, [t_flight + tau]])
        left = self.constants.impact_state_left
        z_start = left[2] - left[3] * tau + 0.5 * u_strike * tau**2
        v_start = left[3] - u_strike * tau
        knots_u = np.concatenate([[u_strike], self.controls, [u_strike]])
        # Start state of every piece, by exact integration of the piecewise-constant input.
        knots_z = [z_start]
        knots_v = [v_start]
        for k in range(knots_u.size):
            h = knots_t[k + 1] - knots_t[k]
            knots_z.append(knots_z[-1] + knots_v[-1] * h + 0.5 * knots_u[k] * h**2)
            knots_v.append(knots_v[-1] + knots_u[k] * h)
        index = np.clip(np.searchsorted(knots_t, times, side='right') - 1, 0, knots_u.size - 1)
        h = times - knots_t[index]
        u = knots_u[index]
        v = np.asarray(knots_v)[index] + u * h
        z = np.asarray(knots_z)[index] + np.asarray(knots_v)[index] * h + 0.5 * u * h**2
        return z, v, u


def nominal_trajectory(params: ModelParams, amplitude_rad: float, *,
                       n_intervals: int = DEFAULT_INTERVALS, solver: SolverName = 'fatrop',
                       substeps: int = DEFAULT_SUBSTEPS, strike_samples: int = 51,
                       acceleration_reserve: float = PLANNING_ACCELERATION_RESERVE,
                       stroke_reserve: float = PLANNING_STROKE_RESERVE
                       ) -> NominalTrajectory:
    """Return the nominal trajectory at amplitude Phi [rad]: strikes and optimised transition.

    Raises InfeasibleAmplitudeError if a juggling constraint fails or (22) has no solution.
    """
    problem = transition_problem(params, amplitude_rad, n_intervals=n_intervals, solver=solver,
                                 substeps=substeps, acceleration_reserve=acceleration_reserve,
                                 stroke_reserve=stroke_reserve)
    constants = problem.constants
    solution = problem.solve(constants.state_after_left_strike)
    if not solution.success:
        raise InfeasibleAmplitudeError(
            f'at amplitude {math.degrees(constants.amplitude):.4g} deg the transition problem '
            f'(22) found no paddle motion from s_i,l^+ to s_i,r^- within |u| <= {params.u_max} '
            f'm/s^2 and the stroke [{params.z_p_min}, {params.z_p_max}] m: the paddle cannot '
            f'synchronise the pendulum with these limits and c_d = {params.c_d} N m s/rad '
            f'({solver}: {solution.status.value}, {solution.return_status})',
            constraint='transition')
    tau = params.tau
    left = striking_motion(params, constants.impact_state_left, n_samples=strike_samples)
    right_local = striking_motion(params, constants.impact_state_right,
                                  n_samples=strike_samples)
    right = StateTrajectory(right_local.t + constants.flight_time, right_local.states.copy(),
                            right_local.controls.copy())
    return NominalTrajectory(
        constants=constants,
        transition=solution,
        t=solution.t + tau,
        states=solution.states,
        controls=solution.controls,
        strike_left=left,
        strike_right=right,
        cost=solution.control_effort,
        status=solution.status,
        success=solution.success,
        solve_time_s=solution.solve_time_s,
    )

