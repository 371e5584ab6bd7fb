"""The compiled route of the table build gives the tables of the uncompiled (SX) route."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from sbj_model import compiled_code, load_params, transition_problem
from sbj_model.compiled_code import CompiledCodeWarning
from sbj_planner import tables

PARAMS = load_params()

needs_compiler = pytest.mark.skipif(compiled_code.c_compiler() is None,
                                    reason='needs a C compiler')


@needs_compiler
@pytest.mark.parametrize('amplitude_deg', [20.0, 29.0])
def test_compiled_and_uncompiled_builds_agree(amplitude_deg: float) -> None:
    # 3 x 3 over the paper's spans: the centre, the edges and the relaxed corners at 20 deg.
    grid = tables.DeviationGrid.uniform(n_phi=3, n_phi_dot=3)
    amplitude = math.radians(amplitude_deg)
    compiled = tables.build(PARAMS, amplitude, grid=grid, compiled=True)
    plain = tables.build(PARAMS, amplitude, grid=grid, compiled=False)
    np.testing.assert_array_equal(compiled.relaxed, plain.relaxed)
    if amplitude_deg == 20.0:
        assert compiled.relaxed.any(), 'the 20 deg grid has relaxed corners to compare'
    # Exact entries meet the boundary in both; relaxed ones reach the same optimum.
    np.testing.assert_allclose(compiled.final_error, plain.final_error, atol=1e-7)
    np.testing.assert_allclose(compiled.states, plain.states, atol=1e-6)
    np.testing.assert_allclose(compiled.controls, plain.controls, atol=1e-4)
    np.testing.assert_allclose(compiled.cost, plain.cost, rtol=1e-7)
    np.testing.assert_allclose(compiled.nominal_controls, plain.nominal_controls, atol=1e-6)


def test_without_a_compiler_the_build_warns_and_uses_the_sx_functions(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(compiled_code, 'c_compiler', lambda: None)
    monkeypatch.setenv(compiled_code.CACHE_ENV, str(tmp_path))
    # N = 17: no other test builds this NLP, so the process cache cannot answer first.
    with pytest.warns(CompiledCodeWarning, match='no C compiler.*uncompiled'):
        problem = transition_problem(PARAMS, math.radians(25.0), n_intervals=17, compiled=True)
    reference = transition_problem(PARAMS, math.radians(25.0), n_intervals=17)
    start = problem.constants.state_after_left_strike
    solution, expected = problem.solve(start), reference.solve(start)
    assert solution.success
    np.testing.assert_allclose(solution.controls, expected.controls, atol=1e-9)
    assert not list(tmp_path.iterdir()), 'nothing compiled without a compiler'
