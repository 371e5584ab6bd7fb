"""`monte_carlo --calibrate`: each drawn robot calibrates itself first, then juggles.

Robot k is the study's robot k (same draws and noise seed). It first runs the whole
self-calibration (`sbj_sim.calibration.calibrate_simulated`): simulated swing-up and free swings
of its true parameters with the study's encoder noise, its own identification from the nominal
file as the seed, the checks, its parameter file and its own table for the amplitude (from the
table cache keyed by the identified parameters, built there when missing). Then it juggles
exactly as the study's runs do (`monte_carlo.simulate_run`), planning with the identified
parameters and that table. A robot whose calibration fails keeps the old (nominal) parameters
and table, as the graph does, and juggles with them; the failure is counted and named.
"""

from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import hashlib
import math
from pathlib import Path
import tempfile
from typing import Any

import numpy as np
from sbj_model import ModelError, natural_period

from sbj_sim.calibration import (
    PHASES,
    PHYSICAL_PARAMETERS,
    CalibrationConfig,
    CalibrationResult,
    calibrate_simulated,
    parameter_errors,
)
from sbj_sim.monte_carlo import RUN_LOCK, RunOutcome, RunTask, TableRef, simulate_run

__all__ = ['CalibratedRunTask', 'format_calibration', 'simulate_calibrated_run',
           'summarise_calibration']


@dataclasses.dataclass(frozen=True)
class CalibratedRunTask:
    """One robot of the study with its calibration settings (picklable).

    out_dir: folder for the robot's parameter file and report (None: a temporary folder,
    removed after the run); table_dir: None is the user cache of the identified parameters.
    """

    run: RunTask
    out_dir: str | None = None
    table_dir: str | None = None


def _half_period_error_ms(task: RunTask, planning: Any) -> float | None:
    amplitude = math.radians(task.config.amplitude_deg)
    try:
        return 500.0 * float(natural_period(task.plant, amplitude)
                             - natural_period(planning, amplitude))
    except ModelError:
        return None


def _calibrate(task: CalibratedRunTask, out_dir: Path) -> CalibrationResult:
    run = task.run
    config = CalibrationConfig(
        amplitudes_deg=(run.config.amplitude_deg,),
        encoder_noise_deg=run.config.encoder_noise_deg, seed=run.config.seed,
        table_dir=None if task.table_dir is None else Path(task.table_dir))
    return calibrate_simulated(run.plant, run.planning, out_dir / f'robot_{run.run:03d}.yaml',
                               config)


def simulate_calibrated_run(task: CalibratedRunTask) -> RunOutcome:
    """Calibrate one drawn robot, then juggle it as the study does; return the outcome.

    The outcome's `calibration` holds the calibration summary (phases, times, failure), the
    identified-vs-true errors and the half-period error before (nominal) and after.
    """
    run = task.run
    with RUN_LOCK:
        if task.out_dir is None:
            with tempfile.TemporaryDirectory(prefix='sbj_calibration_') as tmp:
                result = _calibrate(task, Path(tmp))
        else:
            Path(task.out_dir).mkdir(parents=True, exist_ok=True)
            result = _calibrate(task, Path(task.out_dir))
        record: dict[str, Any] = result.summary()
        record['nominal_half_period_error_ms'] = _half_period_error_ms(run, run.planning)
        juggle = run
        if result.ok:
            assert result.params is not None
            amplitude, path = next(iter(result.table_files.items()))
            ref = TableRef(str(path.resolve()), hashlib.sha256(path.read_bytes()).hexdigest(),
                           amplitude)
            juggle = dataclasses.replace(run, planning=result.params, table=ref)
            record['errors'] = parameter_errors(run.plant, result.params)
            record['identified'] = {n: float(getattr(result.params, n))
                                    for n in PHYSICAL_PARAMETERS}
        outcome = simulate_run(juggle)
    return dataclasses.replace(outcome, calibration=record)


# --------------------------------------------------------------------------------------------
# Statistics


