"""The closed loop over real DDS: sim, deviation, tables and commander, each its own process."""

from __future__ import annotations

from collections.abc import Iterator
import math
from pathlib import Path
import time

from graph_harness import (
    AMPLITUDES_DEG,
    Graph,
    Observer,
    build_tables,
    check_traced_paths,
    observed_graph,
    ros2,
    start_planner,
)
import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

AMPLITUDE_LIST = '[' + ', '.join(f'{a:.1f}' for a in AMPLITUDES_DEG) + ']'
DROPPED = 2


def start_tables(graph: Graph) -> None:
    graph.start('tables', 'sbj_planner', 'table_server', '-p',
                f'amplitudes_deg:={AMPLITUDE_LIST}', '-p', 'build_missing:=false')


@pytest.fixture(scope='module')
def running(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Graph, Observer]]:
    build_tables(AMPLITUDES_DEG)
    with observed_graph(Path(tmp_path_factory.mktemp('graph_logs'))) as (graph, observer):
        start_planner(graph, AMPLITUDES_DEG)
        graph.start('sim', 'sbj_sim', 'sim_node', '-p', 'encoder_noise_deg:=0.01')
        observer.wait_for(lambda: bool(observer.balls), 90.0, 'the ball to be dropped in', graph)
        yield graph, observer


def test_juggles_60_s_at_20_deg(running: tuple[Graph, Observer]) -> None:
    _graph, observer = running
    start = time.monotonic()
    observer.wait_for(lambda: time.monotonic() - start > 60.0, 70.0, '60 s of juggling')
    with observer.lock:
        deviations = [m for t, m in observer.deviations if t >= start]
        phases = [m.phase for t, m in observer.balls if t >= start]
        impacts = [m.impacts for t, m in observer.balls]
    assert len(deviations) >= 62, f'only {len(deviations)} deviations in 60 s'
    dphi = np.degrees([m.delta_phi for m in deviations])
    dphid = np.degrees([m.delta_phi_dot for m in deviations])
    print(f'DDS loop 60 s: delta_phi {dphi.mean():+.3f} +- {dphi.std():.3f} deg, '
          f'delta_phi_dot {dphid.mean():+.2f} +- {dphid.std():.2f} deg/s, '
          f'ball impacts {impacts[-1]}')
    assert dphi.std() <= 0.1
    assert dphid.std() <= 1.0
    assert DROPPED not in phases
    assert impacts[-1] >= 60
    status = observer.status()
    assert status is not None and status.mode == 'juggling'
    # The trace: every impact from the sample to the sim (the times are the benchmark's).
    print(check_traced_paths(observer, start, 'sim', 55))


@pytest.mark.parametrize(('value', 'expected'), [
    ('45.0', 'Setting parameter failed: Parameter amplitude_deg out of range'),
    ('23.7', 'Setting parameter failed: no table for 23.7 deg; the tables cover 20, 21, 22, '
             '23, 24, 25 deg'),
    ('25', "Setting parameter failed: Wrong parameter type, expected 'Type.DOUBLE' got "
           "'Type.INTEGER'"),
])
def test_bad_amplitudes_are_refused(running: tuple[Graph, Observer], value: str,
                                    expected: str) -> None:
    _, observer = running
    result = ros2('param', 'set', '/sbj/commander', 'amplitude_deg', value)
    assert expected in result.stdout + result.stderr
    status = observer.status()
    assert status.target_amplitude_deg == pytest.approx(20.0)


def test_amplitude_steps_to_25_without_a_drop(running: tuple[Graph, Observer]) -> None:
    graph, observer = running
    result = ros2('param', 'set', '/sbj/commander', 'amplitude_deg', '25.0')
    assert result.stdout.strip() == 'Set parameter successful', result.stderr
    observer.wait_for(lambda: observer.status().active_amplitude_deg == pytest.approx(25.0),
                      90.0, 'the active amplitude to reach 25 deg', graph)
    with observer.lock:
        history = [(m.impact_count, m.active_amplitude_deg) for _, m in observer.statuses]
        phases = [m.phase for _, m in observer.balls]
    steps = [(count, amp) for (count, amp), (_, before) in zip(history[1:], history, strict=False)
             if amp != before]
    assert [round(amp, 6) for _, amp in steps] == [21.0, 22.0, 23.0, 24.0, 25.0]
    gaps = np.diff([count for count, _ in steps])
    assert np.all(gaps == 10), f'steps at impacts {steps}'
    assert DROPPED not in phases


def test_table_server_killed_then_restarted(running: tuple[Graph, Observer]) -> None:
    graph, observer = running
    before = observer.status().fallbacks
    graph.stop('tables')
    observer.wait_for(lambda: observer.status().fallbacks >= before + 3, 30.0,
                      'fallbacks while the table server is down', graph)
    assert 'table service not available' in observer.status().last_fallback_reason or \
        'table' in observer.status().last_fallback_reason
    start_tables(graph)
    count_at_restart = observer.status().impact_count

    def resumed() -> bool:
        status = observer.status()
        return status.impact_count >= count_at_restart + 8

    observer.wait_for(resumed, 60.0, 'juggling to go on after the restart', graph)
    settled = observer.status()
    observer.wait_for(lambda: observer.status().impact_count >= settled.impact_count + 5, 30.0,
                      'five more impacts')
    assert observer.status().fallbacks == settled.fallbacks, 'table feedback did not resume'
    assert 'ready' in graph.log('tables') or 'loaded' in graph.log('tables')
    assert math.isfinite(observer.status().active_amplitude_deg)
