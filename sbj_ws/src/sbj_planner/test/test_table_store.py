import math
from pathlib import Path

import numpy as np
import pytest
from sbj_planner.errors import SelectionError, TableFileError
from sbj_planner.table_store import (
    LEFT,
    RIGHT,
    AmplitudeTable,
    DeviationGrid,
    load_table,
    table_file_name,
)

N = 4


def hand_made_table(params_hash: str = 'abc') -> AmplitudeTable:
    """A 7x7 table whose entry (a, b) has controls a*10+b and phi = a, phi' = b."""
    grid = DeviationGrid.uniform()
    na, nb = grid.shape
    t = np.tile(np.linspace(0.0, 0.8375, N + 1), (na, nb, 1))
    states = np.zeros((na, nb, N + 1, 4))
    controls = np.zeros((na, nb, N))
    for a in range(na):
        for b in range(nb):
            states[a, b, :, 0] = a
            states[a, b, :, 1] = b
            states[a, b, :, 2] = 0.1
            controls[a, b] = 10 * a + b
    return AmplitudeTable(
        amplitude=math.radians(20), params_hash=params_hash, grid=grid,
        settings={'solver': 'test'}, t=t, states=states, controls=controls,
        relaxed=np.zeros((na, nb), bool), final_error=np.zeros((na, nb, 2)),
        start_error=np.zeros((na, nb, 2)), cost=np.ones((na, nb)),
        status=np.full((na, nb), 'Solve_Succeeded'), solve_time_s=np.zeros((na, nb)),
        nominal_t=t[0, 0], nominal_states=states[3, 3], nominal_controls=controls[3, 3])


def test_paper_grid():
    grid = DeviationGrid.uniform()
    assert np.degrees(grid.delta_phi) == pytest.approx([-0.5 + k / 6 for k in range(7)])
    assert np.degrees(grid.delta_phi_dot) == pytest.approx([-3.0 + k for k in range(7)])


@pytest.mark.parametrize(('dphi_deg', 'dphid_deg', 'indices', 'clamped'), [
    (0.0, 0.0, (3, 3), False),
    (0.09, 0.4, (4, 3), False),
    (-0.5, 3.0, (0, 6), False),
    (-0.49, -2.6, (0, 0), False),
    (3.9, -53.5, (6, 0), True),
    (0.2, 7.0, (4, 6), True),
])
def test_nearest_selection(dphi_deg, dphid_deg, indices, clamped):
    entry = hand_made_table().select(math.radians(dphi_deg), math.radians(dphid_deg), LEFT)
    assert entry.indices == indices
    assert entry.clamped is clamped
    assert entry.controls[0] == 10 * indices[0] + indices[1]


def test_right_side_is_the_mirror_image():
    table = hand_made_table()
    left = table.select(0.001, 0.01, LEFT)
    right = table.select(0.001, 0.01, RIGHT)
    assert right.indices == left.indices
    np.testing.assert_array_equal(right.states[:, :2], -left.states[:, :2])
    np.testing.assert_array_equal(right.states[:, 2:], left.states[:, 2:])
    np.testing.assert_array_equal(right.controls, left.controls)


def test_interpolation_blends_the_four_neighbours():
    table = hand_made_table()
    grid = table.grid
    dphi = 0.25 * grid.delta_phi[2] + 0.75 * grid.delta_phi[3]
    dphid = 0.5 * (grid.delta_phi_dot[4] + grid.delta_phi_dot[5])
    entry = table.select(dphi, dphid, LEFT, interpolate=True)
    assert entry.interpolated and not entry.clamped
    assert entry.states[0, 0] == pytest.approx(2.75)
    assert entry.states[0, 1] == pytest.approx(4.5)
    assert entry.controls[0] == pytest.approx(10 * 2.75 + 4.5)
    assert sum(entry.weights) == pytest.approx(1.0)


def test_interpolation_clamps_outside_the_grid():
    entry = hand_made_table().select(1.0, -1.0, LEFT, interpolate=True)
    assert entry.clamped
    assert entry.controls[0] == pytest.approx(60.0)


@pytest.mark.parametrize('bad', [(math.nan, 0.0, LEFT), (0.0, math.inf, LEFT), (0.0, 0.0, 0),
                                 (0.0, 0.0, 2)])
def test_bad_requests_are_refused(bad):
    with pytest.raises(SelectionError):
        hand_made_table().select(*bad)


def test_round_trip(tmp_path: Path):
    table = hand_made_table()
    path = tmp_path / table_file_name(table.amplitude)
    table.save(path)
    assert path.name == 'table_020000mdeg.npz'
    loaded = load_table(path, 'abc')
    np.testing.assert_array_equal(loaded.states, table.states)
    assert loaded.grid == table.grid
    assert loaded.settings == {'solver': 'test'}
    assert list(tmp_path.iterdir()) == [path]


def test_wrong_hash_is_refused(tmp_path: Path):
    path = tmp_path / 't.npz'
    hand_made_table('abc').save(path)
    with pytest.raises(TableFileError, match=r'built for other model parameters.*build_tables'):
        load_table(path, 'def')


def test_truncated_file_is_refused(tmp_path: Path):
    path = tmp_path / 't.npz'
    hand_made_table().save(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(TableFileError, match=r't\.npz: truncated or corrupt.*build_tables'):
        load_table(path, 'abc')


def test_corrupt_file_is_refused(tmp_path: Path):
    path = tmp_path / 't.npz'
    hand_made_table().save(path)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(TableFileError, match='corrupt'):
        load_table(path, 'abc')


def test_missing_file_is_refused(tmp_path: Path):
    with pytest.raises(TableFileError, match='no such table file'):
        load_table(tmp_path / 'nope.npz', 'abc')


def test_failed_write_leaves_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    table = hand_made_table()

    def explode(*args, **kwargs):
        raise OSError('disk full')

    monkeypatch.setattr(np, 'savez', explode)
    with pytest.raises(OSError, match='disk full'):
        table.save(tmp_path / 't.npz')
    assert list(tmp_path.iterdir()) == []


def _rewrite_header(path: Path, change) -> None:
    import json

    with np.load(path, allow_pickle=False) as data:
        header = json.loads(str(data['header']))
        arrays = {name: data[name] for name in data.files if name != 'header'}
    with path.open('wb') as f:
        np.savez(f, header=np.array(json.dumps(change(header))), **arrays)


@pytest.mark.parametrize(('change', 'message'), [
    (lambda h: [1, 2, 3], 'the header is not a table header (a JSON list)'),
    (lambda h: {**h, 'grid': {'delta_phi_rad': h['grid']['delta_phi_rad'][::-1],
                              'delta_phi_dot_rad_s': h['grid']['delta_phi_dot_rad_s']}},
     'inconsistent table'),
    (lambda h: {k: v for k, v in h.items() if k != 'grid'}, "inconsistent table ('grid')"),
    (lambda h: {**h, 'amplitude_rad': 'twenty'}, 'truncated or corrupt'),
])
def test_a_header_of_the_wrong_shape_is_refused_naming_the_file(tmp_path: Path, change,
                                                                message: str):
    path = tmp_path / 'table_020000mdeg.npz'
    hand_made_table().save(path)
    _rewrite_header(path, change)
    with pytest.raises(TableFileError) as err:
        load_table(path, 'abc')
    assert str(err.value).startswith(f'{path}: ') and message in str(err.value)
    assert 'build_tables' in str(err.value)
