"""The Monte Carlo runner: draws, bad inputs, and one small study on processes and on Dask."""

from __future__ import annotations

from collections.abc import Iterator
import json
import math
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from sbj_model import FIELD_NAMES, ParameterError, load_params
from sbj_planner.tables import DeviationGrid, build, table_path
from sbj_sim import monte_carlo as mc

AMPLITUDE = math.radians(20.0)


@pytest.fixture(scope='module')
def table_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with a small (3 x 3) 20 deg table for the nominal parameters."""
    directory = tmp_path_factory.mktemp('tables')
    params = load_params()
    build(params, AMPLITUDE, grid=DeviationGrid.uniform(n_phi=3, n_phi_dot=3)).save(
        table_path(directory, AMPLITUDE))
    return directory


@pytest.fixture(scope='module')
def cluster() -> Iterator[str]:
    """A LocalCluster of two one-thread worker processes on loopback; yields its address."""
    distributed = pytest.importorskip('distributed')
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host='127.0.0.1', dashboard_address=None) as local:
        yield local.scheduler_address


def test_draws_lie_within_the_spread_and_repeat() -> None:
    nominal = load_params()
    seeds = mc.run_seeds(7, 50)
    draws = [mc.draw_factors(s, mc.DEFAULT_VARIED, 0.1) for s in seeds]
    values = np.array([list(d.values()) for d in draws])
    assert all(list(d) == [n for n in FIELD_NAMES if n in mc.DEFAULT_VARIED] for d in draws)
    assert np.all(np.abs(values - 1.0) <= 0.1)
    assert np.ptp(values, axis=0).min() > 0.1  # the draws use the width, unevenly
    assert len({tuple(v) for v in values}) == 50
    # Reproducible, and run i does not depend on how many runs the study has.
    again = [mc.draw_factors(s, mc.DEFAULT_VARIED, 0.1) for s in mc.run_seeds(7, 50)]
    assert again == draws
    assert mc.draw_factors(mc.run_seeds(7, 4)[3], mc.DEFAULT_VARIED, 0.1) == draws[3]
    assert mc.draw_factors(np.random.SeedSequence(7, spawn_key=(3,)), mc.DEFAULT_VARIED,
                           0.1) == draws[3]
    assert mc.draw_factors(mc.run_seeds(8, 4)[3], mc.DEFAULT_VARIED, 0.1) != draws[3]
    robot = mc.true_params(nominal, draws[0])
    for name in FIELD_NAMES:
        expected = getattr(nominal, name) * draws[0].get(name, 1.0)
        assert getattr(robot, name) == pytest.approx(expected, rel=1e-15)
    assert (robot.g, robot.c, robot.e_z) == (nominal.g, nominal.c, nominal.e_z)


def test_an_invalid_robot_is_refused() -> None:
    with pytest.raises(ParameterError, match='e_z'):
        mc.true_params(load_params(), {'e_z': 1.45})


def test_summary_counts_and_intervals() -> None:
    def outcome(run: int, dropped: bool, held: bool, error: str | None = None) -> mc.RunOutcome:
        if error is not None:
            return mc.RunOutcome(run, 'nearest', {'l1': 1.0 + run / 100}, 0, float(run),
                                 error=error)
        return mc.RunOutcome(run, 'nearest', {'l1': 1.0 + run / 100}, 0, float(run),
                             dropped=dropped, held=held, delta_phi_std_deg=0.1 * run,
                             delta_phi_dot_std_deg_s=float(run), drop_after_s=5.0 if dropped
                             else None)

    outcomes = [outcome(0, False, True), outcome(1, False, True), outcome(2, False, False),
                outcome(3, True, False), outcome(4, False, False, error='RuntimeError: x')]
    s = mc.summarise(outcomes, 'nearest')
    assert (s.runs, s.errors, s.kept_up, s.held) == (5, 1, 3, 2)
    assert s.kept_up_ci[0] < 0.6 < s.kept_up_ci[1]
    assert s.delta_phi_dot_std_deg_s['max'] == 3.0
    assert s.median_drop_after_s == 5.0
    rho = mc.influence(outcomes, 'nearest', ['l1'])
    assert rho['l1']['not_held'] == pytest.approx(rho['half_period_error_ms']['not_held'])
    assert rho['l1']['not_held'] > 0.8
    assert mc.wilson_interval(0, 10)[0] == 0.0
    assert mc.wilson_interval(10, 10)[1] == 1.0


@pytest.mark.parametrize(('argv', 'message'), [
    (['--spread', '0'], '--spread must lie in (0, 0.5)'),
    (['--spread', '0.5'], '--spread must lie in (0, 0.5)'),
    (['--spread', 'nan'], '--spread must lie in (0, 0.5)'),
    (['--feedback', 'psychic'], "--feedback 'psychic' / --duration-s 60.0: feedback must be"),
    (['--feedback', 'nearest', 'nearest'], "--feedback 'nearest' is given twice"),
    (['--vary', 'l1', 'mass1'], "--vary: unknown parameter 'mass1'"),
    (['--vary', 'l_1'], "unknown parameter 'l_1' (did you mean 'l1'?)"),
    (['--vary', 'l1', 'l1'], '--vary names a parameter twice'),
    (['--runs', '0'], '--runs must be at least 1'),
    (['--jobs', '0'], '--jobs must be at least 1'),
    (['--duration-s', '-1'], 'duration_s must be positive'),
    (['--amplitude-deg', '95'], '--amplitude-deg must lie in (0, 90)'),
    (['--seed', '-1'], '--seed must be >= 0'),
    (['--jobs', '2', '--scheduler', 'tcp://127.0.0.1:1'], 'not allowed with argument'),
    (['--report', '/nonexistent-sbj/mc.json'], 'does not exist'),
])
def test_bad_arguments_are_refused(argv: list[str], message: str,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        mc.main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_an_invalid_draw_stops_the_study_before_it_starts(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # 0.70 * (1 + u), u uniform in +-0.49, leaves (0, 1) in 6 % of the runs.
    code = mc.main(['--vary', 'e_z', '--spread', '0.49', '--runs', '200', '--tables',
                    str(tmp_path), '--quiet'])
    err = capsys.readouterr().err
    assert code == 1
    assert "drew an invalid robot (parameter 'e_z'" in err
    assert 'narrow --spread' in err
    assert not list(tmp_path.iterdir())  # refused before any table work


def test_a_table_that_cannot_be_built_is_reported(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    code = mc.main(['--amplitude-deg', '45', '--tables', str(tmp_path), '--runs', '1',
                    '--duration-s', '1', '--quiet'])
    err = capsys.readouterr().err
    assert code == 1
    assert 'cannot build the table for 45 deg' in err
    assert 'tilt' in err


def test_an_unreachable_scheduler_is_reported(table_dir: Path, monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip('distributed')
    monkeypatch.setattr(mc, 'CONNECT_TIMEOUT_S', 1.0)
    code = mc.main(['--runs', '1', '--duration-s', '1', '--tables', str(table_dir),
                    '--scheduler', 'tcp://127.0.0.1:1', '--quiet'])
    assert code == 1
    assert 'cannot connect to the Dask scheduler at tcp://127.0.0.1:1' in capsys.readouterr().err


def _study(table_dir: Path, report: Path, *executor: str) -> dict:
    command = ['ros2', 'run', 'sbj_sim', 'monte_carlo', '--runs', '4', '--duration-s', '5',
               '--feedback', 'nearest', '--seed', '3', '--tables', str(table_dir),
               '--report', str(report), '--quiet', *executor]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120,
                          env=os.environ.copy(), check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    assert 'held amplitude' in done.stdout  # the summary table
    return json.loads(report.read_text())


def test_a_small_study_agrees_on_processes_and_on_dask(table_dir: Path, cluster: str,
                                                       tmp_path: Path) -> None:
    local = _study(table_dir, tmp_path / 'local.json', '--jobs', '2', '--plot',
                   str(tmp_path / 'mc.png'))
    dask = _study(table_dir, tmp_path / 'dask.json', '--scheduler', cluster)
    assert local['study']['executor'] == '2 local processes (spawn)'
    assert dask['study']['executor'].startswith(f'Dask cluster at {cluster} (2 workers')
    assert [r['run'] for r in local['runs']] == [0, 1, 2, 3]
    for report in (local, dask):
        assert [s['runs'] for s in report['summary']] == [4]
        assert all(r['error'] is None and r['impacts'] >= 5 for r in report['runs'])
    nominal = load_params()
    for i, r in enumerate(local['runs']):
        assert r['factors'] == mc.draw_factors(mc.run_seeds(3, 4)[i], mc.DEFAULT_VARIED, 0.1)
        assert r['half_period_error_ms'] == pytest.approx(
            500 * (mc.natural_period(mc.true_params(nominal, r['factors']), AMPLITUDE)
                   - mc.natural_period(nominal, AMPLITUDE)))

    def results(report: dict) -> list[dict]:
        return [{k: v for k, v in r.items() if k != 'wall_s'} for r in report['runs']]

    assert results(local) == results(dask)
    assert (tmp_path / 'mc.png').stat().st_size > 10_000


if __name__ == '__main__':
    sys.exit(pytest.main([__file__, '-v']))
