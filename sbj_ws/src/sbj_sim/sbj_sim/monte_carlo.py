"""`ros2 run sbj_sim monte_carlo`: the offline closed loop over model error, Monte Carlo.

The controller plans with the nominal parameters and their tables; the "true" robot it runs
against has every varied parameter drawn uniformly within +-spread of its nominal value, each
independently (one common factor on every mass, inertia and the damping would leave phi''
unchanged: the equation of motion is homogeneous in them). By default the varied parameters are
the physical ones of the pendulum dynamics: l1, m1, lc1, I1, m2, d2, I2, m3, z0, I3 and c_d.
Not varied by default: g (known), c (the four-bar ratio: a kinematic ratio of the linkage,
which the tilt condition needs to 1 deg), the ball's restitution e_z (a property of the ball,
not of the robot; +-10 % of 0.70 reaches 0.63 and 0.77, near the 0.60 and 0.80 where no stable
orbit is left), the paddle's geometry and the driver's limits. `--vary` takes any other
selection, e.g. `--vary l1 m1 ... e_z`.

Run i draws its factors from SeedSequence(seed).spawn(runs)[i], so a run does not depend on
how many runs the study has nor on where it runs; every feedback mode sees the same drawn
robots (paired runs). Runs go to local processes (spawn) or to a Dask distributed cluster
(`--scheduler tcp://HOST:PORT`, whose Client is a concurrent.futures executor); a worker loads
the table once (a module-level cache keyed by path and content hash), so the table folder must
be visible at the same path on every worker. `--calibrate`: each robot first calibrates itself
and juggles with what it identified (sbj_sim.calibrated_study, docs/calibration.md).
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
import contextlib
import dataclasses
import difflib
import functools
import hashlib
import math
import multiprocessing
import os
from pathlib import Path
import sys
import threading
import time
from typing import Any

import numpy as np
from sbj_model import (
    DYNAMICS_FIELDS,
    FIELD_NAMES,
    ModelError,
    ModelParams,
    check_stroke,
    load_params,
    natural_period,
    params_hash,
    scaled,
)
from sbj_planner.errors import PlannerError
from sbj_planner.tables import (
    AmplitudeTable,
    BuildSettings,
    build,
    default_table_dir,
    load,
    load_or_none,
    table_path,
)
from tqdm import tqdm

from sbj_sim.ball import BallError
from sbj_sim.closed_loop import LoopConfig, TableSet, run
from sbj_sim.plant import PlantError
from sbj_sim.simulate import write_json_atomically

__all__ = [
    'DEFAULT_VARIED',
    'MAX_SPREAD',
    'ModeSummary',
    'MonteCarloError',
    'RunOutcome',
    'RunTask',
    'TableRef',
    'draw_factors',
    'influence',
    'main',
    'run_seeds',
    'simulate_run',
    'summarise',
    'true_params',
]

#: The physical parameters of the pendulum dynamics: masses, lengths, inertias, COM offsets
#: and damping (sbj_model.DYNAMICS_FIELDS without g and the four-bar ratio c).
DEFAULT_VARIED: tuple[str, ...] = tuple(n for n in DYNAMICS_FIELDS if n not in ('g', 'c'))
#: Spreads must lie in (0, MAX_SPREAD): beyond it lengths and masses approach zero.
MAX_SPREAD = 0.5
#: Final window over which the swing amplitude is measured [s] (a little over a period).
FINAL_WINDOW_S = 2.0
#: A run "holds" the amplitude when its final swing amplitude is within this of the target:
#: the half-width of the interval (23) in phi [deg].
HOLD_TOLERANCE_DEG = 0.5
#: Local worker processes unless --jobs says otherwise.
DEFAULT_JOBS = 2
#: How long a Dask client waits for the scheduler [s].
CONNECT_TIMEOUT_S = 10.0
_Z95 = 1.959963984540054
#: One run at a time in a process: CasADi's solvers (the closed loop's approach plan) and the
#: functions the lru caches share are not thread-safe. Two workers in one process
#: (LocalCluster(processes=False)) raised solver errors in some runs without it. Re-entrant:
#: a calibrated run (sbj_sim.calibrated_study) holds it over its calibration and its run.
RUN_LOCK = threading.RLock()


class MonteCarloError(Exception):
    """The study cannot run as asked; the message says what to change."""


# --------------------------------------------------------------------------------------------
# Draws


def run_seeds(seed: int, runs: int) -> list[np.random.SeedSequence]:
    """Return the seed sequence of each run: SeedSequence(seed).spawn(runs)."""
    return np.random.SeedSequence(seed).spawn(runs)


def draw_factors(seed: np.random.SeedSequence, names: Sequence[str], spread: float
                 ) -> dict[str, float]:
    """Return scale factors drawn uniformly in [1 - spread, 1 + spread), in FIELD_NAMES order."""
    ordered = [n for n in FIELD_NAMES if n in set(names)]
    draws = np.random.default_rng(seed).uniform(-spread, spread, size=len(ordered))
    return {name: 1.0 + float(d) for name, d in zip(ordered, draws, strict=True)}


def plant_seed(seed: np.random.SeedSequence) -> int:
    """Return the plant's noise seed of a run (independent of its parameter draws)."""
    return int(seed.generate_state(1)[0])


