"""Self-calibration: swing up, free swings, identification, checks, parameter file, tables.

The procedure every calibrating caller runs (the Monte Carlo study offline; the graph's
calibration later), in phases that each can fail with a named reason:

1. `swing_up`: the paddle alone swings the pendulum up to the release amplitude
   (`sbj_planner.calibration_motion.CalibrationMotion`, the commander's swing-up);
2. `holds`: the paddle is held still at the identifiability analysis' stroke positions, moved
   between them within the limiter's limits; the encoder samples of each hold are kept;
3. `identify`: `sbj_analysis.identify.identify_segments` (what `ros2 run sbj_analysis identify`
   runs on bags) fits the identifiable combinations; a fit that does not converge fails;
4. `check`: each of the 11 physical parameters must lie within `range_fraction` of the seed
   (see `check_parameters`), and the file must load as a parameter file;
5. `write`: the identified parameter file and its identification report, each atomically;
6. `tables`: the tables of the amplitudes for the identified parameters, from the table cache
   (keyed by the parameters' hash) or built there (progress callback).

Phases 1-2 need a robot: `record_free_swings` simulates them on the plant (a true robot with
its encoder noise); `calibrate_from_recording` runs phases 3-6 on any recording (the graph's
samples too). `calibrate_simulated` runs all of them. The result says which phase failed and
why; nothing the caller holds is changed (a failed calibration writes no parameter file and
builds no tables), so the caller keeps its old tables.

Imports: sbj_analysis's identification is imported lazily (only where a calibration runs).
"""

from __future__ import annotations

from collections.abc import Callable
import dataclasses
import enum
import json
import math
from pathlib import Path
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray
from sbj_model import ModelError, ModelParams, load_params, params_hash, save_params
from sbj_model.trajectory import PaddleTrajectory
from sbj_planner.calibration_motion import (
    CalibrationMotion,
    CalibrationMotionConfig,
    HoldWindow,
    NoSwingError,
)
from sbj_planner.cycle import PaddlePlan
from sbj_planner.deviation import StateSample
from sbj_planner.errors import PlannerError
from sbj_planner.table_store import AmplitudeTable, DeviationGrid, TableSet
from sbj_planner.tables import BuildSettings, build, default_table_dir, load_or_none, table_path

from sbj_sim.plant import Plant, PlantConfig, PlantError, SensorConfig
from sbj_sim.simulate import write_json_atomically

__all__ = [
    'PHASES',
    'PHYSICAL_PARAMETERS',
    'CalibrationConfig',
    'CalibrationError',
    'CalibrationFailure',
    'CalibrationResult',
    'FreeSwings',
    'PhaseTime',
    'calibrate_from_recording',
    'calibrate_simulated',
    'check_parameters',
    'parameter_errors',
    'record_free_swings',
]

FloatArray = NDArray[np.float64]

#: The phases, in order.
PHASES: tuple[str, ...] = ('swing_up', 'holds', 'identify', 'check', 'write', 'tables')
#: The parameters identification changes (g and the four-bar ratio c stay).
PHYSICAL_PARAMETERS: tuple[str, ...] = ('l1', 'm1', 'lc1', 'I1', 'm2', 'd2', 'I2', 'm3', 'z0',
                                        'I3', 'c_d')
#: Default physical range: each parameter within +-30 % of the seed. The seed is the CAD file,
#: trusted to about 10 % (the identification prior's std); a value three of those away means
#: the swings are not of the robot the seed describes (a wrong seed file, an encoder or paddle
#: reading that is off, a loose part), and tables built on it would be wrong.
DEFAULT_RANGE_FRACTION = 0.30
#: Joint states reach identification at the graph's publish rate [Hz].
PUBLISH_RATE_HZ = 200.0


class CalibrationFailure(enum.Enum):
    """Why a calibration failed (the value is the name reports use)."""

    NO_SWING = 'no_swing'
    HOLDS_FAILED = 'holds_failed'
    IDENTIFICATION_FAILED = 'identification_failed'
    FIT_NOT_CONVERGED = 'fit_not_converged'
    PARAMETER_OUT_OF_RANGE = 'parameter_out_of_range'
    WRITE_FAILED = 'write_failed'
    TABLE_BUILD_FAILED = 'table_build_failed'


