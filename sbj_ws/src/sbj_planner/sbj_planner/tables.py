"""Lookup tables of Section IV: build (27)/(22) over the deviation grid, store, load, select.

Building route. Entries are solved in a serpentine over the grid, each warm-started from
its neighbour. (22) is tried first with a small iteration cap: from a neighbour's solution it
converges in a handful of iterations when it is feasible, so most entries cost one short solve.
Where that fails, the relaxed problem (27) is solved; it always has a solution (only the final
paddle state is constrained). Proving (22) infeasible by running a solver to its end costs
many iterations, so (27) decides: if (22) were feasible, its optimum J22 would be a candidate
for (27), so the optimum of (27) has Q_f-weighted final error e^T Q_f e <= J22 <=
u_max^2 (t_F - 2 tau). An entry whose (27) error exceeds that bound is proven relaxed. Below
the bound (22) gets one full cold solve; only if that fails too is the entry relaxed. No entry
is marked relaxed while (22) might still have a solution the capped attempt missed.

Two measured shortcuts keep that logic and its results (docs/benchmarks.md, "Lookup tables"):
(27) is solved cold, from the default guess, and warm-started from the last relaxed entry only
if that fails: from the neighbour's relaxed optimum fatrop needed about 54 iterations, cold
about 25, to the same optimum (final errors equal to 1e-12). And after an entry proven relaxed
by the bound, (27) comes first: where its error exceeds the bound again the capped attempt at
(22), which would spend its 25 iterations failing, is skipped.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import dataclasses
import math
import os
from pathlib import Path
import time
from typing import Any, TypedDict

import numpy as np
from sbj_model import (
    PLANNING_ACCELERATION_RESERVE,
    PLANNING_STROKE_RESERVE,
    Q_F_DEG,
    ModelParams,
    TransitionProblem,
    TransitionSolution,
    WarmStart,
    juggling_constants,
    params_hash,
    state_after_strike,
    transition_problem,
)
from sbj_model.ocp import SolverName

from sbj_planner.errors import TableBuildError, TableFileError
from sbj_planner.ladder import PAPER_AMPLITUDES_DEG, SAME_AMPLITUDE_RAD
from sbj_planner.table_store import (
    LEFT,
    RIGHT,
    AmplitudeTable,
    DeviationGrid,
    TableEntry,
    load_table,
    table_file_name,
)

__all__ = [
    'LEFT', 'PAPER_AMPLITUDES_DEG', 'RIGHT', 'AmplitudeTable', 'BuildSettings', 'DeviationGrid',
    'TableEntry', 'build', 'default_table_dir', 'load', 'table_path',
]


@dataclasses.dataclass(frozen=True)
class BuildSettings:
    """How a table is built; stored in the file so a table says how it was made."""

    n_intervals: int = 60
    substeps: int = 1
    solver: SolverName = 'fatrop'
    #: iteration cap of the first, warm-started attempt at (22)
    quick_iterations: int = 25
    acceleration_reserve: float = PLANNING_ACCELERATION_RESERVE
    stroke_reserve: float = PLANNING_STROKE_RESERVE

    def as_dict(self) -> dict[str, Any]:
        """Return the settings as a JSON-ready mapping."""
        return dataclasses.asdict(self)


def weighted_error(error: Sequence[float]) -> float:
    """Return e^T Q_f e with e in deg and deg/s, eq. (28)."""
    e_deg = np.degrees(np.asarray(error, dtype=float))
    return float(Q_F_DEG[0] * e_deg[0] ** 2 + Q_F_DEG[1] * e_deg[1] ** 2)


def default_table_dir(params: ModelParams) -> Path:
    """Return the user cache folder for tables of these parameters."""
    cache = Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache')
    return cache / 'sbj' / 'tables' / params_hash(params)[:16]


def table_path(directory: Path, amplitude_rad: float) -> Path:
    """Return the file of one amplitude's table in a folder."""
    return Path(directory) / table_file_name(amplitude_rad)


def load(path: Path, params: ModelParams) -> AmplitudeTable:
    """Load a table and refuse it unless it was built for these parameters."""
    return load_table(path, params_hash(params))


def _solve_relaxed(relaxed_problem: TransitionProblem, start: np.ndarray,
                   warm_relaxed: WarmStart | None) -> TransitionSolution:
    """Return (27) solved cold, or warm-started from the last relaxed entry if cold fails."""
    solution = relaxed_problem.solve(start)
    if not solution.success and warm_relaxed is not None:
        solution = relaxed_problem.solve(start, warm_start=warm_relaxed)
    return solution