def true_params(nominal: ModelParams, factors: Mapping[str, float]) -> ModelParams:
    """Return the true robot's parameters, validated as a parameter file is.

    Raises:
        sbj_model.ParameterError: a scaled value or the stroke check fails.

    """
    params = scaled(nominal, **factors)
    check_stroke(params)
    return params


# --------------------------------------------------------------------------------------------
# One run (in a worker)


@dataclasses.dataclass(frozen=True)
class TableRef:
    """A table file as the study found it: path, content digest and amplitude [rad]."""

    path: str
    sha256: str
    amplitude_rad: float


@dataclasses.dataclass(frozen=True)
class RunTask:
    """Everything a worker needs for one run (picklable)."""

    run: int
    factors: tuple[tuple[str, float], ...]
    plant: ModelParams
    planning: ModelParams
    table: TableRef
    config: LoopConfig


@dataclasses.dataclass(frozen=True)
class RunOutcome:
    """One run's result (the report's per-run record); degrees where the name says so.

    `error` is set when the run raised (the other results are None then). `held`: no drop and
    the final swing amplitude within HOLD_TOLERANCE_DEG of the target. `half_period_error_ms`
    is (T_true - T_planned) / 2 at the amplitude, T the undamped period of sbj_model.
    """

    run: int
    feedback: str
    factors: dict[str, float]
    seed: int
    half_period_error_ms: float | None
    error: str | None = None
    dropped: bool | None = None
    drop_after_s: float | None = None
    held: bool | None = None
    final_amplitude_deg: float | None = None
    impacts: int | None = None
    ball_impacts: int | None = None
    delta_phi_mean_deg: float | None = None
    delta_phi_std_deg: float | None = None
    delta_phi_dot_mean_deg_s: float | None = None
    delta_phi_dot_std_deg_s: float | None = None
    max_abs_delta_phi_deg: float | None = None
    max_abs_delta_phi_dot_deg_s: float | None = None
    clamped_selections: int | None = None
    relaxed_entries_used: int | None = None
    paddle_clamps: int | None = None
    wall_s: float | None = None
    #: --calibrate: the robot's calibration (sbj_sim.calibrated_study); None without it
    calibration: dict[str, Any] | None = None

    @property
    def kept_up(self) -> bool:
        """Say whether the ball stayed up for the whole run (an error counts as a drop)."""
        return self.error is None and self.dropped is False

    def as_dict(self) -> dict[str, Any]:
        """Return the outcome as plain JSON-ready values."""
        return dataclasses.asdict(self)


@functools.lru_cache(maxsize=4)
def _table_set(ref: TableRef, planning: ModelParams) -> TableSet:
    """Return the tables of a study, loaded once per worker process."""
    path = Path(ref.path)
    try:
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as err:
        raise MonteCarloError(f'the worker cannot read the table {path}: {err.strerror}; on a '
                              'cluster the table folder must be shared at the same path '
                              '(--tables)') from err
    if digest != ref.sha256:
        raise MonteCarloError(f'the table {path} on the worker differs from the one the study '
                              "started with (rebuilt meanwhile, or another copy at that path "
                              "on the worker's machine); use one shared table folder")
    return TableSet({ref.amplitude_rad: load(path, planning)})


@functools.lru_cache(maxsize=256)
def _period(params: ModelParams, amplitude_rad: float) -> float:
    return natural_period(params, amplitude_rad)


def _half_period_error_ms(task: RunTask) -> float | None:
    amplitude = math.radians(task.config.amplitude_deg)
    try:
        return 500.0 * (_period(task.plant, amplitude) - _period(task.planning, amplitude))
    except ModelError:
        return None


def simulate_run(task: RunTask) -> RunOutcome:
    """Run one closed loop against a drawn robot and return its outcome.

    A run that raises one of the errors a controller can meet on a wrong model (no deviation,
    an infeasible plan, the plant's or the ball's errors) is an outcome with `error` set; any
    other exception is a bug and propagates.
    """
    with RUN_LOCK:
        return _simulate_run(task)


