"""The table server in process: requests it cannot answer get a reason, not a trajectory."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

pytestmark = pytest.mark.ros


@pytest.mark.parametrize(('start_s', 'why'), [(-5.0, 'start_time -5.000 s is not a time'),
                                              (2.0**31 - 1, 'is not a time a trajectory can')])
def test_a_start_time_before_1970_or_past_the_wrap_is_refused(node_with: Any, tmp_path: Path,
                                                              start_s: float, why: str) -> None:
    from sbj_interfaces.srv import GetPaddleTrajectory
    from sbj_planner.table_server import TableServer
    from sbj_ros.convert import to_time

    with node_with(TableServer, 'amplitudes_deg:=[20.0]', 'build_missing:=false',
                   f'table_dir:={tmp_path}') as node:
        request = GetPaddleTrajectory.Request(amplitude=math.radians(20.0), side=1,
                                              start_time=to_time(start_s))
        response = node.on_request(request, GetPaddleTrajectory.Response())
    assert not response.success and why in response.message
    assert not response.trajectory.points


def test_a_table_file_under_another_amplitudes_name_is_refused(tmp_path: Path) -> None:
    import shutil

    from sbj_model import load_params
    from sbj_planner.tables import DeviationGrid, build, load_or_none, table_path

    params = load_params()
    source = table_path(tmp_path / 'built', math.radians(20.0))
    build(params, math.radians(20.0), grid=DeviationGrid.uniform(0.5, 3.0, 2, 2)).save(source)
    shutil.copy(source, table_path(tmp_path, math.radians(23.0)))
    table, why = load_or_none(tmp_path, params, math.radians(23.0))
    assert table is None
    assert 'holds the table of 20 deg, not 23 deg as its name says' in why
