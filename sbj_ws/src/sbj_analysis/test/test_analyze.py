"""analyze on a synthetic bag with every topic: the report equals the injected values."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sbj_analysis.analyze import main
from sbj_analysis.synthetic import JugglingTruth, write_juggling_bag

# The stated tolerance of report vs injected values: far below the table grid (1/6 deg, 1 deg/s).
TOL_DELTA_PHI_DEG = 1e-4
TOL_DELTA_PHI_DOT_DEG_S = 5e-3
NODE_ERROR_INDEX = 5
NODE_ERROR = (math.radians(0.1), 0.0)


@pytest.fixture(scope='module')
def analysed(tmp_path_factory: pytest.TempPathFactory) -> tuple[JugglingTruth, dict[str, Any],
                                                                 Path, str]:
    root = tmp_path_factory.mktemp('juggling')
    truth = write_juggling_bag(root / 'bag', node_errors={NODE_ERROR_INDEX: NODE_ERROR})
    out = root / 'analysis'
    import contextlib
    import io

    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        assert main([str(root / 'bag'), '--out', str(out), '--animate',
                     '--animate-seconds', '1']) == 0
    report = json.loads((out / 'report.json').read_text())
    return truth, report, out, stdout.getvalue()


def _push_window(truth: JugglingTruth) -> set[int]:
    assert truth.push_index is not None and truth.push_half_swings is not None
    return set(range(truth.push_index, truth.push_index + truth.push_half_swings))


def test_statistics_equal_the_injected_deviations(analysed: Any) -> None:
    truth, report, _, _ = analysed
    excluded = _push_window(truth)
    rows = {round(s['amplitude_deg'], 6): s for s in report['statistics']}
    amplitudes = sorted({round(math.degrees(i.amplitude), 6) for i in truth.impacts})
    assert sorted(rows) == amplitudes
    for amplitude in amplitudes:
        members = [i for i in truth.impacts
                   if round(math.degrees(i.amplitude), 6) == amplitude and i.index not in excluded]
        row = rows[amplitude]
        assert row['impacts'] == len(members)
        phi = np.degrees([i.delta_phi for i in members])
        phi_dot = np.degrees([i.delta_phi_dot for i in members])
        assert row['mean_delta_phi_deg'] == pytest.approx(phi.mean(), abs=TOL_DELTA_PHI_DEG)
        assert row['std_delta_phi_deg'] == pytest.approx(phi.std(ddof=1), abs=TOL_DELTA_PHI_DEG)
        assert row['mean_delta_phi_dot_deg_s'] == pytest.approx(phi_dot.mean(),
                                                                abs=TOL_DELTA_PHI_DOT_DEG_S)
        assert row['std_delta_phi_dot_deg_s'] == pytest.approx(phi_dot.std(ddof=1),
                                                               abs=TOL_DELTA_PHI_DOT_DEG_S)
        assert math.radians(row['mean_delta_phi_deg']) == pytest.approx(row['mean_delta_phi'])
    assert sum(r['excluded'] for r in report['statistics']) == len(excluded)


def test_each_recomputed_deviation_matches_the_injected_one(analysed: Any) -> None:
    truth, report, _, _ = analysed
    rows = {r['index']: r for r in report['deviation']['impacts']}
    assert sorted(rows) == [i.index for i in truth.impacts]
    for impact in truth.impacts:
        row = rows[impact.index]
        assert row['side'] == impact.side
        assert math.degrees(row['delta_phi'] - impact.delta_phi) == pytest.approx(
            0.0, abs=TOL_DELTA_PHI_DEG)
        tolerance = TOL_DELTA_PHI_DOT_DEG_S if impact.index not in _push_window(truth) else 0.03
        assert math.degrees(row['delta_phi_dot'] - impact.delta_phi_dot) == pytest.approx(
            0.0, abs=tolerance)


def test_comparison_with_the_node_flags_the_wrong_value(analysed: Any) -> None:
    _, report, _, _ = analysed
    deviation = report['deviation']
    comparison = deviation['comparison']
    assert deviation['tolerance']['delta_phi_deg'] == pytest.approx(0.005)
    assert deviation['tolerance']['delta_phi_dot_deg_s'] == pytest.approx(0.03)
    assert comparison['compared'] == len(deviation['impacts'])
    assert comparison['exceeding'] == 1
    assert comparison['agree'] is False
    bad = [r for r in deviation['impacts'] if not r['within_tolerance']]
    assert [r['index'] for r in bad] == [NODE_ERROR_INDEX]
    assert bad[0]['difference_delta_phi'] == pytest.approx(NODE_ERROR[0], abs=1e-7)
    assert comparison['max_abs_difference_delta_phi'] == pytest.approx(NODE_ERROR[0], abs=1e-7)
    others = [r for r in deviation['impacts'] if r['index'] != NODE_ERROR_INDEX]
    assert max(abs(r['difference_delta_phi']) for r in others) < math.radians(0.005)


def test_push_recovery_amplitude_drops_and_service(analysed: Any) -> None:
    truth, report, _, _ = analysed
    (push,) = report['pushes']
    assert push['source'] == 'deviation jump'
    assert push['onset_index'] == truth.push_index
    assert push['half_swings'] == truth.push_half_swings
    assert push['delta_phi_deg'] == pytest.approx(3.9, abs=0.01)
    assert push['delta_phi_dot_deg_s'] == pytest.approx(-53.5, abs=0.1)

    drops = report['drops']
    assert drops['count'] == 1
    assert drops['events'][0]['impacts'] == truth.drop_impacts
    assert drops['events'][0]['time'] == pytest.approx(truth.drop_time, abs=1e-6)

    latency = report['service']['latency']
    assert latency['count'] == len(truth.latencies)
    assert latency['p50'] == pytest.approx(np.percentile(truth.latencies, 50), abs=1e-6)
    assert latency['p99'] == pytest.approx(np.percentile(truth.latencies, 99), abs=1e-6)
    assert latency['max'] == pytest.approx(max(truth.latencies), abs=1e-6)
    assert report['service']['fallbacks'] == len(truth.fallback_reasons)
    assert report['service']['last_fallback_reason'] == truth.fallback_reasons[-1]
    assert [e['reason'] for e in report['service']['fallback_events']] == truth.fallback_reasons

    steps = [s for s in report['amplitude']['steps'] if s['kind'] == 'active']
    assert len(steps) == 1
    assert (steps[0]['before_deg'], steps[0]['after_deg']) == pytest.approx((20.0, 21.0))
    assert steps[0]['time'] == pytest.approx(truth.active_step_time, abs=1e-3)
    assert steps[0]['half_swings_to_settle'] is not None
    assert report['amplitude']['peaks']['count'] >= len(truth.impacts) - 2
    assert report['missing'] == []


def test_reports_and_plots_are_written(analysed: Any) -> None:
    _, report, out, stdout = analysed
    markdown = (out / 'report.md').read_text()
    assert stdout == markdown
    assert '## Tracking at the nominal impacts (paper Section V.A)' in markdown
    assert '| 20.00 |' in markdown and '| 21.00 |' in markdown
    for name in ('fig4_nominal_vs_measured.png', 'fig5_paddle_trajectories.png',
                 'fig6_push_response.png', 'deviation_histograms.png', 'amplitude_sweep.png',
                 'animation.gif'):
        assert name in report['plots']
        assert (out / name).stat().st_size > 1000
    assert (out / 'animation.gif').read_bytes()[:6] == b'GIF89a'
    assert not list(out.glob('.*.tmp'))


def test_the_latencies_are_written_for_the_offline_loop(analysed: Any) -> None:
    _, report, out, _ = analysed
    lines = (out / 'latency_s.txt').read_text().splitlines()
    assert lines[0].startswith('# ')
    values = [float(line) for line in lines[1:]]
    assert values == pytest.approx([x['latency'] for x in report['service']['latencies']])
    assert values and all(0.0 < v < 0.05 for v in values)