def _simulate_run(task: RunTask) -> RunOutcome:
    started = time.perf_counter()
    head: dict[str, Any] = {
        'run': task.run, 'feedback': task.config.feedback, 'factors': dict(task.factors),
        'seed': task.config.seed, 'half_period_error_ms': _half_period_error_ms(task)}
    tables = _table_set(task.table, task.planning)
    try:
        result = run(task.planning, task.plant, tables, task.config)
    except (ModelError, PlannerError, PlantError, BallError, RuntimeError, ValueError,
            ArithmeticError) as err:
        return RunOutcome(**head, error=f'{type(err).__name__}: {err}',
                          wall_s=time.perf_counter() - started)
    s = result.summary
    t = result.t
    tail = t >= t[-1] - FINAL_WINDOW_S
    final_amplitude = math.degrees(float(np.max(np.abs(result.states[tail, 0]))))
    dropped = bool(s['drops'])
    dphi = np.degrees([r.delta_phi for r in result.records])
    dphid = np.degrees([r.delta_phi_dot for r in result.records])
    return RunOutcome(
        **head, dropped=dropped,
        drop_after_s=None if s['drop_time'] is None
        else float(s['drop_time'] - s['first_impact_time']),
        held=not dropped and abs(final_amplitude - task.config.amplitude_deg)
        <= HOLD_TOLERANCE_DEG,
        final_amplitude_deg=final_amplitude, impacts=int(s['impacts']),
        ball_impacts=int(s['ball_impacts']),
        delta_phi_mean_deg=float(s['delta_phi_mean_deg']),
        delta_phi_std_deg=float(s['delta_phi_std_deg']),
        delta_phi_dot_mean_deg_s=float(s['delta_phi_dot_mean_deg_s']),
        delta_phi_dot_std_deg_s=float(s['delta_phi_dot_std_deg_s']),
        max_abs_delta_phi_deg=float(np.max(np.abs(dphi))) if dphi.size else None,
        max_abs_delta_phi_dot_deg_s=float(np.max(np.abs(dphid))) if dphid.size else None,
        clamped_selections=int(s['clamped_selections']),
        relaxed_entries_used=int(s['relaxed_entries_used']),
        paddle_clamps=int(s['paddle_clamps']['clamped']),
        wall_s=time.perf_counter() - started)


# --------------------------------------------------------------------------------------------
# Statistics


def wilson_interval(successes: int, n: int) -> tuple[float, float]:
    """Return the 95 % Wilson score interval of a binomial fraction."""
    if n == 0:
        return (math.nan, math.nan)
    p = successes / n
    denominator = 1.0 + _Z95**2 / n
    centre = (p + _Z95**2 / (2 * n)) / denominator
    half = _Z95 * math.sqrt(p * (1 - p) / n + _Z95**2 / (4 * n * n)) / denominator
    return (0.0 if successes == 0 else centre - half, 1.0 if successes == n else centre + half)


def _quantiles(values: Sequence[float]) -> dict[str, float | None]:
    if not values:
        return {'median': None, 'p95': None, 'max': None}
    a = np.asarray(values, dtype=float)
    return {'median': float(np.median(a)), 'p95': float(np.percentile(a, 95)),
            'max': float(np.max(a))}


@dataclasses.dataclass(frozen=True)
class ModeSummary:
    """One feedback mode's figures over the study; fractions are of all runs."""

    feedback: str
    runs: int
    errors: int
    kept_up: int
    kept_up_ci: tuple[float, float]
    held: int
    held_ci: tuple[float, float]
    delta_phi_std_deg: dict[str, float | None]
    delta_phi_dot_std_deg_s: dict[str, float | None]
    delta_phi_dot_std_deg_s_held: dict[str, float | None]
    median_drop_after_s: float | None

    def as_dict(self) -> dict[str, Any]:
        """Return the summary as plain JSON-ready values."""
        return dataclasses.asdict(self)


def summarise(outcomes: Sequence[RunOutcome], feedback: str) -> ModeSummary:
    """Return the figures of one feedback mode."""
    mine = [o for o in outcomes if o.feedback == feedback]
    ran = [o for o in mine if o.error is None]
    kept = sum(o.kept_up for o in mine)
    held = sum(bool(o.held) for o in ran)
    drops = [o.drop_after_s for o in ran if o.drop_after_s is not None]
    return ModeSummary(
        feedback=feedback, runs=len(mine), errors=len(mine) - len(ran), kept_up=kept,
        kept_up_ci=wilson_interval(kept, len(mine)), held=held,
        held_ci=wilson_interval(held, len(mine)),
        delta_phi_std_deg=_quantiles([o.delta_phi_std_deg for o in ran
                                      if o.delta_phi_std_deg is not None]),
        delta_phi_dot_std_deg_s=_quantiles([o.delta_phi_dot_std_deg_s for o in ran
                                            if o.delta_phi_dot_std_deg_s is not None]),
        delta_phi_dot_std_deg_s_held=_quantiles([o.delta_phi_dot_std_deg_s for o in ran
                                                 if o.held and o.delta_phi_dot_std_deg_s
                                                 is not None]),
        median_drop_after_s=float(np.median(drops)) if drops else None)


def _rank_correlation(x: Sequence[float], y: Sequence[float]) -> float | None:
    """Return Spearman's rho (average ranks for ties), None if either side is constant."""
    from scipy.stats import rankdata

    if len(x) < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    return float(np.corrcoef(rankdata(x), rankdata(y))[0, 1])


HALF_PERIOD = 'half_period_error_ms'