class CalibrationError(Exception):
    """A phase failed: `failure` names why, the message says what was wrong and what to do."""

    def __init__(self, failure: CalibrationFailure, detail: str) -> None:
        super().__init__(detail)
        self.failure = failure
        self.detail = detail


@dataclasses.dataclass(frozen=True)
class CalibrationConfig:
    """How to calibrate (SI units; degrees where the name says so).

    Attributes:
        motion: the swing-up and holds (positions, durations, release amplitude).
        amplitudes_deg: the amplitudes to build tables for.
        range_fraction: each physical parameter must lie within this of the seed.
        prior_std: identification's prior on each log-combination (None: no prior).
        max_iterations: the fit's Gauss-Newton iteration cap.
        start_deg: offline: the pendulum released at rest at this angle (a robot at rest
            is never exactly at 0; the swing-up pumps from the measured swing).
        encoder_noise_deg, seed: offline: the plant's encoder noise and noise seed.
        table_dir: where tables are cached; None: the user cache of the parameters' hash.
        table_grid: the tables' deviation grid; None: the default (7 x 7) of build_tables.

    """

    motion: CalibrationMotionConfig = dataclasses.field(default_factory=CalibrationMotionConfig)
    amplitudes_deg: tuple[float, ...] = (20.0,)
    range_fraction: float = DEFAULT_RANGE_FRACTION
    prior_std: float | None = 0.1
    max_iterations: int = 30
    start_deg: float = 2.0
    encoder_noise_deg: float = 0.0
    seed: int = 0
    table_dir: Path | None = None
    table_grid: DeviationGrid | None = None

    def __post_init__(self) -> None:
        if not self.amplitudes_deg:
            raise ValueError('CalibrationConfig.amplitudes_deg needs at least one amplitude')
        if not (math.isfinite(self.range_fraction) and 0.0 < self.range_fraction < 1.0):
            raise ValueError(f'CalibrationConfig.range_fraction = {self.range_fraction} must '
                             'lie in (0, 1)')
        if self.max_iterations < 1:
            raise ValueError('CalibrationConfig.max_iterations must be at least 1')


@dataclasses.dataclass(frozen=True)
class PhaseTime:
    """How long a phase took: wall time [s] and, for the motion phases, robot time [s]."""

    wall_s: float
    robot_s: float | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class FreeSwings:
    """The samples of the held stretches (what identification reads), and how they came.

    t [s], phi [rad], phi_dot [rad/s], z_p [m], z_p_dot [m/s] at PUBLISH_RATE_HZ, only inside
    the hold windows; windows: the holds; phases: swing_up and holds times.
    """

    t: FloatArray
    phi: FloatArray
    phi_dot: FloatArray
    z_p: FloatArray
    z_p_dot: FloatArray
    windows: tuple[HoldWindow, ...]
    phases: dict[str, PhaseTime]
    swing_up_amplitude_deg: float


@dataclasses.dataclass(frozen=True, eq=False)
class CalibrationResult:
    """Everything a caller needs: the outcome, and on success the parameters and tables.

    `failure` is None on success; then params, tables, params_file (and report_file) are set.
    `phases` has the time of every phase that ran; `failed_phase` names the one that failed.
    `identification` is the identification report (when identification ran).
    """

    failure: CalibrationFailure | None
    reason: str
    failed_phase: str | None
    phases: dict[str, PhaseTime]
    params: ModelParams | None = None
    tables: TableSet | None = None
    table_files: dict[float, Path] = dataclasses.field(default_factory=dict)
    params_file: Path | None = None
    report_file: Path | None = None
    identification: dict[str, Any] | None = None
    table_how: dict[float, str] = dataclasses.field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """Return whether every phase succeeded."""
        return self.failure is None

    def summary(self) -> dict[str, Any]:
        """Return the outcome as plain JSON-ready values (no tables)."""
        return {
            'ok': self.ok, 'failure': None if self.failure is None else self.failure.value,
            'failed_phase': self.failed_phase, 'reason': self.reason,
            'phases': {k: dataclasses.asdict(v) for k, v in self.phases.items()},
            'params_file': None if self.params_file is None else str(self.params_file),
            'report_file': None if self.report_file is None else str(self.report_file),
            'params_hash': None if self.params is None else params_hash(self.params),
            'tables': {f'{math.degrees(a):g}': {'path': str(p), 'how': self.table_how.get(a)}
                       for a, p in self.table_files.items()},
        }


