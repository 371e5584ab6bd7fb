"""The critical-path trace: records of one impact joined, hops in path order, totals."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from sbj_analysis.trace import HOPS, TraceRecord, hop_table, join, records_of, render_hop_table

MS = 1_000_000
IMPACT = 1_700_000_000 * 1_000_000_000


def _impact_records(impact: int, plan_start: int, *, fallback: bool = False,
                    jitter: int = 0) -> list[TraceRecord]:
    commander = [('deviation_received', impact + 3 * MS), ('request_sent', impact + 4 * MS)]
    if fallback:
        commander += [('fallback', impact + 20 * MS), ('plan_published', impact + 21 * MS)]
    else:
        commander += [('answer_received', impact + 6 * MS), ('plan_published', impact + 7 * MS)]
    records = [
        TraceRecord('deviation', impact + jitter, 0, (('sample_measured', impact + MS),
                                                      ('sample_received', impact + 2 * MS),
                                                      ('deviation_published',
                                                       impact + 2 * MS + MS // 2))),
        TraceRecord('commander', impact, plan_start, tuple(commander)),
        TraceRecord('sim', 0, plan_start, (('plan_received', impact + 8 * MS),
                                           ('plan_queued', impact + 8 * MS + MS // 4))),
    ]
    if not fallback:
        records.append(TraceRecord('tables', impact - jitter, 0, (
            ('request_received', impact + 4 * MS + MS // 2), ('answer_ready', impact + 5 * MS))))
    return records


def test_the_records_of_an_impact_are_joined_and_the_plant_through_the_plan_start() -> None:
    records = []
    for k in range(5):
        impact = IMPACT + k * 900 * MS
        records += _impact_records(impact, impact + 40 * MS, jitter=300 if k % 2 else 0)
    paths = join(reversed(records))
    assert len(paths) == 5
    assert all(sorted(p.nodes) == ['commander', 'deviation', 'sim', 'tables'] for p in paths)
    assert [h for h in HOPS if h in paths[0].times] == [h for h in HOPS if h != 'fallback']
    table = hop_table(paths)
    assert table['complete'] == 5 and table['fallbacks'] == 0
    assert table['to_plant']['p50'] == pytest.approx(0.008)
    assert table['to_plan']['max'] == pytest.approx(0.007)
    pairs = [(row['from'], row['to']) for row in table['hops']]
    assert pairs[0] == ('impact', 'sample_measured')
    assert pairs[-1] == ('plan_received', 'plan_queued')
    assert len(pairs) == 11
    lines = render_hop_table(table)
    assert lines[-1].startswith('| **impact -> plan received by the plant** | total | 5 | 8.00')


def test_a_fallback_and_an_unmatched_plant_record_are_told_apart() -> None:
    records = _impact_records(IMPACT, IMPACT + 40 * MS, fallback=True)
    records.append(TraceRecord('sim', 0, IMPACT + 77 * MS, (('plan_received', IMPACT),)))
    paths = join(records)
    assert len(paths) == 1 and paths[0].fell_back
    table = hop_table(paths)
    assert table['fallbacks'] == 1
    assert ('request_sent', 'fallback') in [(r['from'], r['to']) for r in table['hops']]
    assert paths[0].nodes.count('sim') == 1


def test_messages_with_hops_and_times_of_other_lengths_are_skipped() -> None:
    def stamp(ns: int) -> SimpleNamespace:
        return SimpleNamespace(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    good = SimpleNamespace(node='tables', header=SimpleNamespace(stamp=stamp(IMPACT)),
                           plan_start=stamp(0), hops=['request_received'],
                           times=[stamp(IMPACT + MS)])
    bad = SimpleNamespace(node='tables', header=SimpleNamespace(stamp=stamp(IMPACT)),
                          plan_start=stamp(0), hops=['request_received', 'answer_ready'],
                          times=[stamp(IMPACT + MS)])
    assert records_of([good, bad]) == [TraceRecord('tables', IMPACT, 0,
                                                   (('request_received', IMPACT + MS),))]