def influence(outcomes: Sequence[RunOutcome], feedback: str, names: Sequence[str]
              ) -> dict[str, dict[str, float | None]]:
    """Return Spearman's rho of each |factor - 1| (and |half-period error|) with the outcomes.

    The failures come from a mismatch in either direction, so the size of a deviation is
    correlated, not its sign. Outcomes: 'drop' (an error counts), 'not_held' and the std of
    delta_phi_dot (runs without error).
    """
    mine = [o for o in outcomes if o.feedback == feedback]
    rows: dict[str, dict[str, float | None]] = {}
    for name in [*names, HALF_PERIOD]:

        def size(o: RunOutcome, name: str = name) -> float:
            if name == HALF_PERIOD:
                return math.nan if o.half_period_error_ms is None \
                    else abs(o.half_period_error_ms)
            return abs(o.factors[name] - 1.0)

        usable = [o for o in mine if math.isfinite(size(o))]
        ran = [o for o in usable if o.error is None]
        rows[name] = {
            'drop': _rank_correlation([size(o) for o in usable],
                                      [float(not o.kept_up) for o in usable]),
            'not_held': _rank_correlation([size(o) for o in usable],
                                          [float(not o.held) for o in usable]),
            'std_delta_phi_dot': _rank_correlation(
                [size(o) for o in ran], [float(o.delta_phi_dot_std_deg_s or 0.0) for o in ran]),
        }
    return rows


def most_influential(table: Mapping[str, Mapping[str, Mapping[str, float | None]]],
                     names: Sequence[str], count: int = 2) -> list[str]:
    """Return the varied parameters with the largest |rho| with failing, over all modes."""
    def score(name: str) -> float:
        values = [abs(v) for rows in table.values() for key in ('not_held', 'drop')
                  if (v := rows[name][key]) is not None]
        return max(values, default=0.0)

    return sorted(names, key=score, reverse=True)[:count]


def period_sensitivity(params: ModelParams, amplitude_rad: float, names: Sequence[str],
                       step: float = 0.01) -> dict[str, float | None]:
    """Return d(T/2) for +1 % of each parameter [ms] (central difference over +-step).

    None where the model has no swing at a changed value.
    """
    out: dict[str, float | None] = {}
    for name in names:
        try:
            up = natural_period(scaled(params, **{name: 1.0 + step}), amplitude_rad)
            down = natural_period(scaled(params, **{name: 1.0 - step}), amplitude_rad)
        except ModelError:
            out[name] = None
            continue
        out[name] = 500.0 * (up - down) / (2.0 * step) * 0.01
    return out


# --------------------------------------------------------------------------------------------
# Output


def _fmt(value: float | None, digits: int = 3) -> str:
    return '-' if value is None else f'{value:.{digits}f}'


def format_summary(rows: Sequence[ModeSummary]) -> str:
    """Return the summary table the CLI prints."""
    lines = [f'{"feedback":<13} {"runs":>4} {"errors":>6} {"ball kept up":>14} '
             f'{"95 % CI":>13} {"held amplitude":>16} {"95 % CI":>13}  '
             f'{"std dphi deg med/p95/max":>26}  {"std dphid deg/s med/p95/max":>29}  '
             f'{"drop after s":>12}']
    for r in rows:
        def pct(k: int, n: int = r.runs) -> str:
            return f'{k} ({100 * k / n:.1f} %)' if n else '-'

        def ci(bounds: tuple[float, float]) -> str:
            return f'[{100 * bounds[0]:.1f}, {100 * bounds[1]:.1f}]'

        def q(d: dict[str, float | None]) -> str:
            return '/'.join(_fmt(d[k]) for k in ('median', 'p95', 'max'))

        lines.append(
            f'{r.feedback:<13} {r.runs:4d} {r.errors:6d} {pct(r.kept_up):>14} '
            f'{ci(r.kept_up_ci):>13} {pct(r.held):>16} {ci(r.held_ci):>13}  '
            f'{q(r.delta_phi_std_deg):>26}  {q(r.delta_phi_dot_std_deg_s):>29}  '
            f'{_fmt(r.median_drop_after_s, 1):>12}')
    return '\n'.join(lines)


def format_influence(table: Mapping[str, Mapping[str, Mapping[str, float | None]]],
                     sensitivity: Mapping[str, float | None]) -> str:
    """Return the rank correlations and period sensitivities, most influential first."""
    modes = list(table)
    names = list(next(iter(table.values()))) if table else []
    order = sorted(names, key=lambda n: max(
        (abs(v) for m in modes for k in ('not_held', 'drop')
         if (v := table[m][n][k]) is not None), default=0.0), reverse=True)
    head = ' '.join(f'{m[:12] + " " + k:>24}' for m in modes
                    for k in ('drop', 'not_held', 'std_dphid'))
    lines = [f'{"rho with |deviation|":<22} {head} {"dT/2 per +1 % ms":>17}']
    for name in order:
        cells = ' '.join(f'{_fmt(table[m][name][k], 2):>24}' for m in modes
                         for k in ('drop', 'not_held', 'std_delta_phi_dot'))
        lines.append(f'{name:<22} {cells} {_fmt(sensitivity.get(name), 2):>17}')
    return '\n'.join(lines)


