"""The offline closed loop in short form; the full figures are in docs/benchmarks.md."""

import json
import math
from pathlib import Path

import pytest
from sbj_model import load_params, scaled
from sbj_sim.closed_loop import LoopConfig, LoopError, Push, push_for_deviation, run
from sbj_sim.latency import LatencyError, LatencyModel
from sbj_sim.simulate import load_tables, main

PARAMS = load_params()
MISMATCH = {'m1': 1.05, 'm2': 0.95, 'm3': 1.05, 'c_d': 0.95}
REVERSED = {k: 2.0 - v for k, v in MISMATCH.items()}


@pytest.fixture(scope='module')
def tables():
    return load_tables(PARAMS, [20.0, 25.0, 30.0], None, quiet=True)


@pytest.mark.parametrize('mismatch', [MISMATCH, REVERSED], ids=['paper', 'reversed'])
def test_tracking_at_20_deg_with_a_mismatched_robot(tables, mismatch):
    # The paper's V.A: 60 s at 20 deg (64 impacts), here on a +-5 % robot with encoder noise.
    result = run(PARAMS, scaled(PARAMS, **mismatch), tables,
                 LoopConfig(duration_s=60.0, encoder_noise_deg=0.01, bias_gain=0.3))
    s = result.summary
    assert s['impacts'] >= 63
    assert s['drops'] == 0 and s['ball_impacts'] >= 55
    assert s['fallbacks'] == 0 and s['modes'] == ['approach', 'juggling']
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


def test_late_and_lost_answers_fall_back_as_often_as_drawn_and_the_ball_stays_up(tables):
    latency = LatencyModel('normal', value_s=0.008, spread_s=0.002, late_fraction=0.1,
                           loss_fraction=0.05)
    result = run(PARAMS, PARAMS, tables, LoopConfig(duration_s=60.0, latency=latency,
                                                    encoder_noise_deg=0.01, seed=5))
    s = result.summary
    late, lost = s['table_answers_late'], s['table_answers_lost']
    # Every late or lost draw falls back, and nothing else does. The deadline tick (every
    # publish period, as the commander's timer) names an answer more than a tick late, and
    # every lost one, 'missed its deadline'; one that comes between deadline and tick 'late'.
    reasons = s['fallback_reasons']
    assert set(reasons) <= {'table answer late', 'table answer missed its deadline'}
    # The run may end with the last request still open (asked, neither answered nor due).
    open_requests = s['table_requests'] - s['table_answers'] - s['fallbacks']
    assert open_requests in (0, 1)
    assert sum(reasons.values()) == s['fallbacks']
    assert late + lost - open_requests <= s['fallbacks'] <= late + lost
    assert reasons.get('table answer missed its deadline', 0) >= lost - open_requests
    assert abs(late / s['table_requests'] - 0.1) <= 0.08
    assert abs(lost / s['table_requests'] - 0.05) <= 0.06
    nominal = [r for r in result.records if r.source == 'nominal']
    assert len(nominal) == late + lost
    assert s['drops'] == 0 and s['modes'] == ['approach', 'juggling']


def test_latency_models_parse_and_refuse_with_the_forms_they_take(tmp_path):
    assert LatencyModel.parse('fixed:8').value_s == pytest.approx(0.008)
    normal = LatencyModel.parse('normal:6,1.5', late_fraction=0.2)
    assert (normal.value_s, normal.spread_s, normal.late_fraction) == pytest.approx(
        (0.006, 0.0015, 0.2))
    measured = tmp_path / 'latency_s.txt'
    measured.write_text('# impact to trajectory [s]\n0.011\n0.013\n\n0.020\n')
    model = LatencyModel.parse(f'file:{measured}')
    rng = __import__('numpy').random.default_rng(0)
    assert {model.draw(rng) for _ in range(50)} == {0.011, 0.013, 0.020}
    for bad in ('gauss:1', 'fixed:', 'normal:1', f'file:{tmp_path / "none.txt"}'):
        with pytest.raises(LatencyError, match=r'fixed:MS|cannot read'):
            LatencyModel.parse(bad)
    measured.write_text('0.01\nfast\n')
    with pytest.raises(LatencyError, match=r":2: 'fast' is not a latency"):
        LatencyModel.parse(f'file:{measured}')
    with pytest.raises(LatencyError, match='late_fraction'):
        LatencyModel(late_fraction=1.5)


def test_a_step_to_an_amplitude_without_a_table_is_refused_before_the_run(tables):
    with pytest.raises(LoopError, match='no table for 23 deg; the tables cover 20, 25, 30'):
        run(PARAMS, PARAMS, tables, LoopConfig(duration_s=5.0, amplitude_steps=((1.0, 23.0),)))
