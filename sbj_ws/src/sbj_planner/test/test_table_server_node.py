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


def test_a_flat_answer_carries_the_knots_of_the_points_answer(node_with: Any,
                                                             tmp_path: Path) -> None:
    from sbj_interfaces.srv import GetPaddleTrajectory
    from sbj_model import load_params
    from sbj_planner.table_server import TableServer
    from sbj_planner.tables import DeviationGrid, build, table_path
    from sbj_ros.convert import to_time, trajectory_knots

    params = load_params()
    build(params, math.radians(20.0), grid=DeviationGrid.uniform(0.5, 3.0, 2, 2)).save(
        table_path(tmp_path, math.radians(20.0)))
    with node_with(TableServer, 'amplitudes_deg:=[20.0]', 'build_missing:=false',
                   f'table_dir:={tmp_path}') as node:
        request = GetPaddleTrajectory.Request(amplitude=math.radians(20.0), side=-1,
                                              delta_phi=0.002, delta_phi_dot=-0.01,
                                              start_time=to_time(1000.0))
        points = node.on_request(request, GetPaddleTrajectory.Response())
        request.flat = True
        flat = node.on_request(request, GetPaddleTrajectory.Response())
    assert points.success and flat.success, (points.message, flat.message)
    assert not flat.trajectory.points and not len(points.knot_time_from_start)
    assert flat.trajectory.header.stamp == points.trajectory.header.stamp
    assert list(flat.trajectory.joint_names) == ['paddle_joint']
    knots = trajectory_knots(points.trajectory)
    assert not isinstance(knots, str)
    _start, t, z, v, a = knots
    # Durations are nanoseconds on the wire: the flat times are the exact ones.
    assert max(abs(x - y) for x, y in zip(flat.knot_time_from_start, t, strict=True)) < 1e-9
    assert list(flat.knot_positions) == z
    assert list(flat.knot_velocities) == v
    assert list(flat.knot_accelerations) == a
    assert (flat.index_a, flat.index_b, flat.amplitude) == (points.index_a, points.index_b,
                                                           points.amplitude)