# --------------------------------------------------------------------------------------------
# Phases 1-2 on the simulated plant


def _command(plant: Plant, plan: PaddlePlan) -> None:
    plant.command(PaddleTrajectory(plan.start, plan.t - plan.start, plan.z, plan.z_dot))


def record_free_swings(true_params: ModelParams, seed_params: ModelParams,
                       config: CalibrationConfig | None = None) -> FreeSwings:
    """Swing the simulated true robot up and record its free swings at the hold positions.

    The controller plans with seed_params (the robot's file before calibration) and sees the
    encoder samples (counts and noise) at the publish rate, as on the graph.

    Raises:
        NoSwingError: the swing-up failed (see CalibrationMotion).
        PlannerError: the holds could not be planned.

    """
    cfg = config or CalibrationConfig()
    motion = CalibrationMotion(seed_params, cfg.motion)
    plant_config = PlantConfig(seed=cfg.seed, sensors=SensorConfig(
        angle_noise_deg=cfg.encoder_noise_deg))
    z_start = motion.swing_up.z_hold
    plant = Plant(true_params, plant_config,
                  initial_state=[math.radians(cfg.start_deg), 0.0, z_start, 0.0])
    decimation = max(1, round(plant_config.physics_rate_hz / PUBLISH_RATE_HZ))
    period = decimation / plant_config.physics_rate_hz
    started = time.perf_counter()
    _command(plant, motion.start(plant.t, z_start))
    blocks = []
    count = 0
    swing_up_wall = math.nan
    holds_started = started
    while not motion.done:
        end_time = motion.end_time
        # While the holds run nothing is re-planned: advance to their end in one block.
        block = plant.advance(end_time + period if end_time is not None
                              else plant.t + period)
        m = block.measurements
        if end_time is not None:
            blocks.append(m)
        for i in range(len(m)):
            count += 1
            if (count - 1) % decimation:
                continue
            sample = StateSample(float(m.t[i]), float(m.phi[i]), float(m.phi_dot[i]))
            was_swinging = motion.windows == []
            plan = motion.update(sample, float(m.z_p[i]))
            if plan is not None:
                _command(plant, plan)
                if was_swinging and motion.windows:
                    swing_up_wall = time.perf_counter() - started
                    holds_started = time.perf_counter()
    holds_wall = time.perf_counter() - holds_started
    handover = motion.swing_up.handover
    assert handover is not None and motion.swing_up_done_at is not None
    t = np.concatenate([b.t for b in blocks])
    keep = np.zeros(t.size, dtype=bool)
    for w in motion.windows:
        keep |= (t >= w.t_start) & (t <= w.t_end)
    every = np.flatnonzero(keep)[::decimation]

    def column(name: str) -> FloatArray:
        return np.concatenate([getattr(b, name) for b in blocks])[every]

    assert motion.started_at is not None
    phases = {
        'swing_up': PhaseTime(swing_up_wall,
                              float(motion.swing_up_done_at - motion.started_at)),
        'holds': PhaseTime(holds_wall,
                           float(motion.windows[-1].t_end - motion.swing_up_done_at)),
    }
    return FreeSwings(t[every], column('phi'), column('phi_dot'), column('z_p'),
                      column('z_p_dot'), tuple(motion.windows), phases,
                      math.degrees(handover.amplitude))


# --------------------------------------------------------------------------------------------
# Phases 3-6 on any recording