def _solve_entry(exact_problem: TransitionProblem, relaxed_problem: TransitionProblem,
                 start: np.ndarray, warm_exact: WarmStart | None,
                 warm_relaxed: WarmStart | None, bound: float, quick_iterations: int,
                 relaxed_first: bool = False) -> tuple[TransitionSolution | None, bool, str]:
    """Return (solution, relaxed, why none) for one grid entry, by the route of the module.

    relaxed_first (the previous entry was proven relaxed) solves (27) before the capped (22).
    """
    relaxed_solution: TransitionSolution | None = None
    if relaxed_first:
        relaxed_solution = _solve_relaxed(relaxed_problem, start, warm_relaxed)
        if relaxed_solution.success and weighted_error(relaxed_solution.final_error) > bound:
            return relaxed_solution, True, ''
    quick = exact_problem.solve(start, warm_start=warm_exact, max_iter=quick_iterations)
    if quick.success:
        return quick, False, ''
    if relaxed_solution is None:
        relaxed_solution = _solve_relaxed(relaxed_problem, start, warm_relaxed)
    if relaxed_solution.success and weighted_error(relaxed_solution.final_error) > bound:
        return relaxed_solution, True, ''
    full = exact_problem.solve(start)
    if full.success:
        return full, False, ''
    if relaxed_solution.success:
        return relaxed_solution, True, ''
    return None, True, (f'(22) {full.return_status}, (27) {relaxed_solution.return_status}')


def _max_abs(values: np.ndarray) -> float:
    return float(np.max(np.abs(values))) if values.size else 0.0


class _ProblemOptions(TypedDict):
    """The keywords of transition_problem that BuildSettings fixes."""

    n_intervals: int
    substeps: int
    solver: SolverName
    acceleration_reserve: float
    stroke_reserve: float


def build(params: ModelParams, amplitude_rad: float, *,
          grid: DeviationGrid | None = None, settings: BuildSettings | None = None,
          progress: Callable[[int, int], None] | None = None,
          compiled: bool = True) -> AmplitudeTable:
    """Build one amplitude's table; raise TableBuildError naming any entry that fails.

    compiled solves with the RK4 stage compiled to C from the disk cache of
    `sbj_model.compiled_code` (about five times faster; same solutions within solver
    tolerance); False is the SX build, the route before the cache (`--uncompiled`).
    """
    grid = grid or DeviationGrid.uniform()
    settings = settings or BuildSettings()
    started = time.perf_counter()
    options: _ProblemOptions = {
        'n_intervals': settings.n_intervals, 'substeps': settings.substeps,
        'solver': settings.solver, 'acceleration_reserve': settings.acceleration_reserve,
        'stroke_reserve': settings.stroke_reserve}
    exact_problem = transition_problem(params, amplitude_rad, relaxed=False,
                                       compiled=compiled, **options)
    relaxed_problem = transition_problem(params, amplitude_rad, relaxed=True,
                                         compiled=compiled, **options)
    constants = juggling_constants(params, amplitude_rad)
    nominal = exact_problem.solve(constants.state_after_left_strike)
    if not nominal.success:
        raise TableBuildError(
            f'amplitude {math.degrees(amplitude_rad):g} deg: the nominal problem (22) did not '
            f'solve ({nominal.return_status})')
    na, nb = grid.shape
    n = settings.n_intervals
    t = np.zeros((na, nb, n + 1))
    states = np.zeros((na, nb, n + 1, 4))
    controls = np.zeros((na, nb, n))
    relaxed = np.zeros((na, nb), dtype=bool)
    final_error = np.zeros((na, nb, 2))
    start_error = np.zeros((na, nb, 2))
    cost = np.zeros((na, nb))
    status = np.full((na, nb), '', dtype='U32')
    solve_time = np.zeros((na, nb))
    bound = params.u_max**2 * constants.transition_duration
    failures: list[str] = []
    # Sweep in a serpentine so each solve is warm-started from its grid neighbour.
    order = [(a, b if a % 2 == 0 else nb - 1 - b) for a in range(na) for b in range(nb)]
    warm_exact = nominal.warm_start
    warm_relaxed = None
    previous_proven_relaxed = False
    for done, (a, b) in enumerate(order, start=1):
        impact_state = constants.impact_state_left + np.array(
            [grid.delta_phi[a], grid.delta_phi_dot[b], 0.0, 0.0])
        start = state_after_strike(params, impact_state)
        entry_started = time.perf_counter()
        chosen, is_relaxed, why = _solve_entry(
            exact_problem, relaxed_problem, start, warm_exact, warm_relaxed, bound,
            settings.quick_iterations, relaxed_first=previous_proven_relaxed)
        elapsed = time.perf_counter() - entry_started
        previous_proven_relaxed = (chosen is not None and is_relaxed
                                   and weighted_error(chosen.final_error) > bound)
        if chosen is None:
            failures.append(f'({a}, {b}): {why}')
        else:
            if is_relaxed:
                warm_relaxed = chosen.warm_start
            else:
                warm_exact = chosen.warm_start
            t[a, b] = chosen.t
            states[a, b] = chosen.states
            controls[a, b] = chosen.controls
            relaxed[a, b] = is_relaxed
            final_error[a, b] = chosen.final_error
            cost[a, b] = chosen.cost
            status[a, b] = chosen.return_status[:32]
        start_error[a, b] = start[:2] - constants.state_after_left_strike[:2]
        solve_time[a, b] = elapsed
        if progress is not None:
            progress(done, na * nb)
    if failures:
        raise TableBuildError(
            f'amplitude {math.degrees(amplitude_rad):g} deg: neither (22) nor (27) solved at '
            f'grid indices (a, b) {", ".join(failures)}')
    return AmplitudeTable(
        amplitude=float(amplitude_rad), params_hash=params_hash(params), grid=grid,
        settings=settings.as_dict(), t=t, states=states, controls=controls, relaxed=relaxed,
        final_error=final_error, start_error=start_error, cost=cost, status=status,
        solve_time_s=solve_time, nominal_t=nominal.t.copy(),
        nominal_states=nominal.states.copy(), nominal_controls=nominal.controls.copy(),
        build_time_s=time.perf_counter() - started)