def _json_ready(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_ready(v) for v in value]
    return value


def plot_study(outcomes: Sequence[RunOutcome], modes: Sequence[str],
               summaries: Sequence[ModeSummary], top: Sequence[str], spread: float,
               path: Path, title: str) -> None:
    """Write the study's figure: CDFs, outcome fractions, outcomes over the top parameters."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    colours = {'held': 'tab:green', 'kept up, amplitude lost': 'tab:orange',
               'dropped': 'tab:red', 'error': 'black'}

    def category(o: RunOutcome) -> str:
        if o.error is not None:
            return 'error'
        if o.dropped:
            return 'dropped'
        return 'held' if o.held else 'kept up, amplitude lost'

    n_modes = len(modes)
    fig, axes = plt.subplots(2, max(3, n_modes), figsize=(5.0 * max(3, n_modes), 9.0),
                             squeeze=False)
    for column, (key, label) in enumerate((
            ('delta_phi_dot_std_deg_s', r'per-run std of $\Delta\dot\varphi$ [deg/s]'),
            ('delta_phi_std_deg', r'per-run std of $\Delta\varphi$ [deg]'))):
        ax = axes[0][column]
        for mode in modes:
            values = np.sort([getattr(o, key) for o in outcomes
                              if o.feedback == mode and o.error is None])
            if values.size:
                ax.step(values, np.arange(1, values.size + 1) / values.size, where='post',
                        label=mode)
        ax.set_xscale('log')
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel(label)
        ax.set_ylabel('fraction of runs')
        ax.grid(True, which='both', alpha=0.3)
        ax.legend()
    ax = axes[0][2]
    x = np.arange(len(summaries))
    for offset, (attr, ci_attr, label) in zip(
            (-0.2, 0.2), (('kept_up', 'kept_up_ci', 'ball kept up (no drop)'),
                          ('held', 'held_ci', f'held amplitude (+-{HOLD_TOLERANCE_DEG} deg)')),
            strict=True):
        fractions = np.array([getattr(s, attr) / s.runs for s in summaries])
        bounds = np.array([getattr(s, ci_attr) for s in summaries])
        ax.bar(x + offset, fractions, width=0.38, label=label,
               yerr=np.abs(bounds.T - fractions), capsize=4)
    ax.set_xticks(x, [s.feedback for s in summaries])
    ax.set_ylim(0, 1.3)
    ax.set_ylabel('fraction of runs (95 % Wilson interval)')
    ax.legend(loc='upper center', fontsize=8, ncols=2)
    for column in range(3, axes.shape[1]):
        axes[0][column].axis('off')
    for column, mode in enumerate(modes):
        ax = axes[1][column]
        mine = [o for o in outcomes if o.feedback == mode]
        for name, colour in colours.items():
            chosen = [o for o in mine if category(o) == name]
            if not chosen:
                continue
            if len(top) >= 2:
                xs = [100 * (o.factors[top[0]] - 1) for o in chosen]
                ys = [100 * (o.factors[top[1]] - 1) for o in chosen]
            else:
                xs = [100 * (o.factors[top[0]] - 1) for o in chosen]
                ys = [o.half_period_error_ms or math.nan for o in chosen]
            ax.scatter(xs, ys, s=14, c=colour, label=f'{name} ({len(chosen)})')
        # Monospace: I1 and l1 look alike in the default font.
        ax.set_xlabel(f'{top[0]} deviation [%]', fontfamily='monospace')
        ax.set_ylabel(f'{top[1]} deviation [%]' if len(top) >= 2
                      else 'half-period error [ms]', fontfamily='monospace')
        ax.set_title(f'{mode}: outcome by drawn robot')
        ax.set_xlim(-100 * spread * 1.05, 100 * spread * 1.05)
        if len(top) >= 2:
            ax.set_ylim(-100 * spread * 1.05, 100 * spread * 1.3)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc='upper center', ncols=2)
    for column in range(n_modes, axes.shape[1] - 1):
        axes[1][column].axis('off')
    ax = axes[1][-1]
    if n_modes < axes.shape[1]:
        for mode, marker in zip(modes, 'o^sDv<>', strict=False):
            for name, colour in colours.items():
                ran = [o for o in outcomes if o.feedback == mode and category(o) == name
                       and o.error is None and o.half_period_error_ms is not None]
                if ran:
                    ax.scatter([o.half_period_error_ms for o in ran],
                               [o.final_amplitude_deg for o in ran], s=14, c=colour,
                               marker=marker, alpha=0.6, label=f'{mode}: {name}')
        ax.set_xlabel('half-period error of the true robot, (T_true - T_plan) / 2 [ms]')
        ax.set_ylabel(f'final swing amplitude (last {FINAL_WINDOW_S:g} s) [deg]')
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------------------------
# Executors and tables


@contextlib.contextmanager
def open_executor(jobs: int, scheduler: str | None) -> Iterator[tuple[Executor, str]]:
    """Yield an executor and its description: local spawned processes, or a Dask cluster."""
    if scheduler is None:
        # Fresh interpreters: casadi objects and the parent's threads never cross a fork.
        pool = ProcessPoolExecutor(max_workers=jobs,
                                   mp_context=multiprocessing.get_context('spawn'))
        try:
            yield pool, f'{jobs} local processes (spawn)'
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return
    try:
        from distributed import Client
    except ImportError as err:
        raise MonteCarloError('--scheduler needs dask.distributed (pip install distributed)'
                              ) from err
    try:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)  # type: ignore[no-untyped-call]  # distributed is untyped
    except (OSError, TimeoutError, ValueError, TypeError) as err:
        raise MonteCarloError(f'cannot connect to the Dask scheduler at {scheduler}: {err}'
                              ) from err
    try:
        threads = client.nthreads()  # type: ignore[no-untyped-call]
        if not threads:
            print(f'monte_carlo: the cluster at {scheduler} has no workers yet; the runs wait '
                  'for one', file=sys.stderr)
        processes = len({(address.rsplit(':', 1)[0], pid)
                         for address, pid in client.run(os.getpid).items()})
        description = (f'Dask cluster at {scheduler} ({len(threads)} workers, '
                       f'{sum(threads.values())} threads, {processes} processes)')
        if sum(threads.values()) > processes:
            print(f'monte_carlo: {description}: runs in one process take turns (CasADi is not '
                  'thread-safe); start workers with one thread each (dask worker --nthreads 1 '
                  '--nworkers N) to run them in parallel', file=sys.stderr)
        executor = client.get_executor()  # type: ignore[no-untyped-call]
        try:
            yield executor, description
        finally:
            executor.shutdown(wait=False)
    finally:
        client.close()  # type: ignore[no-untyped-call]


def ensure_table(directory: Path, planning: ModelParams, amplitude_rad: float
                 ) -> tuple[AmplitudeTable, Path, str]:
    """Return the table of an amplitude, building and saving it if missing or unusable.

    Returns the table, its path and what was done ('loaded' or 'built: <why>').
    """
    settings = BuildSettings()
    table, why = load_or_none(directory, planning, amplitude_rad, settings)
    path = table_path(directory, amplitude_rad)
    if table is not None:
        return table, path, 'loaded'
    print(f'monte_carlo: building the {math.degrees(amplitude_rad):g} deg table ({why})',
          file=sys.stderr)
    try:
        table = build(planning, amplitude_rad, settings=settings)
    except (PlannerError, ModelError) as err:
        raise MonteCarloError(f'cannot build the table for {math.degrees(amplitude_rad):g} '
                              f'deg: {err}') from err
    try:
        table.save(path)
    except OSError as err:
        raise MonteCarloError(f'cannot write the table {path}: {err.strerror}; give a '
                              'writable folder with --tables') from err
    return table, path, f'built ({why})'


# --------------------------------------------------------------------------------------------
# Command line


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """Parse the command line; reject values the study cannot use."""
    parser = argparse.ArgumentParser(prog='ros2 run sbj_sim monte_carlo',
                                     description=__doc__.split('\n\n')[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument('--runs', type=int, default=200, help='drawn robots per mode')
    parser.add_argument('--duration-s', type=float, default=60.0,
                        help='simulated time after the first nominal impact [s]')
    parser.add_argument('--amplitude-deg', type=float, default=20.0,
                        help='juggling amplitude [deg]')
    parser.add_argument('--spread', type=float, default=0.10,
                        help='relative half-width of the uniform draws, in (0, 0.5)')
    parser.add_argument('--feedback', nargs='+', default=['nearest', 'interpolated'],
                        metavar='MODE', help='feedback modes (any closed_loop.LoopConfig takes)')
    parser.add_argument('--seed', type=int, default=0, help='study seed (>= 0)')
    parser.add_argument('--vary', nargs='+', default=list(DEFAULT_VARIED), metavar='NAME',
                        help='parameters of the true robot to draw')
    where = parser.add_mutually_exclusive_group()
    # default None: argparse cannot tell an explicit '--jobs 2' from its default otherwise.
    where.add_argument('--jobs', type=int, default=None,
                       help=f'local worker processes (default {DEFAULT_JOBS})')
    where.add_argument('--scheduler', default=None, metavar='tcp://HOST:PORT',
                       help='run on a Dask distributed cluster instead of local processes')
    parser.add_argument('--params', type=Path, default=None,
                        help="the controller's (nominal) parameter file; default the "
                        'nominal file')
    parser.add_argument('--tables', type=Path, default=None,
                        help='table folder (default: the user cache folder of the parameters); '
                        'a missing table is built there')
    parser.add_argument('--bias-gain', type=float, default=0.0,
                        help='integral action on the deviation (0: the paper\'s feedback)')
    parser.add_argument('--encoder-noise-deg', type=float, default=0.0,
                        help='pendulum encoder noise of the true robot, 1 sigma [deg]')
    parser.add_argument('--calibrate', action='store_true',
                        help='each robot first calibrates itself (swing-up, free swings, '
                        'identification, its own table), then juggles with the identified '
                        'parameters (sbj_sim.calibrated_study)')
    parser.add_argument('--calibration-out', type=Path, default=None, metavar='DIR',
                        help='--calibrate: keep each robot\'s identified parameter file and '
                        'report here (default: a temporary folder per robot)')
    parser.add_argument('--report', type=Path, default=None, help='write a JSON report here')
    parser.add_argument('--plot', type=Path, default=None, help='write a figure (PNG) here')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error(f'--runs must be at least 1, got {args.runs}')
    if args.jobs is None:
        args.jobs = DEFAULT_JOBS
    if args.calibration_out is not None and not args.calibrate:
        parser.error('--calibration-out needs --calibrate')
    if args.jobs < 1:
        parser.error(f'--jobs must be at least 1, got {args.jobs}')
    if args.seed < 0:
        parser.error(f'--seed must be >= 0 (a numpy SeedSequence entropy), got {args.seed}')
    if not (math.isfinite(args.spread) and 0.0 < args.spread < MAX_SPREAD):
        parser.error(f'--spread must lie in (0, {MAX_SPREAD}) (a relative half-width: 0.10 '
                     f'draws within +-10 %), got {args.spread}')
    if not (math.isfinite(args.amplitude_deg) and 0.0 < args.amplitude_deg < 90.0):
        parser.error(f'--amplitude-deg must lie in (0, 90) deg, got {args.amplitude_deg}')
    if not (math.isfinite(args.encoder_noise_deg) and args.encoder_noise_deg >= 0.0):
        parser.error(f'--encoder-noise-deg must be finite and >= 0, got '
                     f'{args.encoder_noise_deg}')
    if not (math.isfinite(args.bias_gain) and args.bias_gain >= 0.0):
        parser.error(f'--bias-gain must be finite and >= 0, got {args.bias_gain}')
    seen: set[str] = set()
    for mode in args.feedback:
        if mode in seen:
            parser.error(f'--feedback {mode!r} is given twice')
        seen.add(mode)
        try:
            LoopConfig(feedback=mode, duration_s=args.duration_s,
                       amplitude_deg=args.amplitude_deg)
        except ValueError as err:
            parser.error(f'--feedback {mode!r} / --duration-s {args.duration_s}: {err}')
    for name in args.vary:
        if name not in FIELD_NAMES:
            close = difflib.get_close_matches(name, FIELD_NAMES, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ''
            parser.error(f"--vary: unknown parameter '{name}'{hint}; the parameters are "
                         f'{", ".join(FIELD_NAMES)}')
    if len(set(args.vary)) != len(args.vary):
        parser.error(f'--vary names a parameter twice: {" ".join(args.vary)}')
    for option, path in (('--report', args.report), ('--plot', args.plot)):
        if path is not None and not path.parent.resolve().is_dir():
            parser.error(f'{option} {path}: the folder {path.parent} does not exist')
    return args


def _draw_all(args: argparse.Namespace, planning: ModelParams
              ) -> list[tuple[dict[str, float], ModelParams, int]]:
    """Return (factors, true parameters, plant seed) of every run; raise on an invalid draw."""
    draws = []
    for i, seed in enumerate(run_seeds(args.seed, args.runs)):
        factors = draw_factors(seed, args.vary, args.spread)
        try:
            params = true_params(planning, factors)
        except ModelError as err:
            raise MonteCarloError(
                f'run {i} drew an invalid robot ({err}); every draw is simulated as drawn, so '
                'narrow --spread or leave that parameter out of --vary') from err
        draws.append((factors, params, plant_seed(seed)))
    return draws


def _study(args: argparse.Namespace, argv: Sequence[str]) -> int:
    started = time.perf_counter()
    try:
        planning = load_params(args.params)
    except (ModelError, OSError) as err:
        raise MonteCarloError(str(err)) from err
    if args.plot is not None:
        try:
            import matplotlib  # noqa: F401
        except ImportError as err:
            raise MonteCarloError('--plot needs matplotlib') from err
    draws = _draw_all(args, planning)
    names = [n for n in FIELD_NAMES if n in args.vary]
    amplitude = math.radians(args.amplitude_deg)
    directory = args.tables or default_table_dir(planning)
    table, path, how = ensure_table(directory, planning, amplitude)
    ref = TableRef(str(path.resolve()), hashlib.sha256(path.read_bytes()).hexdigest(),
                   table.amplitude)
    na, nb = table.grid.shape
    print(f'monte_carlo: {args.runs} runs x {len(args.feedback)} modes '
          f'({", ".join(args.feedback)}), {args.duration_s:g} s at {args.amplitude_deg:g} deg, '
          f'+-{100 * args.spread:g} % on {", ".join(names)}; '
          f'table {path} ({how}, grid {na}x{nb})')
    tasks = [RunTask(run=i, factors=tuple(factors.items()), plant=params, planning=planning,
                     table=ref, config=LoopConfig(
                         amplitude_deg=args.amplitude_deg, duration_s=args.duration_s,
                         feedback=mode, seed=seed, encoder_noise_deg=args.encoder_noise_deg,
                         bias_gain=args.bias_gain))
             for mode in args.feedback for i, (factors, params, seed) in enumerate(draws)]
    worker: Any = simulate_run
    jobs: list[Any] = list(tasks)
    if args.calibrate:
        from sbj_sim.calibrated_study import CalibratedRunTask, simulate_calibrated_run

        worker = simulate_calibrated_run
        out = None if args.calibration_out is None else str(args.calibration_out.resolve())
        jobs = [CalibratedRunTask(task, out_dir=out) for task in tasks]
        print('monte_carlo: --calibrate: every robot calibrates first (its table from the '
              'cache of its identified parameters, or built there)')
    outcomes: list[RunOutcome] = []
    sensitivity = period_sensitivity(planning, amplitude, names)
    with open_executor(args.jobs, args.scheduler) as (executor, description):
        print(f'monte_carlo: on {description}', flush=True)
        bar = tqdm(total=len(tasks), unit='run', disable=args.quiet, file=sys.stderr)
        sim_started = time.perf_counter()
        futures: dict[Future[RunOutcome], RunTask] = {
            executor.submit(worker, job): task for job, task in zip(jobs, tasks, strict=True)}
        try:
            for future in as_completed(futures):
                try:
                    outcome = future.result()
                except MonteCarloError:
                    raise
                except Exception as err:
                    task = futures[future]
                    raise MonteCarloError(
                        f'run {task.run} ({task.config.feedback}) failed in the worker: '
                        f'{type(err).__name__}: {err}') from err
                outcomes.append(outcome)
                bar.update(1)
                bar.set_postfix_str(f'dropped {sum(not o.kept_up for o in outcomes)}, '
                                    f'not held {sum(not o.held for o in outcomes)}')
        finally:
            bar.close()
            for future in futures:
                future.cancel()
        sim_wall = time.perf_counter() - sim_started
    outcomes.sort(key=lambda o: (args.feedback.index(o.feedback), o.run))
    summaries = [summarise(outcomes, mode) for mode in args.feedback]
    table_influence = {mode: influence(outcomes, mode, names) for mode in args.feedback}
    top = most_influential(table_influence, names)
    wall = time.perf_counter() - started
    print(format_summary(summaries))
    print(format_influence(table_influence, sensitivity))
    calibration = None
    if args.calibrate:
        from sbj_sim.calibrated_study import format_calibration, summarise_calibration

        calibration = summarise_calibration(outcomes)
        print(format_calibration(calibration))
    print(f'monte_carlo: {len(outcomes)} runs in {sim_wall:.1f} s on {description} '
          f'({wall:.1f} s wall in all)')
    if args.report is not None:
        report = {
            'command': ' '.join(['ros2 run sbj_sim monte_carlo', *argv]),
            'study': {
                'runs': args.runs, 'duration_s': args.duration_s,
                'amplitude_deg': args.amplitude_deg, 'spread': args.spread,
                'distribution': 'uniform in [1 - spread, 1 + spread), independent',
                'feedback': list(args.feedback), 'seed': args.seed, 'varied': names,
                'bias_gain': args.bias_gain, 'encoder_noise_deg': args.encoder_noise_deg,
                'calibrate': args.calibrate,
                'hold_tolerance_deg': HOLD_TOLERANCE_DEG, 'final_window_s': FINAL_WINDOW_S,
                'planning_params': planning.as_dict(), 'params_hash': params_hash(planning),
                'table': {'path': str(path), 'sha256': ref.sha256, 'how': how,
                          'grid': [na, nb], 'settings': table.settings},
                'executor': description},
            'wall_s': wall, 'simulation_wall_s': sim_wall,
            'summary': [s.as_dict() for s in summaries],
            'calibration': calibration,
            'influence': table_influence, 'most_influential': top,
            'half_period_sensitivity_ms_per_percent': sensitivity,
            'runs': [o.as_dict() for o in outcomes],
        }
        write_json_atomically(args.report, _json_ready(report))
        print(f'monte_carlo: report {args.report}')
    if args.plot is not None:
        plot_study(outcomes, args.feedback, summaries, top, args.spread, args.plot,
                   f'{args.runs} robots, +-{100 * args.spread:g} % on {len(names)} parameters, '
                   f'{args.duration_s:g} s at {args.amplitude_deg:g} deg (seed {args.seed})')
        print(f'monte_carlo: plot {args.plot}')
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study; print the summary; return 0, or 1 with the reason on stderr."""
    given = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(given)
    try:
        return _study(args, given)
    except MonteCarloError as err:
        print(f'monte_carlo: {err}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('monte_carlo: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
