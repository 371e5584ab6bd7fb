"""The one juggling controller over DDS: the same as offline, and its fallbacks as offline."""

from __future__ import annotations

import math
from pathlib import Path
import time

from graph_harness import build_tables, observed_graph, ros2, start_planner
import numpy as np
import pytest
from sbj_model import load_params, scaled
from sbj_sim.closed_loop import LoopConfig, run
from sbj_sim.simulate import load_tables

pytestmark = [pytest.mark.ros, pytest.mark.slow]
DROPPED = 2
ROBOT = {'m1': 1.05, 'm2': 0.95, 'm3': 1.05, 'c_d': 0.95}
SCALE = ','.join(f'{k}={v}' for k, v in ROBOT.items())
SEED = 3
JUGGLE_S = 40.0
STEP_AT_IMPACT = 16


def _modes(statuses: list) -> list[str]:
    modes: list[str] = []
    for status in statuses:
        if not modes or modes[-1] != status.mode:
            modes.append(status.mode)
    return modes


def test_offline_and_over_dds_the_same_scenario_goes_the_same_way(tmp_path: Path) -> None:
    """+-5 % robot, seed, encoder noise, a step to 21 deg: modes, fallbacks and statistics."""
    build_tables([20.0, 21.0])
    with observed_graph(tmp_path) as (graph, observer):
        start_planner(graph, [20.0, 21.0])
        graph.start('sim', 'sbj_sim', 'sim_node', '-p', f'scale:={SCALE}', '-p',
                    f'seed:={SEED}', '-p', 'encoder_noise_deg:=0.01')
        observer.wait_for(lambda: observer.status() is not None
                          and observer.status().impact_count >= STEP_AT_IMPACT, 120.0,
                          f'{STEP_AT_IMPACT} impacts of juggling', graph)
        first = observer.status()
        result = ros2('param', 'set', '/sbj/commander', 'amplitude_deg', '21.0')
        assert result.stdout.strip() == 'Set parameter successful', result.stderr
        observer.wait_for(lambda: observer.status().impact_count >= 42, 60.0,
                          '42 impacts', graph)
        with observer.lock:
            statuses = [m for _, m in observer.statuses]
            deviations = {m.impact_index: m for _, m in observer.deviations}
            phases = [m.phase for _, m in observer.balls]
    assert first.mode == 'juggling'
    dds_modes = _modes(statuses)
    dds_reasons = sorted({s.last_fallback_reason for s in statuses if s.last_fallback_reason})
    final = statuses[-1]
    measured = [deviations[i] for i in sorted(deviations) if 1 <= i <= 41]
    dds_dphi = np.degrees([m.delta_phi for m in measured])
    dds_dphid = np.degrees([m.delta_phi_dot for m in measured])

    params = load_params()
    tables = load_tables(params, [20.0, 21.0], None, quiet=True)
    flight = 0.5 * 1.875
    offline = run(params, scaled(params, **ROBOT), tables, LoopConfig(
        duration_s=JUGGLE_S, seed=SEED, encoder_noise_deg=0.01,
        amplitude_steps=((STEP_AT_IMPACT * flight, 21.0),)))
    records = [r for r in offline.records if 1 <= r.index <= 41]
    off_dphi = np.degrees([r.delta_phi for r in records])
    off_dphid = np.degrees([r.delta_phi_dot for r in records])
    print(f'DDS:     modes {dds_modes}, fallbacks {final.fallbacks} {dds_reasons}, '
          f'delta_phi {dds_dphi.mean():+.3f} +- {dds_dphi.std():.3f} deg, delta_phi_dot '
          f'{dds_dphid.mean():+.2f} +- {dds_dphid.std():.2f} deg/s')
    print(f'offline: modes {offline.summary["modes"]}, fallbacks '
          f'{offline.summary["fallbacks"]} {offline.summary["fallback_reasons"]}, delta_phi '
          f'{off_dphi.mean():+.3f} +- {off_dphi.std():.3f} deg, delta_phi_dot '
          f'{off_dphid.mean():+.2f} +- {off_dphid.std():.2f} deg/s')
    # The status starts in 'waiting', latched with depth 1: the observer sees that first
    # status only if it matched before the commander aligned. The offline run reports the
    # changes from it.
    after_start = dds_modes[1:] if dds_modes[0] == 'waiting' else dds_modes
    assert after_start == offline.summary['modes'] == ['approach', 'juggling']
    assert final.fallbacks == offline.summary['fallbacks'] == 0, dds_reasons
    assert final.active_amplitude_deg == pytest.approx(21.0)
    assert math.degrees(offline.records[-1].amplitude) == pytest.approx(21.0)
    assert len(measured) >= 38 and len(records) == 41
    assert DROPPED not in phases and offline.summary['drops'] == 0
    # Within the noise of two runs of 40 impacts (two noise realisations, two alignments).
    assert abs(dds_dphi.std() - off_dphi.std()) <= 0.05
    assert abs(dds_dphid.std() - off_dphid.std()) <= 0.4
    assert abs(dds_dphid.mean() - off_dphid.mean()) <= 0.4
    assert abs(dds_dphi.mean() - off_dphi.mean()) <= 0.05


def test_an_online_miss_is_answered_by_the_table_not_the_nominal_motion(
        tmp_path: Path) -> None:
    build_tables([20.0])
    with observed_graph(tmp_path) as (graph, observer):
        start_planner(graph, [20.0], '-p', 'feedback:=online', '-p', 'online_budget_s:=0.0')
        graph.start('sim', 'sbj_sim', 'sim_node', '-p', 'encoder_noise_deg:=0.01')
        observer.wait_for(lambda: observer.status() is not None
                          and observer.status().impact_count >= 12, 150.0,
                          '12 impacts of juggling', graph)
        start = time.monotonic()
        observer.wait_for(lambda: time.monotonic() - start > 5.0, 10.0, '5 s more')
        status = observer.status()
        with observer.lock:
            phases = [m.phase for _, m in observer.balls]
            reasons = {m.last_fallback_reason.split(':')[0] for _, m in observer.statuses
                       if m.last_fallback_reason}
        log = graph.log('commander')
    print(f'online budget 0: {status.online_misses} misses, {status.table_answers} table '
          f'answers, {status.online_answers} online, {status.fallbacks} fallbacks')
    assert status.feedback == 'online'
    assert status.online_answers == 0
    assert status.online_misses >= 12
    # Every miss asked the table (interpolated): answered by it, or (the solve of up to 10
    # iterations plus the request past the deadline on a loaded machine) late, never
    # anything else; the one in flight at the end aside.
    assert status.table_answers + status.fallbacks >= status.online_misses - 1
    assert status.table_answers >= status.online_misses // 2
    # Every reason the status gave: the online misses, and the late table answers after them
    # (the last reason alone is no test: the next impact's online miss replaces a late one).
    assert reasons <= {'online solve missed', 'table answer late',
                       'table answer missed its deadline'}, reasons
    assert 'online solve missed' in log
    assert DROPPED not in phases