@dataclasses.dataclass(frozen=True)
class TableSummary:
    """Per-amplitude figures of a build, as the CLI's summary table prints them."""

    amplitude_deg: float
    exact: int
    relaxed: int
    worst_final_error_deg: float
    worst_final_error_deg_s: float
    max_abs_u: float
    z_p_min: float
    z_p_max: float
    median_entry_s: float
    seconds: float

    @classmethod
    def of(cls, table: AmplitudeTable) -> TableSummary:
        """Summarise one table."""
        z = table.states[..., 2]
        return cls(
            amplitude_deg=math.degrees(table.amplitude),
            exact=int(np.count_nonzero(~table.relaxed)),
            relaxed=int(np.count_nonzero(table.relaxed)),
            worst_final_error_deg=math.degrees(_max_abs(table.final_error[..., 0])),
            worst_final_error_deg_s=math.degrees(_max_abs(table.final_error[..., 1])),
            max_abs_u=_max_abs(table.controls), z_p_min=float(z.min()), z_p_max=float(z.max()),
            median_entry_s=float(np.median(table.solve_time_s)), seconds=table.build_time_s)


def load_or_none(directory: Path, params: ModelParams, amplitude_rad: float,
                 settings: BuildSettings | None = None) -> tuple[AmplitudeTable | None, str]:
    """Return a folder's table for one amplitude, or None and why it cannot be used.

    With settings, a table built with other settings (N, solver, reserves) is refused too.
    """
    path = table_path(directory, amplitude_rad)
    if not path.exists():
        return None, f'{path}: missing'
    try:
        table = load(path, params)
    except TableFileError as err:
        return None, str(err)
    if abs(table.amplitude - amplitude_rad) >= SAME_AMPLITUDE_RAD:
        return None, (f'{path}: holds the table of {math.degrees(table.amplitude):g} deg, not '
                      f'{math.degrees(amplitude_rad):g} deg as its name says (copied under '
                      'another name?); delete it and rebuild it with: ros2 run sbj_planner '
                      f'build_tables --amplitudes-deg {math.degrees(amplitude_rad):g}')
    if settings is not None:
        wanted = settings.as_dict()
        built = {k: table.settings.get(k) for k in wanted}
        if built != wanted:
            return None, (f'{path}: built with settings {built}, wanted {wanted}; rebuild it '
                          'with: ros2 run sbj_planner build_tables')
    return table, ''