def check_parameters(seed: ModelParams, identified: ModelParams,
                     range_fraction: float = DEFAULT_RANGE_FRACTION) -> list[str]:
    """Return one sentence per physical parameter outside seed * (1 +- range_fraction)."""
    problems = []
    for name in PHYSICAL_PARAMETERS:
        s, v = float(getattr(seed, name)), float(getattr(identified, name))
        if not (math.isfinite(v) and abs(v / s - 1.0) <= range_fraction):
            problems.append(f'{name} = {v:.6g} is {100 * (v / s - 1.0):+.1f} % from the seed '
                            f'{s:.6g} (allowed +-{100 * range_fraction:g} %)')
    return problems


def parameter_errors(true: ModelParams, identified: ModelParams) -> dict[str, Any]:
    """Return identified / true - 1 of every physical parameter and identifiable ratio."""
    from sbj_analysis.identification import RATIOS, combinations

    physical = {name: float(getattr(identified, name)) / float(getattr(true, name)) - 1.0
                for name in PHYSICAL_PARAMETERS}
    ct, ci = combinations(true.as_dict()), combinations(identified.as_dict())
    ratios = {}
    for name, (numerator, denominator, _) in RATIOS.items():
        vt = ct[numerator] / (ct[denominator] if denominator else 1.0)
        vi = ci[numerator] / (ci[denominator] if denominator else 1.0)
        ratios[name] = float(vi / vt - 1.0)
    return {'physical': physical, 'ratios': ratios}


def _identify(swings: FreeSwings, seed: ModelParams, cfg: CalibrationConfig
              ) -> tuple[ModelParams, dict[str, Any]]:
    from sbj_analysis.errors import AnalysisError
    from sbj_analysis.identification import FitOptions, held_segments
    from sbj_analysis.identify import identify_segments
    from sbj_analysis.topics import JointStates

    states = JointStates(swings.t, swings.phi, swings.phi_dot, swings.z_p, swings.z_p_dot)
    try:
        segments, notes = held_segments(states, 'calibration')
        if not segments:
            raise CalibrationError(CalibrationFailure.NO_SWING,
                               'no held stretch of at least 2 s with the pendulum swinging in '
                               'the recording; nothing to identify from')
        outcome = identify_segments(
            segments, notes, seed,
            options=FitOptions(prior_std=cfg.prior_std, max_iterations=cfg.max_iterations))
    except (AnalysisError, ModelError, RuntimeError) as err:
        raise CalibrationError(CalibrationFailure.IDENTIFICATION_FAILED,
                           f'identification failed: {err}') from err
    fit = outcome.fit
    if not fit.converged:
        raise CalibrationError(CalibrationFailure.FIT_NOT_CONVERGED,
                           f'the fit did not converge: {fit.iterations} iterations (cap '
                           f'{cfg.max_iterations}), largest continuity gap {fit.max_gap:.1e} '
                           'rad; the swings may not fit the model (a disturbed swing, a '
                           'paddle that moved) - record them again')
    params: ModelParams = outcome.params
    return params, outcome.report


def _tables(params: ModelParams, cfg: CalibrationConfig,
            progress: Callable[[str], None] | None
            ) -> tuple[TableSet, dict[float, Path], dict[float, str]]:
    directory = cfg.table_dir if cfg.table_dir is not None else default_table_dir(params)
    settings = BuildSettings()
    tables: dict[float, AmplitudeTable] = {}
    files: dict[float, Path] = {}
    how: dict[float, str] = {}
    for amplitude_deg in cfg.amplitudes_deg:
        amplitude = math.radians(amplitude_deg)
        path = table_path(directory, amplitude)
        table, why = load_or_none(directory, params, amplitude, settings)
        grid = cfg.table_grid or DeviationGrid.uniform()
        if table is not None and table.grid != grid:
            table, why = None, f'{path}: built on another deviation grid'
        if table is None:
            if progress is not None:
                progress(f'building the {amplitude_deg:g} deg table ({why})')

            def step(done: int, total: int, deg: float = amplitude_deg) -> None:
                if progress is not None and (done == total or done % 10 == 0):
                    progress(f'{deg:g} deg table: {done}/{total} entries')

            table = build(params, amplitude, grid=cfg.table_grid, settings=settings,
                          progress=step)
            table.save(path)
            how[amplitude] = 'built'
        else:
            how[amplitude] = 'cached'
        tables[amplitude] = table
        files[amplitude] = path
    return TableSet(tables), files, how


