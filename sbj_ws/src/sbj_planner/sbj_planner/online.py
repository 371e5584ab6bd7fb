"""Online re-planning: after every impact, solve the relaxed problem (27) from the measured state.

The paper answers the deviation measured at a nominal impact with the nearest entry of a table
precomputed over |delta_phi| <= 0.5 deg, |delta_phi_dot| <= 3 deg/s (Section IV). Here the
same problem is solved for the deviation actually measured: the perturbed impact state
(Phi + delta_phi, delta_phi_dot, z_p,i, z_p,i') of (25), the striking motion integrated for tau
to s_i,l^+, then (27) to s_i,r^-, all inside the tau = 50 ms between the impact and the start
of the transition. The answer is a TableEntry, so the juggling cycle composes it like a table
entry; when it is not there in time the caller uses the table's entry instead (`OnlineSource`).

Choices, each measured (docs/benchmarks.md, "Online re-planning"):

- The NLP is sbj_model's (27) built with `jit=True`: the 60 RK4 stages are one mapped Function
  compiled to C with its derivatives, about 0.6 ms an interior-point iteration instead of
  about 1.9 ms. Building it costs a few seconds once per process, in `prewarm`.
- Starting point. Interior-point methods warm-start poorly (fatrop 1.1 has no
  warm_start_init_point option). From the previous solution with sbj_model's warm-start
  options (small barrier and bound push, its duals), a solve took a median of 54 and up to 163
  iterations over deviations drawn in +-1 deg, +-10 deg/s, and up to 58 in the recovery from a
  push. What helps is a primal guess close to the answer: the table's interpolated entry while
  the deviation lies on the table's grid (a median of 11 iterations instead of 14 over the
  deviations of a closed-loop run), and during the recovery from a push, whose deviation moves
  by about 0.3 deg and 5 deg/s a half-swing, the previous answer. A far guess is worse than
  the problem's default first guess (the cubic paddle motion): from the V.C push 41 iterations
  from the clamped table entry, 48 from the answer to the nominal deviation, 23 from the
  default. So a solve starts from the given table entry unless it is clamped, else from the
  previous answer at that amplitude if its deviation lies within CHAIN_RADIUS, else from the
  default.
- Initial barrier: fatrop's default mu_init = 0.1 inside the paper's interval (23), 10 beyond
  it, where the default spent 43 iterations on the V.C push against 23 (NEAR_ and
  FAR_PLUGIN_OPTIONS).
- The deadline. A CasADi solve cannot be interrupted from Python, and fatrop has neither a
  wall-clock limit nor an iteration callback (it never calls nlpsol's `iteration_callback`).
  So each solve gets an iteration cap that fits the budget at the recently measured time per
  iteration (the median of the last few solves; at most max_iter, above every converged solve
  measured), and the wall time of the whole answer is checked afterwards: over budget_s or
  not converged, the answer is withheld (None) and counted, and the caller uses the table,
  which answers in microseconds. A worker process with a timeout would bound the caller's
  wait exactly, but the abandoned solve would keep one of the two cores busy into the next
  half-swing, and every process would compile and warm its own solver; with the cap, a slow
  machine costs a fallback rather than a late answer.

Pure: numpy, casadi and sbj_model; no ROS. Not thread-safe (one solver instance is shared by
every amplitude): call `plan` from one thread.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
import enum
import math
import time

import numpy as np
from sbj_model import (
    SOLVERS,
    ModelParams,
    TransitionProblem,
    TransitionSolution,
    integrator_step,
    juggling_constants,
    striking_acceleration,
    transition_problem,
)
from sbj_model.ocp import SolverName

from sbj_planner.cycle import INTERVAL_23, TransitionRequest
from sbj_planner.deviation import LEFT, RIGHT
from sbj_planner.errors import SelectionError
from sbj_planner.ladder import SAME_AMPLITUDE_RAD, format_deg
from sbj_planner.table_store import TableEntry, mirror_states

#: fatrop (or ipopt) options of an online solve from a deviation inside the paper's interval
#: (23): the solver's default initial barrier.
NEAR_PLUGIN_OPTIONS: dict[str, float] = {'mu_init': 0.1, 'tol': 1e-8}
#: ... and from one outside it: a large initial barrier keeps the first iterations away from
#: the bounds.
FAR_PLUGIN_OPTIONS: dict[str, float] = {'mu_init': 10.0, 'tol': 1e-8}
#: Largest iteration cap of an online solve; the converged solves measured needed at most 23.
DEFAULT_MAX_ITERATIONS = 30
#: Smallest iteration cap, however slow the machine (the converged solves measured needed 9 to
#: 23 iterations).
MIN_ITERATIONS = 10
#: Default time for the whole answer [s]: measured deviation in, entry out.
DEFAULT_BUDGET_S = 0.025
#: Time of an answer outside the solver [s]: strike integration, checks, conversions (0.5 ms
#: measured, doubled).
ANSWER_OVERHEAD_S = 0.001
#: Solves whose time per iteration makes the running median the cap is computed from: a median
#: ignores the odd solve slowed down by another process.
ITERATION_TIME_WINDOW = 9
#: RK4 steps of the strike integration over tau (error below 1e-9 rad against DOP853).
STRIKE_SUBSTEPS = 10
#: The previous answer starts a solve whose deviation differs from its own by less than this
#: in |delta_phi| / 1 deg + |delta_phi_dot| / 10 deg/s.
CHAIN_RADIUS = 1.0
_CHAIN_SCALE = (math.radians(1.0), math.radians(10.0))
#: Largest paddle end-state error an answer may have [m], [m/s]: the next strike starts there.
PADDLE_END_TOLERANCE = 1e-6
#: Deviations prewarm solves from at every amplitude [deg], [deg/s]: the nominal, the corners
#: of the paper's interval (23) and the push of Section V.C.
PREWARM_DEVIATIONS_DEG: tuple[tuple[float, float], ...] = (
    (0.0, 0.0), (0.5, 3.0), (-0.5, -3.0), (0.5, -3.0), (-0.5, 3.0), (3.9, -53.5))


class Outcome(enum.Enum):
    """What became of one online solve."""

    SOLVED = 'solved'
    DEADLINE_MISSED = 'deadline_missed'
    FAILED = 'failed'
    REJECTED = 'rejected'


@dataclass(frozen=True)
class SolveStats:
    """One online solve: what was asked, how long it took and what came of it.

    Attributes:
        amplitude: Phi [rad]; side: LEFT (1) or RIGHT (-1).
        delta_phi, delta_phi_dot: the mirrored deviation at the nominal impact [rad], [rad/s].
        outcome: SOLVED (entry returned), DEADLINE_MISSED (solved, but after budget_s),
            FAILED (no convergence within the iteration cap), REJECTED (converged, but the
            paddle would not meet the next strike or leaves its limits).
        elapsed_s: wall time of the whole answer: strike integration, solve and checks.
        solver_s: wall time of the solver call alone.
        iterations: solver iterations; iteration_cap: the cap this solve had.
        solver_status: the solve's SolveStatus value ('solved', 'max_iterations', ...).
        cost: objective of (27) (effort plus the Q_f-weighted final error).
        final_error: (phi, phi') at s_i,r^- minus nominal, in the LEFT frame [rad], [rad/s].
        guess: where the solve started: 'entry' (the given table entry), 'last' (the
            previous answer at this amplitude) or 'default'.

    """

    amplitude: float
    side: int
    delta_phi: float
    delta_phi_dot: float
    outcome: Outcome
    elapsed_s: float
    solver_s: float
    iterations: int
    iteration_cap: int
    solver_status: str
    cost: float
    final_error: tuple[float, float]
    guess: str

    @property
    def deadline_missed(self) -> bool:
        """Say whether the solve finished after the budget."""
        return self.outcome is Outcome.DEADLINE_MISSED


@dataclass(frozen=True)
class OnlineResult:
    """The answer to one request: the entry (None: use the table) and how it was found."""

    entry: TableEntry | None
    stats: SolveStats


@dataclass(frozen=True)
class TimingSummary:
    """Distribution of the answer times of a sequence of solves [s], and what became of them."""

    count: int
    p50_s: float
    p90_s: float
    p99_s: float
    max_s: float
    solved: int
    deadline_missed: int
    failed: int
    rejected: int
    median_iterations: float
    max_iterations: int

    @classmethod
    def of(cls, stats: Sequence[SolveStats]) -> TimingSummary:
        """Summarise solves; the percentiles are numpy's (linear interpolation)."""
        if not stats:
            raise ValueError('no solves to summarise')
        times = np.array([s.elapsed_s for s in stats])
        iterations = np.array([s.iterations for s in stats])
        outcomes = [s.outcome for s in stats]
        p50, p90, p99 = (float(v) for v in np.percentile(times, [50.0, 90.0, 99.0]))
        return cls(count=len(stats), p50_s=p50, p90_s=p90, p99_s=p99, max_s=float(times.max()),
                   solved=outcomes.count(Outcome.SOLVED),
                   deadline_missed=outcomes.count(Outcome.DEADLINE_MISSED),
                   failed=outcomes.count(Outcome.FAILED),
                   rejected=outcomes.count(Outcome.REJECTED),
                   median_iterations=float(np.median(iterations)),
                   max_iterations=int(iterations.max()))


class OnlinePlanner:
    """Solve (27) from the measured deviation at a nominal impact, one problem per amplitude.

    `prewarm()` before juggling compiles the problem, builds the solver instances and solves
    every amplitude from a few states, so the first real answer costs what every later one
    does; `plan()` answers one deviation. Every answer is recorded in `history` (the last
    `history_size`). Without prewarm the first answer builds the problem (seconds) and misses.
    """

    def __init__(self, params: ModelParams, amplitudes_rad: Iterable[float], *,
                 solver: SolverName = 'fatrop', n_intervals: int = 60,
                 budget_s: float = DEFAULT_BUDGET_S,
                 max_iter: int = DEFAULT_MAX_ITERATIONS, jit: bool = True,
                 chain: bool = True, history_size: int = 10_000) -> None:
        amplitudes = tuple(sorted(float(a) for a in amplitudes_rad))
        if not amplitudes or not all(math.isfinite(a) and a > 0.0 for a in amplitudes):
            raise ValueError(f'need at least one finite positive amplitude [rad], got '
                             f'{amplitudes}')
        if solver not in SOLVERS:
            raise ValueError(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}")
        if not (math.isfinite(budget_s) and budget_s >= 0.0):
            raise ValueError(f'budget_s must be zero (every answer misses: the table answers) '
                             f'or positive, got {budget_s}')
        if max_iter < MIN_ITERATIONS or n_intervals < 2:
            raise ValueError(f'need max_iter >= {MIN_ITERATIONS} and n_intervals >= 2, got '
                             f'{max_iter}, {n_intervals}')
        self.params = params
        self.amplitudes = amplitudes
        self.solver = solver
        self.n_intervals = int(n_intervals)
        self.budget_s = float(budget_s)
        self.max_iter = int(max_iter)
        self.jit = bool(jit)
        #: Start a solve from the previous answer when it is close (see the module docstring).
        self.chain = bool(chain)
        self.history: deque[SolveStats] = deque(maxlen=history_size)
        #: Median wall time of one solver iteration over the last solves [s]; None until the
        #: first solve.
        self.iteration_s: float | None = None
        self._iteration_times: deque[float] = deque(maxlen=ITERATION_TIME_WINDOW)
        self._problems: dict[float, TransitionProblem] = {}
        #: The last converged answer by amplitude: its deviation and primal vector.
        self._last: dict[float, tuple[float, float, np.ndarray]] = {}
        self._strike = integrator_step(params, params.tau, STRIKE_SUBSTEPS)
        self._u_strike = striking_acceleration(params)

    # --- set-up ---------------------------------------------------------------------------

    def _amplitude(self, amplitude: float) -> float:
        for a in self.amplitudes:
            if abs(a - amplitude) < SAME_AMPLITUDE_RAD:
                return a
        raise SelectionError(f'no online problem for {math.degrees(amplitude):g} deg; the '
                             f'planner covers {format_deg(self.amplitudes)} deg')

    def problem(self, amplitude: float) -> TransitionProblem:
        """Return the relaxed problem (27) of an amplitude, building it on first use."""
        key = self._amplitude(amplitude)
        if key not in self._problems:
            self._problems[key] = transition_problem(
                self.params, key, n_intervals=self.n_intervals, solver=self.solver,
                relaxed=True, jit=self.jit)
        return self._problems[key]

    def prewarm(self, deviations_deg: Sequence[tuple[float, float]] = PREWARM_DEVIATIONS_DEG
                ) -> list[SolveStats]:
        """Build every amplitude's problem and solve it from a few deviations [deg], [deg/s].

        Also builds the solver instance of every iteration cap, and seeds the time per
        iteration. The solves are not recorded in `history`; they are returned. Raises
        SolverError when the jit build has no C compiler.
        """
        done: list[SolveStats] = []
        for index, amplitude in enumerate(self.amplitudes):
            problem = self.problem(amplitude)
            if index == 0:
                # Every amplitude shares the NLP, so its solver instances: one per cap.
                start = problem.constants.state_after_left_strike
                for cap in range(MIN_ITERATIONS, self.max_iter + 1):
                    for options in (NEAR_PLUGIN_OPTIONS, FAR_PLUGIN_OPTIONS):
                        problem.solve(start, max_iter=cap, plugin_options=options)
            for dphi_deg, dphid_deg in deviations_deg:
                done.append(self._plan(amplitude, LEFT, math.radians(dphi_deg),
                                       math.radians(dphid_deg), None, record=False,
                                       capped=False).stats)
            self._last.pop(amplitude, None)
        return done

    def iteration_cap(self) -> int:
        """Return the iteration cap that fits the budget at the median time per iteration."""
        if self.iteration_s is None or self.iteration_s <= 0.0:
            return self.max_iter
        fits = math.floor((self.budget_s - ANSWER_OVERHEAD_S) / self.iteration_s)
        return min(self.max_iter, max(MIN_ITERATIONS, fits))

    # --- answers --------------------------------------------------------------------------

    def start_state(self, amplitude: float, delta_phi: float, delta_phi_dot: float
                    ) -> np.ndarray:
        """Return s_i,l^+ of the perturbed impact state (25), LEFT frame, strike over tau."""
        constants = juggling_constants(self.params, self._amplitude(amplitude))
        impact = constants.impact_state_left + np.array([delta_phi, delta_phi_dot, 0.0, 0.0])
        return np.asarray(self._strike(impact, self._u_strike), dtype=float).ravel()

    def plan(self, amplitude: float, side: int, delta_phi: float, delta_phi_dot: float, *,
             guess_entry: TableEntry | None = None, record: bool = True) -> OnlineResult:
        """Answer the mirrored deviation measured at a nominal impact on side.

        Returns the transition as a TableEntry (states mirrored for side, like a table's), or
        None in `entry` when it failed or came after budget_s. guess_entry, the table's entry
        for the same request (mirrored for side), is the solve's starting point unless it is
        clamped to the table's grid (see the module docstring); record False leaves the answer
        out of `history`.
        """
        return self._plan(amplitude, side, delta_phi, delta_phi_dot, guess_entry,
                          record=record, capped=True)

    def _plan(self, amplitude: float, side: int, delta_phi: float, delta_phi_dot: float,
              guess_entry: TableEntry | None, *, record: bool, capped: bool) -> OnlineResult:
        started = time.perf_counter()
        if side not in (LEFT, RIGHT):
            raise SelectionError(f'side must be LEFT (1) or RIGHT (-1), got {side}')
        if not (math.isfinite(delta_phi) and math.isfinite(delta_phi_dot)):
            raise SelectionError(f'deviation must be finite, got delta_phi={delta_phi}, '
                                 f'delta_phi_dot={delta_phi_dot}')
        key = self._amplitude(amplitude)
        problem = self.problem(key)
        start = self.start_state(key, delta_phi, delta_phi_dot)
        primal, guess = None, 'default'
        last = self._last.get(key)
        if guess_entry is not None and not guess_entry.clamped:
            primal, guess = self._primal_of(problem, guess_entry, side), 'entry'
        elif self.chain and last is not None and (
                abs(delta_phi - last[0]) / _CHAIN_SCALE[0]
                + abs(delta_phi_dot - last[1]) / _CHAIN_SCALE[1] <= CHAIN_RADIUS):
            primal, guess = last[2], 'last'
        near = abs(delta_phi) <= INTERVAL_23[0] and abs(delta_phi_dot) <= INTERVAL_23[1]
        cap = self.iteration_cap() if capped else self.max_iter
        solution = problem.solve(start, primal_guess=primal, max_iter=cap,
                                 plugin_options=NEAR_PLUGIN_OPTIONS if near
                                 else FAR_PLUGIN_OPTIONS)
        if solution.iterations > 0:
            self._iteration_times.append(solution.solve_time_s / solution.iterations)
            self.iteration_s = float(np.median(self._iteration_times))
        if not solution.success:
            outcome = Outcome.FAILED
        else:
            self._last[key] = (delta_phi, delta_phi_dot, solution.warm_start.x)
            outcome = (Outcome.SOLVED if self._paddle_ok(problem, start, solution)
                       else Outcome.REJECTED)
        elapsed = time.perf_counter() - started
        if outcome is Outcome.SOLVED and elapsed > self.budget_s:
            outcome = Outcome.DEADLINE_MISSED
        stats = SolveStats(
            amplitude=key, side=side, delta_phi=delta_phi, delta_phi_dot=delta_phi_dot,
            outcome=outcome, elapsed_s=elapsed, solver_s=solution.solve_time_s,
            iterations=solution.iterations, iteration_cap=cap,
            solver_status=solution.status.value, cost=solution.cost,
            final_error=solution.final_error, guess=guess)
        if record:
            self.history.append(stats)
        entry = None
        if outcome is Outcome.SOLVED:
            entry = TableEntry(t=solution.t, states=mirror_states(solution.states, side),
                               controls=solution.controls, indices=(-1, -1), relaxed=True,
                               final_error=solution.final_error, cost=solution.cost)
        return OnlineResult(entry, stats)

    @staticmethod
    def _primal_of(problem: TransitionProblem, entry: TableEntry, side: int) -> np.ndarray:
        """Return an entry as the problem's primal vector, resampled onto its grid if need be."""
        states = mirror_states(entry.states, side)
        controls = entry.controls
        if controls.size != problem.n_intervals:
            t = problem.t * (entry.t[-1] / problem.t[-1])
            states = np.stack([np.interp(t, entry.t, states[:, i]) for i in range(4)], axis=1)
            middle = 0.5 * (t[1:] + t[:-1])
            index = np.clip(np.searchsorted(entry.t, middle) - 1, 0, controls.size - 1)
            controls = controls[index]
        return problem.primal_vector(states, controls)

    def _paddle_ok(self, problem: TransitionProblem, start: np.ndarray,
                   solution: TransitionSolution) -> bool:
        """Check the paddle replayed exactly from start meets the next strike, within limits."""
        params = self.params
        u = solution.controls
        dt = problem.duration / u.size
        v = start[3] + dt * np.concatenate([[0.0], np.cumsum(u)])
        z = start[2] + np.concatenate([[0.0], np.cumsum(v[:-1] * dt + 0.5 * u * dt**2)])
        target = problem.target_state
        return bool(abs(z[-1] - target[2]) <= PADDLE_END_TOLERANCE
                    and abs(v[-1] - target[3]) <= PADDLE_END_TOLERANCE
                    and np.max(np.abs(u)) <= params.u_max
                    and params.z_p_min <= z.min() and z.max() <= params.z_p_max)

    def summary(self) -> TimingSummary:
        """Summarise the recorded answers."""
        return TimingSummary.of(list(self.history))


class OnlineSource:
    """Online answers for the juggling cycle's requests, where the table's entry is used today.

    `select(request, guess)` returns the online entry, or None when the solve failed or missed
    its deadline (counted in `fallbacks`); the caller writes
    `entry = source.select(request, table_entry) or table_entry`, table_entry being the
    table's (interpolated) entry for the same request, which also starts the solve.
    """

    def __init__(self, planner: OnlinePlanner) -> None:
        self.planner = planner
        self.answers = 0
        self.fallbacks = 0
        self.last: OnlineResult | None = None

    def select(self, request: TransitionRequest, guess: TableEntry | None = None
               ) -> TableEntry | None:
        """Return the online entry for a request, or None to use the table's."""
        result = self.planner.plan(request.amplitude, request.side, request.delta_phi,
                                   request.delta_phi_dot, guess_entry=guess)
        self.last = result
        if result.entry is None:
            self.fallbacks += 1
        else:
            self.answers += 1
        return result.entry
