"""Online re-planning in the commander over DDS: juggling with feedback=online."""

from __future__ import annotations

from pathlib import Path
import time

from graph_harness import build_tables, observed_graph
import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]
DROPPED = 2


def test_juggles_with_online_feedback(tmp_path: Path) -> None:
    build_tables([20.0])
    with observed_graph(tmp_path) as (graph, observer):
        graph.start('tables', 'sbj_planner', 'table_server', '-p', 'amplitudes_deg:=[20.0]',
                    '-p', 'build_missing:=false')
        graph.start('deviation', 'sbj_planner', 'deviation_node')
        graph.start('commander', 'sbj_planner', 'commander_node', '-p',
                    'amplitudes_deg:=[20.0]', '-p', 'feedback:=online')
        # The online commander compiles its two problems first (about 12 s here): the robot
        # is released once it is up, else the free swing has decayed towards 18 deg by then,
        # 2 deg outside what the tables and the online solve correct.
        observer.wait_for(lambda: 'commander node up' in graph.log('commander'), 120.0,
                          'the commander to come up', graph)
        graph.start('sim', 'sbj_sim', 'sim_node', '-p', 'encoder_noise_deg:=0.01')
        observer.wait_for(lambda: bool(observer.balls), 120.0, 'the ball', graph)
        start = time.monotonic()
        observer.wait_for(lambda: time.monotonic() - start > 20.0, 30.0, '20 s of juggling')
        with observer.lock:
            deviations = [m for t, m in observer.deviations if t >= start]
            phases = [m.phase for _, m in observer.balls]
        status = observer.status()
        dphi = np.degrees([m.delta_phi for m in deviations])
        dphid = np.degrees([m.delta_phi_dot for m in deviations])
        print(f'online over DDS: delta_phi {dphi.mean():+.3f} +- {dphi.std():.3f} deg, '
              f'delta_phi_dot {dphid.mean():+.2f} +- {dphid.std():.2f} deg/s, '
              f'{status.fallbacks} fallbacks of {status.impact_count}')
        assert status.feedback == 'online'
        assert len(deviations) >= 20
        assert dphi.std() <= 0.1 and dphid.std() <= 1.0
        assert DROPPED not in phases