def calibrate_from_recording(swings: FreeSwings, seed: ModelParams, out_params: Path,
                             config: CalibrationConfig | None = None, *,
                             progress: Callable[[str], None] | None = None
                             ) -> CalibrationResult:
    """Identify, check, write and build tables from recorded free swings (phases 3-6).

    out_params is the parameter file to write (its report goes beside it as
    `<stem>.identification.json`); nothing is written unless identification and the checks
    pass.
    """
    cfg = config or CalibrationConfig()
    phases = dict(swings.phases)
    phase = 'identify'
    report: dict[str, Any] | None = None
    params: ModelParams | None = None
    try:
        started = time.perf_counter()
        params, report = _identify(swings, seed, cfg)
        phases['identify'] = PhaseTime(time.perf_counter() - started)
        phase = 'check'
        started = time.perf_counter()
        problems = check_parameters(seed, params, cfg.range_fraction)
        if problems:
            raise CalibrationError(CalibrationFailure.PARAMETER_OUT_OF_RANGE,
                               'identified parameters out of their physical range: '
                               + '; '.join(problems) + '; check the seed file and the '
                               'sensors, then calibrate again')
        phases['check'] = PhaseTime(time.perf_counter() - started)
        phase = 'write'
        started = time.perf_counter()
        report_file = out_params.with_name(out_params.stem + '.identification.json')
        report = dict(report, calibration={
            'hold_positions_m': [w.z_p for w in swings.windows],
            'hold_windows_s': [[w.t_start, w.t_end] for w in swings.windows],
            'swing_up_amplitude_deg': swings.swing_up_amplitude_deg,
            'range_fraction': cfg.range_fraction,
            'phases': {k: dataclasses.asdict(v) for k, v in phases.items()}})
        try:
            save_params(params, out_params, comment='Identified by self-calibration '
                        '(sbj_sim.calibration) from free swings with the paddle held at '
                        + ', '.join(f'{w.z_p:g}' for w in swings.windows) + ' m')
            load_params(out_params)
            write_json_atomically(report_file, json.loads(json.dumps(report, default=_plain)))
        except (OSError, ModelError) as err:
            raise CalibrationError(CalibrationFailure.WRITE_FAILED,
                               f'cannot write {out_params}: {err}') from err
        phases['write'] = PhaseTime(time.perf_counter() - started)
        phase = 'tables'
        started = time.perf_counter()
        try:
            tables, files, how = _tables(params, cfg, progress)
        except (PlannerError, ModelError, OSError) as err:
            raise CalibrationError(CalibrationFailure.TABLE_BUILD_FAILED,
                               f'cannot build the tables: {err}') from err
        phases['tables'] = PhaseTime(time.perf_counter() - started)
    except CalibrationError as failed:
        return CalibrationResult(failed.failure, failed.detail, phase, phases,
                                 identification=report)
    return CalibrationResult(None, 'calibrated', None, phases, params=params, tables=tables,
                             table_files=files, params_file=out_params,
                             report_file=report_file, identification=report, table_how=how)


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f'not JSON-serialisable: {type(value).__name__}')


def calibrate_simulated(true_params: ModelParams, seed: ModelParams, out_params: Path,
                        config: CalibrationConfig | None = None, *,
                        progress: Callable[[str], None] | None = None) -> CalibrationResult:
    """Calibrate a simulated robot with true_params, starting from the seed file (all phases)."""
    cfg = config or CalibrationConfig()
    started = time.perf_counter()
    try:
        swings = record_free_swings(true_params, seed, cfg)
    except NoSwingError as err:
        return CalibrationResult(CalibrationFailure.NO_SWING, str(err), 'swing_up',
                                 {'swing_up': PhaseTime(time.perf_counter() - started)})
    except (PlannerError, PlantError) as err:
        # The motion could not be planned or the plant refused it (a swing past its limits).
        return CalibrationResult(CalibrationFailure.HOLDS_FAILED, str(err), 'holds',
                                 {'holds': PhaseTime(time.perf_counter() - started)})
    return calibrate_from_recording(swings, seed, out_params, cfg, progress=progress)
