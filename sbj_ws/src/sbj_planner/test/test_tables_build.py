"""A real one-amplitude build at 20 deg, checked against an independent integration."""

import math
from pathlib import Path

import numpy as np
import pytest
from sbj_model import load_params, scaled, simulate_piecewise_constant
from sbj_planner import tables
from sbj_planner.errors import TableFileError

PARAMS = load_params()


@pytest.fixture(scope='module')
def table_20() -> tables.AmplitudeTable:
    return tables.build(PARAMS, math.radians(20.0))


def test_every_entry_replays_with_solve_ivp(table_20):
    na, nb = table_20.grid.shape
    for a in range(na):
        for b in range(nb):
            states = table_20.states[a, b]
            replay = simulate_piecewise_constant(PARAMS, states[0], table_20.t[a, b],
                                                 table_20.controls[a, b])
            error = np.abs(replay[-1] - states[-1])
            assert math.degrees(error[0]) < 1e-4, (a, b)
            assert math.degrees(error[1]) < 1e-4, (a, b)
            assert error[2] < 1e-5, (a, b)


def test_entries_respect_the_paddle_limits(table_20):
    assert np.max(np.abs(table_20.controls)) <= PARAMS.u_max + 1e-6
    assert table_20.states[..., 2].min() >= PARAMS.z_p_min - 1e-8
    assert table_20.states[..., 2].max() <= PARAMS.z_p_max + 1e-8


def test_relaxed_entries_end_closer_to_nominal_than_they_started(table_20):
    assert table_20.relaxed.any(), 'the paper grid at 20 deg has relaxed corners'
    for a, b in zip(*np.nonzero(table_20.relaxed), strict=True):
        start = tables.weighted_error(table_20.start_error[a, b])
        end = tables.weighted_error(table_20.final_error[a, b])
        assert end < start, (a, b, start, end)


def test_exact_entries_meet_the_nominal_boundary(table_20):
    exact = ~table_20.relaxed
    assert np.count_nonzero(exact) > 30
    assert np.max(np.abs(table_20.final_error[exact])) < 1e-7


def test_centre_entry_is_the_nominal(table_20):
    np.testing.assert_allclose(table_20.states[3, 3], table_20.nominal_states, atol=1e-6)


def test_table_for_other_parameters_is_refused(table_20, tmp_path: Path):
    path = tables.table_path(tmp_path, table_20.amplitude)
    table_20.save(path)
    assert tables.load(path, PARAMS).relaxed.sum() == table_20.relaxed.sum()
    with pytest.raises(TableFileError, match='other model parameters'):
        tables.load(path, scaled(PARAMS, m1=1.05))


def test_plot_tables_draws_figure_5(table_20, tmp_path: Path):
    from sbj_planner.plot_tables import main

    directory = tmp_path / 'tables'
    table_20.save(tables.table_path(directory, table_20.amplitude))
    out = tmp_path / 'fig5.png'
    assert main(['--amplitude-deg', '20', '--table-dir', str(directory), '-o', str(out)]) == 0
    assert out.stat().st_size > 20_000
