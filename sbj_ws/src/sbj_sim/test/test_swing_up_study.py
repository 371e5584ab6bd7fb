"""The paddle swing-up on the simulated plant: the task's goal, the limits, the hand-over."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from sbj_model import load_params
from sbj_sim.swing_up_study import GOAL_TIME_S, Case, StudySettings, main, run_case

PARAMS = load_params()


@pytest.mark.parametrize(('strategy', 'robot'), [('pumping', 'plus5'), ('optimal', 'minus5')])
def test_two_to_twenty_degrees_within_a_minute_on_a_perturbed_robot_with_noise(
        strategy: str, robot: str) -> None:
    result = run_case(PARAMS, Case(strategy, robot, noise_deg=0.01), StudySettings())
    assert result.success
    assert result.swing_up_time_s is not None and result.swing_up_time_s < GOAL_TIME_S
    # Measured: 28.8 s (pumping, +5 %) and 33.7 s (optimal, -5 %); 7.8 and 6.7 % a half-swing.
    assert result.swing_up_time_s < 40.0
    assert result.growth_per_half_swing > 1.06
    assert result.handover_true_deg is not None
    assert 19.7 <= result.handover_true_deg <= 20.0
    # The plans respect the limits: the plant's limiter never cuts in.
    assert result.clamps['position'] == 0 and result.clamps['velocity'] == 0
    assert result.clamps['acceleration'] <= 10
    assert result.clamps['stale'] == 0
    assert result.max_abs_u <= 0.98 * PARAMS.u_max + 1e-6
    assert PARAMS.z_p_min + 0.001 - 1e-9 <= result.z_min
    assert result.z_max <= PARAMS.z_p_max - 0.001 + 1e-9


def test_main_hands_over_to_table_juggling_without_stopping(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]
                                                            ) -> None:
    figure = tmp_path / 'swing_up.png'
    report = tmp_path / 'results.json'
    rc = main(['--strategies', 'pumping', '--robots', 'plus5', '--noise', '0.01',
               '--start-deg', '16', '--juggle', '6', '--no-ball', '-o', str(figure),
               '--json', str(report)])
    assert rc == 0
    assert '| pumping | plus5 | 0.01 |' in capsys.readouterr().out
    assert figure.stat().st_size > 10_000
    (result,) = json.loads(report.read_text(encoding='utf-8'))
    juggling = result['juggling']
    assert juggling['impacts'] == 6
    # The approach from the hand-over peak meets the first strike inside the paper's
    # interval (23), and table juggling keeps it there.
    assert max(abs(d) for d in juggling['delta_phi_deg']) < 0.5
    assert max(abs(d) for d in juggling['delta_phi_dot_deg_s']) < 3.5
    assert juggling['clamps']['position'] == 0 and juggling['clamps']['velocity'] == 0
    # From 16 deg there are no peaks between 3 and 15 deg to measure the growth on.
    assert result['growth_per_half_swing'] is None


def test_main_refuses_a_start_above_the_target() -> None:
    assert main(['--start-deg', '25']) == 2


@pytest.mark.parametrize('argv', [['--robots', 'heavy'], ['--strategies', 'random'],
                                  ['--noise', 'loud']])
def test_main_refuses_unknown_choices(argv: list[str]) -> None:
    with pytest.raises(SystemExit) as raised:
        main(argv)
    assert raised.value.code == 2
