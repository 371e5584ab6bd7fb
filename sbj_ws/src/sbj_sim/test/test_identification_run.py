"""Identification runs from the plant, identified, and the closed-loop bias they remove."""

from pathlib import Path

import pytest
from sbj_analysis.identify import main as identify
from sbj_model import load_params, scaled
from sbj_sim.closed_loop import LoopConfig, run
from sbj_sim.identification_run import record_identification_runs
from sbj_sim.simulate import load_tables

NOMINAL = load_params()
TRUE = scaled(NOMINAL, m1=1.05, m2=0.95, m3=1.05, c_d=0.95)


def test_identified_tables_reduce_the_bias(tmp_path: Path) -> None:
    bags = record_identification_runs(TRUE, tmp_path / 'runs', duration_s=15.0)
    assert len(bags) == 3 and all((b / 'metadata.yaml').exists() for b in bags)
    identified_file = tmp_path / 'identified.yaml'
    assert identify([str(b) for b in bags] + ['-o', str(identified_file)]) == 0
    identified = load_params(identified_file)
    bias = {}
    for name, planning in (('nominal', NOMINAL), ('identified', identified)):
        tables = load_tables(planning, [20.0], tmp_path / name, quiet=True)
        summary = run(planning, TRUE, tables, LoopConfig(duration_s=20.0, ball=False)).summary
        bias[name] = abs(summary['delta_phi_dot_mean_deg_s'])
    assert bias['identified'] < 0.5 * bias['nominal'], bias


def test_identification_run_refuses_a_used_folder(tmp_path: Path) -> None:
    (tmp_path / 'x').write_text('')
    with pytest.raises(FileExistsError, match='not empty'):
        record_identification_runs(TRUE, tmp_path)
