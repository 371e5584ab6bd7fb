"""Self-calibration on a known robot, each failure reason, and `monte_carlo --calibrate`.

The known robot is l1 +8 %, m2 -10 % (its half-period is about 29 ms longer than the nominal
file's at 20 deg, far beyond the ~12 ms the nominal schedule tolerates). The recording is the
procedure's own (three holds of 20 s); the tables use a 3 x 3 grid to keep the tests short.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from sbj_model import load_params, natural_period, scaled
from sbj_planner.calibration_motion import (
    CalibrationMotionConfig,
    HoldWindow,
    hold_plan,
)
from sbj_planner.swing_up import SwingUpError, check_plan
from sbj_planner.table_store import DeviationGrid, TableSet
from sbj_planner.tables import build
from sbj_sim import monte_carlo as mc
from sbj_sim.calibration import (
    CalibrationConfig,
    CalibrationFailure,
    FreeSwings,
    calibrate_from_recording,
    calibrate_simulated,
    check_parameters,
    parameter_errors,
    record_free_swings,
)
from sbj_sim.closed_loop import LoopConfig, run

NOMINAL = load_params()
TRUE = scaled(NOMINAL, l1=1.08, m2=0.90)
AMPLITUDE = math.radians(20.0)
SMALL_GRID = DeviationGrid.uniform(n_phi=3, n_phi_dot=3)


def _config(tmp: Path, **changes: object) -> CalibrationConfig:
    base = CalibrationConfig(encoder_noise_deg=0.01, seed=7, table_dir=tmp,
                             table_grid=SMALL_GRID)
    return dataclasses.replace(base, **changes)


@pytest.fixture(scope='module')
def swings(tmp_path_factory: pytest.TempPathFactory) -> FreeSwings:
    """The known robot swung up from 2 deg and held at the three positions (20 s each)."""
    return record_free_swings(TRUE, NOMINAL, _config(tmp_path_factory.mktemp('unused')))


@pytest.fixture(scope='module')
def calibrated(swings: FreeSwings, tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp('calibrated')
    return calibrate_from_recording(swings, NOMINAL, out / 'identified.yaml',
                                    _config(out / 'tables'))


def test_the_swings_are_held_at_the_three_positions(swings: FreeSwings) -> None:
    assert [w.z_p for w in swings.windows] == [0.02, 0.09, 0.16]
    assert 22.0 <= swings.swing_up_amplitude_deg <= 25.0  # the hand-over band
    for w in swings.windows:
        inside = (swings.t >= w.t_start) & (swings.t <= w.t_end)
        assert np.ptp(swings.z_p[inside]) < 1e-4  # held still
        assert w.t_end - w.t_start > 19.8
    assert swings.phases['swing_up'].robot_s < 60.0
    assert swings.phases['holds'].robot_s == pytest.approx(60.0, abs=1.0)


def test_the_known_robot_is_identified_and_written(calibrated, tmp_path: Path) -> None:
    assert calibrated.ok, calibrated.reason
    params = calibrated.params
    errors = parameter_errors(TRUE, params)
    # The quantities the data determine (docs/analysis.md): A0/K1 and c_d/K1 to well under
    # 1 %; l1 has a data std of about 2.4 %, so 5 % is two of those.
    assert abs(errors['ratios']['l1']) < 0.05, errors
    assert abs(errors['ratios']['A0/K1']) < 0.005, errors
    assert abs(errors['ratios']['c_d/K1']) < 0.01, errors
    # What juggling needs: the period. Nominal is ~29 ms off in T/2; identified well under 1.
    half_nominal = 500.0 * (natural_period(TRUE, AMPLITUDE) - natural_period(NOMINAL, AMPLITUDE))
    half_identified = 500.0 * (natural_period(TRUE, AMPLITUDE)
                               - natural_period(params, AMPLITUDE))
    assert abs(half_nominal) > 25.0
    assert abs(half_identified) < 1.0
    assert load_params(calibrated.params_file) == params
    report = json.loads(calibrated.report_file.read_text())
    assert report['schema'] == 'sbj_analysis.identification/1' and report['fit']['converged']
    assert report['calibration']['hold_positions_m'] == [0.02, 0.09, 0.16]
    assert set(calibrated.phases) == {'swing_up', 'holds', 'identify', 'check', 'write',
                                      'tables'}
    assert calibrated.table_how == {AMPLITUDE: 'built'}
    assert calibrated.tables.table(AMPLITUDE).grid == SMALL_GRID


def _final_amplitude_deg(planning, tables: TableSet) -> float:
    result = run(planning, TRUE, tables, LoopConfig(duration_s=20.0, encoder_noise_deg=0.01))
    tail = result.t >= result.t[-1] - mc.FINAL_WINDOW_S
    return math.degrees(float(np.max(np.abs(result.states[tail, 0]))))


def test_the_calibrated_robot_holds_20_deg_and_the_nominal_one_does_not(calibrated) -> None:
    nominal_tables = TableSet({AMPLITUDE: build(NOMINAL, AMPLITUDE, grid=SMALL_GRID)})
    nominal = _final_amplitude_deg(NOMINAL, nominal_tables)
    identified = _final_amplitude_deg(calibrated.params, calibrated.tables)
    assert abs(nominal - 20.0) > mc.HOLD_TOLERANCE_DEG, nominal
    assert abs(identified - 20.0) <= mc.HOLD_TOLERANCE_DEG, identified


def test_no_swing_fails_in_the_swing_up_and_writes_nothing(tmp_path: Path) -> None:
    # A swing-up given 3 s cannot reach 22 deg from 2 deg (it takes about 30 s).
    config = _config(tmp_path, motion=CalibrationMotionConfig(swing_up_timeout_s=3.0))
    result = calibrate_simulated(TRUE, NOMINAL, tmp_path / 'identified.yaml', config)
    assert result.failure is CalibrationFailure.NO_SWING and result.failed_phase == 'swing_up'
    assert 'no swing' in result.reason and 'within 3 s' in result.reason
    assert not result.ok and result.params is None and result.tables is None
    assert not (tmp_path / 'identified.yaml').exists()


def test_a_fit_that_does_not_converge_fails_and_writes_nothing(swings: FreeSwings,
                                                               tmp_path: Path) -> None:
    result = calibrate_from_recording(swings, NOMINAL, tmp_path / 'identified.yaml',
                                      _config(tmp_path, max_iterations=1))
    assert result.failure is CalibrationFailure.FIT_NOT_CONVERGED, result.reason
    assert result.failed_phase == 'identify' and '1 iterations' in result.reason
    assert not any(tmp_path.iterdir())


def test_a_parameter_out_of_range_fails_and_writes_nothing(swings: FreeSwings,
                                                           tmp_path: Path) -> None:
    # l1 is 8 % off the seed: outside a 5 % range.
    result = calibrate_from_recording(swings, NOMINAL, tmp_path / 'identified.yaml',
                                      _config(tmp_path, range_fraction=0.05))
    assert result.failure is CalibrationFailure.PARAMETER_OUT_OF_RANGE, result.reason
    assert result.failed_phase == 'check'
    assert 'l1 = ' in result.reason and 'allowed +-5 %' in result.reason
    assert not any(tmp_path.iterdir())


def test_no_held_swing_in_a_recording_is_no_swing(swings: FreeSwings, tmp_path: Path) -> None:
    still = dataclasses.replace(swings, phi=np.zeros_like(swings.phi))
    result = calibrate_from_recording(still, NOMINAL, tmp_path / 'identified.yaml',
                                      _config(tmp_path))
    assert result.failure is CalibrationFailure.NO_SWING and result.failed_phase == 'identify'


def test_check_parameters_names_each_parameter_outside_its_range() -> None:
    assert check_parameters(NOMINAL, scaled(NOMINAL, l1=1.29, m2=0.71)) == []
    problems = check_parameters(NOMINAL, scaled(NOMINAL, l1=1.31, m2=0.69, c_d=1.1))
    assert [p.split(' ')[0] for p in problems] == ['l1', 'm2']


def test_the_hold_plan_stays_in_the_stroke_and_the_limits() -> None:
    plan, windows = hold_plan(NOMINAL, 10.0, 0.05, (0.02, 0.09, 0.16), 5.0)
    check_plan(NOMINAL, plan)  # raises on a broken limit
    assert [w.z_p for w in windows] == [0.02, 0.09, 0.16]
    assert all(isinstance(w, HoldWindow) and w.t_end - w.t_start > 4.8 for w in windows)
    with pytest.raises(SwingUpError, match='stroke'):
        hold_plan(NOMINAL, 0.0, 0.05, (0.02, 0.1795), 5.0)


def test_monte_carlo_calibrate_reports_the_calibration(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    nominal_tables = tmp_path / 'nominal_tables'
    build(NOMINAL, AMPLITUDE, grid=SMALL_GRID).save(
        nominal_tables / 'table_020000mdeg.npz')
    report = tmp_path / 'mc.json'
    code = mc.main(['--runs', '1', '--duration-s', '5', '--feedback', 'nearest', '--seed', '0',
                    '--jobs', '1', '--encoder-noise-deg', '0.01', '--tables',
                    str(nominal_tables), '--calibrate', '--calibration-out',
                    str(tmp_path / 'robots'), '--report', str(report), '--quiet'])
    assert code == 0
    out = capsys.readouterr().out
    assert 'calibration: 1 of 1 robots calibrated' in out
    data = json.loads(report.read_text())
    assert data['study']['calibrate'] is True
    cal = data['calibration']
    assert cal['robots'] == 1 and cal['calibrated'] == 1 and cal['failures'] == {}
    assert cal['tables_built'] + cal['tables_cached'] == 1
    assert set(cal['phases']) == {'swing_up', 'holds', 'identify', 'check', 'write', 'tables'}
    assert cal['phases']['identify']['wall_s']['median'] > 0.0
    assert set(cal['abs_parameter_error']['ratios']) == {'l1', 'z0', 'A0/K1', 'm3/K1', 'K2/K1',
                                                         'c_d/K1'}
    record = data['runs'][0]['calibration']
    assert record['ok'] and record['params_file'].endswith('robot_000.yaml')
    assert Path(record['params_file']).exists()
    assert abs(data['runs'][0]['half_period_error_ms']) < 1.0  # after calibration
    assert abs(record['nominal_half_period_error_ms']) > 1.0


def test_calibration_out_needs_calibrate(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        mc.parse_args(['--calibration-out', 'x'])
    assert '--calibration-out needs --calibrate' in capsys.readouterr().err
