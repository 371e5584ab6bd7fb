"""The offline closed loop in short form; the full figures are in docs/benchmarks.md."""

import json
import math
from pathlib import Path

import pytest
from sbj_model import load_params, scaled
from sbj_sim.closed_loop import LoopConfig, Push, push_for_deviation, run
from sbj_sim.simulate import load_tables, main

PARAMS = load_params()
MISMATCH = {'m1': 1.05, 'm2': 0.95, 'm3': 1.05, 'c_d': 0.95}
REVERSED = {k: 2.0 - v for k, v in MISMATCH.items()}


@pytest.fixture(scope='module')
def tables():
    return load_tables(PARAMS, [20.0, 25.0, 30.0], None, quiet=True)


@pytest.mark.parametrize('mismatch', [MISMATCH, REVERSED], ids=['paper', 'reversed'])
def test_tracking_at_20_deg_with_a_mismatched_robot(tables, mismatch):
    result = run(PARAMS, scaled(PARAMS, **mismatch), tables,
                 LoopConfig(duration_s=25.0, encoder_noise_deg=0.01, bias_gain=0.3))
    s = result.summary
    assert s['impacts'] >= 26
    assert s['drops'] == 0 and s['ball_impacts'] >= 20
    assert s['delta_phi_std_deg'] <= 0.1
    assert s['delta_phi_dot_std_deg_s'] <= 1.2
    assert abs(s['delta_phi_dot_mean_deg_s']) <= 1.0
    assert s['paddle_clamps']['position'] == 0 and s['paddle_clamps']['velocity'] == 0


def test_push_of_section_vc_is_rejected_within_30_half_swings(tables):
    push = Push(5.0, math.radians(3.9), math.radians(-53.5))
    result = run(PARAMS, PARAMS, tables, LoopConfig(duration_s=40.0, ball=False,
                                                     pushes=(push,)))
    after = [r for r in result.records if r.time > result.summary['push_times'][0]]
    assert math.degrees(after[0].delta_phi) == pytest.approx(3.9, abs=0.3)
    assert math.degrees(after[0].delta_phi_dot) == pytest.approx(-53.5, abs=3.0)
    recovery = result.summary['recovery_half_swings'][0]
    assert recovery is not None and recovery <= 30


@pytest.mark.parametrize('amplitude_deg', [20.0, 25.0, 30.0])
def test_juggles_at_several_amplitudes(tables, amplitude_deg):
    result = run(PARAMS, PARAMS, tables, LoopConfig(amplitude_deg=amplitude_deg,
                                                     duration_s=12.0))
    assert result.summary['drops'] == 0
    assert result.summary['ball_impacts'] >= 8


def test_push_for_deviation_inverts_the_free_swing():
    period, lead = 1.875, 0.1
    dphi, dphid = push_for_deviation(period, lead, 0.05, -0.9)
    w = 2 * math.pi / period
    c, s = math.cos(w * lead), math.sin(w * lead)
    assert c * dphi + s / w * dphid == pytest.approx(0.05)
    assert -w * s * dphi + c * dphid == pytest.approx(-0.9)


def test_simulate_cli_writes_a_report(tables, tmp_path: Path, capsys):
    report = tmp_path / 'out.json'
    assert main(['--duration-s', '8', '--scale', 'm1=1.05', '--report', str(report),
                 '--plot', str(tmp_path / 'out.png'), '--quiet']) == 0
    content = json.loads(report.read_text())
    assert set(content) == {'summary', 'impacts', 'config'}
    first = content['impacts'][0]
    assert {'time', 'side', 'delta_phi', 'delta_phi_dot', 'table_indices', 'relaxed',
            'clamped', 'ball_impact_x', 'ball_dropped'} <= set(first)
    assert content['summary']['drops'] == 0
    assert (tmp_path / 'out.png').stat().st_size > 10_000
    assert 'delta_phi_dot' in capsys.readouterr().out


@pytest.mark.parametrize(('argv', 'message'), [
    (['--scale', 'm9=1.1'], 'm9'),
    (['--amplitude-deg', '23.7'], 'no table for 23.7 deg'),
    (['--true-params', '/nonexistent.yaml'], 'nonexistent'),
])
def test_simulate_cli_bad_input(argv, message, capsys):
    assert main([*argv, '--duration-s', '2', '--quiet']) == 1
    assert message in capsys.readouterr().err


def test_swing_up_from_2_deg_with_the_paddle_then_juggle(tables):
    result = run(PARAMS, scaled(PARAMS, **MISMATCH), tables,
                 LoopConfig(duration_s=8.0, swing_up_from_deg=2.0, encoder_noise_deg=0.01))
    s = result.summary
    assert s['swing_up_time_s'] is not None and s['swing_up_time_s'] <= 60.0
    assert s['drops'] == 0 and s['ball_impacts'] >= 4
    assert s['paddle_clamps']['position'] == 0 and s['paddle_clamps']['velocity'] == 0


def test_online_replanning_answers_in_time_and_recovers_faster(tables):
    push = Push(3.0, math.radians(3.9), math.radians(-53.5))
    online = run(PARAMS, PARAMS, tables, LoopConfig(duration_s=25.0, ball=False,
                                                     feedback='online', pushes=(push,)))
    table = run(PARAMS, PARAMS, tables, LoopConfig(duration_s=25.0, ball=False,
                                                    pushes=(push,)))
    timing = online.summary['online']['timing']
    assert online.summary['online']['answers'] >= 20
    assert timing['deadline_missed'] + timing['failed'] <= 2
    assert online.summary['recovery_half_swings'][0] < table.summary['recovery_half_swings'][0]
