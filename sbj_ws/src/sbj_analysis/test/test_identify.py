"""identify recovers the identifiable combinations of a mismatched true robot from its bags."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sbj_analysis.identification import RATIOS, combinations, verify_combination_map
from sbj_analysis.identify import main
from sbj_analysis.synthetic import IdentificationRun, write_identification_bag
import sbj_model

#: The true robot: masses, inertias and damping off the nominal by uneven factors.
TRUE_FACTORS = {'m1': 1.05, 'm2': 0.95, 'm3': 1.05, 'c_d': 0.95, 'I1': 1.03, 'I3': 0.97}
RUNS = [IdentificationRun(0.02, math.radians(22.0), 20.0),
        IdentificationRun(0.09, math.radians(24.0), 20.0),
        IdentificationRun(0.16, math.radians(21.0), 20.0)]


@pytest.fixture(scope='module')
def identified(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, dict[str, Any], Path]:
    root = tmp_path_factory.mktemp('identification')
    nominal = sbj_model.load_params()
    true = sbj_model.scaled(nominal, **TRUE_FACTORS)
    bags = [write_identification_bag(root / f'held_{n}', true, run, seed=n)
            for n, run in enumerate(RUNS)]
    out = root / 'params.yaml'
    assert main([*map(str, bags), '-o', str(out)]) == 0
    report = json.loads(out.with_name('params.identification.json').read_text())
    return true, report, out


def test_identifiable_combinations_within_two_percent(identified: Any) -> None:
    true, report, _ = identified
    truth = combinations(true.as_dict())
    identified_by_data = [name for name, r in report['ratios'].items() if r['identified_by_data']]
    assert {'A0/K1', 'm3/K1', 'K2/K1', 'c_d/K1'} <= set(identified_by_data)
    for name in identified_by_data:
        numerator, denominator, _ = RATIOS[name]
        expected = truth[numerator] / (truth[denominator] if denominator else 1.0)
        assert report['ratios'][name]['fitted'] == pytest.approx(expected, rel=0.02), name
    # The fit also says how well: every error within three of its standard deviations.
    for name in identified_by_data:
        numerator, denominator, _ = RATIOS[name]
        expected = truth[numerator] / (truth[denominator] if denominator else 1.0)
        ratio = report['ratios'][name]
        assert abs(ratio['fitted'] / expected - 1.0) < 3.0 * ratio['relative_std'] + 1e-4
    assert report['fit']['converged']
    assert report['fit']['residual_std'] < 6e-5


def test_unidentifiable_direction_is_reported(identified: Any) -> None:
    _, report, _ = identified
    ident = report['identifiability']
    smallest = ident['combinations'][-1]
    assert smallest['structurally_identifiable'] is False
    assert ident['scale_direction_alignment'] > 0.999
    assert all(c['structurally_identifiable'] for c in ident['combinations'][:-1])
    physical = {p['name'] for p in ident['physical']['parameters']
                if p['individually_identifiable']}
    assert physical == {'l1', 'z0'}
    assert ident['physical']['rank'] == 6
    assert any('uniform scale' in u for u in report['unidentifiable'])
    # z0 = P / m3 is identifiable in principle but not from these swings: flagged, kept near seed.
    assert report['ratios']['z0']['identified_by_data'] is False


def test_written_file_loads_and_predicts_the_true_robot(identified: Any) -> None:
    true, _, out = identified
    params = sbj_model.load_params(out)
    nominal = sbj_model.load_params()
    f = sbj_model.dynamics_parametric()
    trajectory = sbj_model.nominal_trajectory(nominal, math.radians(20.0))
    errors: dict[str, list[float]] = {'seed': [], 'identified': []}
    for s, u in zip(trajectory.states[:-1], trajectory.controls, strict=True):
        reference = float(f(s, u, sbj_model.dynamics_vector(true))[1])
        for name, candidate in (('seed', nominal), ('identified', params)):
            errors[name].append(float(f(s, u, sbj_model.dynamics_vector(candidate))[1])
                                - reference)
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in errors.items()}
    # phi'' along the nominal juggling motion (moving paddle): ten times closer to the truth.
    assert rms['identified'] < 0.1 * rms['seed']


def test_combination_map_matches_sbj_model() -> None:
    assert verify_combination_map(sbj_model.load_params()) < 1e-12


def test_identify_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(tmp_path / 'missing_bag')]) == 1
    assert 'does not exist' in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main([])
    assert exit_info.value.code == 2
