"""`build_tables --scheduler`: table builds on a Dask distributed cluster (LocalCluster)."""

from __future__ import annotations

import math
import os
from pathlib import Path
import subprocess

import numpy as np
import pytest
from sbj_model import load_params
from sbj_planner import build_tables
from sbj_planner.tables import AmplitudeTable, BuildSettings, build, load, table_path

distributed = pytest.importorskip('distributed')


def _build(scheduler: str, out: Path, *options: str) -> str:
    command = ['ros2', 'run', 'sbj_planner', 'build_tables', *options, '--out', str(out),
               '--quiet', '--scheduler', scheduler]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120,
                          env=os.environ.copy(), check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


def _table(out: Path, amplitude_deg: float, shape: tuple[int, int]) -> AmplitudeTable:
    table = load(table_path(out, math.radians(amplitude_deg)), load_params())
    assert table.grid.shape == shape
    assert table.amplitude == pytest.approx(math.radians(amplitude_deg))
    return table


def test_one_amplitude_on_worker_processes(tmp_path: Path) -> None:
    # Worker processes: what a cluster of `dask worker --nthreads 1` machines looks like.
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host='127.0.0.1', dashboard_address=None) as cluster:
        stdout = _build(cluster.scheduler_address, tmp_path, '--amplitudes-deg', '20',
                        '--grid', '3', '3')
    assert f'on {cluster.scheduler_address}' in stdout
    assert 'build_tables: 1 tables in' in stdout
    _table(tmp_path, 20.0, (3, 3))


def test_two_amplitudes_on_workers_sharing_a_process(tmp_path: Path) -> None:
    # The builds share CasADi objects and must take turns: two concurrent builds corrupted
    # the heap before build_and_save held a lock.
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  protocol='tcp', host='127.0.0.1',
                                  dashboard_address=None) as cluster:
        stdout = _build(cluster.scheduler_address, tmp_path, '--amplitudes-deg', '20', '25',
                        '--grid', '2', '2', '--intervals', '30')
    assert 'build_tables: 2 tables in' in stdout
    on_cluster = _table(tmp_path, 20.0, (2, 2))
    _table(tmp_path, 25.0, (2, 2))
    alone = build(load_params(), math.radians(20.0), grid=on_cluster.grid,
                  settings=BuildSettings(n_intervals=30))
    np.testing.assert_array_equal(on_cluster.states, alone.states)
    np.testing.assert_array_equal(on_cluster.relaxed, alone.relaxed)


def test_an_unreachable_scheduler_is_reported(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    import dask

    with dask.config.set({'distributed.comm.timeouts.connect': '1s'}):
        code = build_tables.main(['--amplitudes-deg', '20', '--grid', '3', '3', '--out',
                                  str(tmp_path), '--quiet', '--scheduler', 'tcp://127.0.0.1:1'])
    assert code == 1
    assert 'Timed out trying to connect to tcp://127.0.0.1:1' in capsys.readouterr().err
    assert not list(tmp_path.glob('*.npz'))
