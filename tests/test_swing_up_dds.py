"""The commander's swing_up mode over DDS: from 2 deg with the paddle alone, then juggling."""

from __future__ import annotations

from pathlib import Path
import time

from graph_harness import build_tables, observed_graph, start_planner
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]
DROPPED = 2


def test_swings_up_from_2_deg_and_juggles(tmp_path: Path) -> None:
    build_tables([20.0])
    with observed_graph(tmp_path) as (graph, observer):
        start_planner(graph, [20.0])
        graph.start('sim', 'sbj_sim', 'sim_node', '-p', 'start_amplitude_deg:=2.0')
        observer.wait_for(lambda: observer.status() is not None
                          and observer.status().mode == 'swing_up', 60.0,
                          'the swing-up to start', graph)
        started = time.monotonic()
        observer.wait_for(lambda: observer.status().mode == 'juggling', 90.0,
                          'the hand-over to juggling', graph)
        swing_up_s = time.monotonic() - started
        observer.wait_for(lambda: bool(observer.balls) and observer.balls[-1][1].impacts >= 5,
                          30.0, 'five ball impacts', graph)
        with observer.lock:
            phases = [m.phase for _, m in observer.balls]
        print(f'swing-up over DDS: {swing_up_s:.1f} s from 2 deg to juggling')
        assert swing_up_s < 60.0
        assert DROPPED not in phases
        assert 'swung up' in graph.log('commander')