def _spread(values: Sequence[float]) -> dict[str, float | None]:
    if not values:
        return {'median': None, 'p95': None, 'max': None}
    a = np.asarray(values, dtype=float)
    return {'median': float(np.median(a)), 'p95': float(np.percentile(a, 95)),
            'max': float(np.max(a))}


def summarise_calibration(outcomes: Sequence[RunOutcome]) -> dict[str, Any]:
    """Return the calibration figures of a study: failures, phase times, parameter errors.

    Times and absolute errors as median / p95 / max over the robots that ran the phase;
    errors are identified / true - 1 (relative), half-period errors in ms.
    """
    records = [o.calibration for o in outcomes if o.calibration is not None]
    failures: dict[str, int] = {}
    for r in records:
        if not r['ok']:
            failures[r['failure']] = failures.get(r['failure'], 0) + 1
    phases = {}
    for name in PHASES:
        ran = [r['phases'][name] for r in records if name in r['phases']]
        phases[name] = {'robots': len(ran),
                        'wall_s': _spread([p['wall_s'] for p in ran]),
                        'robot_s': _spread([p['robot_s'] for p in ran
                                            if p['robot_s'] is not None])}
    calibrated = [r for r in records if r['ok']]
    errors: dict[str, dict[str, dict[str, float | None]]] = {'physical': {}, 'ratios': {}}
    for kind in errors:
        names = calibrated[0]['errors'][kind] if calibrated else {}
        for name in names:
            errors[kind][name] = _spread([abs(r['errors'][kind][name]) for r in calibrated])
    before = [abs(o.calibration['nominal_half_period_error_ms']) for o in outcomes
              if o.calibration is not None
              and o.calibration['nominal_half_period_error_ms'] is not None]
    after = [abs(o.half_period_error_ms) for o in outcomes
             if o.calibration is not None and o.calibration['ok']
             and o.half_period_error_ms is not None]
    built = sum(1 for r in calibrated for t in r['tables'].values() if t['how'] == 'built')
    return {
        'robots': len(records), 'calibrated': len(calibrated),
        'failures': failures, 'phases': phases, 'tables_built': built,
        'tables_cached': sum(len(r['tables']) for r in calibrated) - built,
        'abs_parameter_error': errors,
        'abs_half_period_error_ms': {'nominal': _spread(before), 'calibrated': _spread(after)},
    }


def format_calibration(summary: dict[str, Any]) -> str:
    """Return the calibration summary the CLI prints."""
    def q(d: dict[str, float | None], scale: float = 1.0, digits: int = 2) -> str:
        return '/'.join('-' if (v := d[k]) is None else f'{scale * v:.{digits}f}'
                        for k in ('median', 'p95', 'max'))

    failures = ', '.join(f'{k} {v}' for k, v in summary['failures'].items()) or 'none'
    lines = [f'calibration: {summary["calibrated"]} of {summary["robots"]} robots calibrated; '
             f'failures: {failures}; tables built {summary["tables_built"]}, cached '
             f'{summary["tables_cached"]}',
             f'{"phase":<10} {"robots":>6} {"wall s med/p95/max":>22} '
             f'{"robot s med/p95/max":>22}']
    for name, p in summary['phases'].items():
        lines.append(f'{name:<10} {p["robots"]:6d} {q(p["wall_s"]):>22} '
                     f'{q(p["robot_s"], digits=1):>22}')
    half = summary['abs_half_period_error_ms']
    lines.append(f'abs half-period error ms med/p95/max: nominal {q(half["nominal"])}, '
                 f'calibrated {q(half["calibrated"])}')
    for kind, label in (('ratios', 'identifiable ratios'), ('physical', 'physical')):
        cells = ', '.join(f'{name} {q(d, 100.0, 1)}'
                          for name, d in summary['abs_parameter_error'][kind].items())
        lines.append(f'abs error % med/p95/max, {label}: {cells}')
    return '\n'.join(lines)
