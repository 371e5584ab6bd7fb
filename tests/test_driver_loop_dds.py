"""The graph juggling on the real driver code path: driver_node against its drive emulator."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
import time

from graph_harness import (
    Graph,
    Observer,
    build_tables,
    check_traced_paths,
    observed_graph,
    start_planner,
)
import numpy as np
import pytest
from sbj_bringup.demo import DEFAULT_PRIORITY

pytestmark = [pytest.mark.ros, pytest.mark.slow]
DROPPED = 2


@pytest.fixture(scope='module')
def driver_graph(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Graph, Observer]]:
    build_tables([20.0])
    with observed_graph(Path(tmp_path_factory.mktemp('driver_logs'))) as (graph, observer):
        # As `make demo` runs the graph: the critical path at SCHED_FIFO priority 5 (the
        # driver's CAN cycle has its own, 10). At the normal scheduler, on a 2-core VM where
        # the graph takes a whole core, a node's receive was seen 13-14 ms late and a table
        # answer then missed its deadline, which this test counts as a broken path.
        start_planner(graph, [20.0], priority=DEFAULT_PRIORITY)
        graph.start('driver', 'sbj_driver', 'driver_node', '-p', 'emulate:=true', '-p',
                    f'priority:={DEFAULT_PRIORITY}')
        observer.wait_for(lambda: bool(observer.balls), 90.0, 'the ball to be dropped in', graph)
        yield graph, observer


def test_juggles_30_s_with_the_emulated_drive(driver_graph: tuple[Graph, Observer]) -> None:
    graph, observer = driver_graph
    start = time.monotonic()
    observer.wait_for(lambda: time.monotonic() - start > 30.0, 40.0, '30 s of juggling')
    with observer.lock:
        deviations = [m for t, m in observer.deviations if t >= start]
        phases = [m.phase for t, m in observer.balls if t >= start]
    assert len(deviations) >= 30
    dphi = np.degrees([m.delta_phi for m in deviations])
    dphid = np.degrees([m.delta_phi_dot for m in deviations])
    print(f'driver loop 30 s: delta_phi {dphi.mean():+.3f} +- {dphi.std():.3f} deg, '
          f'delta_phi_dot {dphid.mean():+.2f} +- {dphid.std():.2f} deg/s')
    series = ' '.join(f'({a:+.3f}, {b:+.2f})' for a, b in zip(dphi, dphid, strict=True))
    context = f'deviations [deg, deg/s]: {series}\n--- driver:\n{graph.log("driver")[-3000:]}' \
        f'\n--- commander:\n{graph.log("commander")[-3000:]}'
    # Within 1.5 times the sim_node run's bounds (0.1 deg, 1 deg/s).
    assert dphi.std() <= 0.15, context
    assert dphid.std() <= 1.5, context
    assert DROPPED not in phases, context
    print(check_traced_paths(observer, start, 'driver', 25))
