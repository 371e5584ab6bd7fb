"""report.json and report.md: the schema of docs/analysis.md, written atomically."""

from __future__ import annotations

from collections.abc import Mapping
import json
import math
import os
from pathlib import Path
import tempfile
from typing import Any

import numpy as np

from sbj_analysis.document import (
    Block,
    BulletList,
    Code,
    Figures,
    Heading,
    Item,
    Paragraph,
    Strong,
    Table,
    Text,
    bullets,
    to_markdown,
)
from sbj_analysis.trace import hop_table_block

SCHEMA = 'sbj_analysis.report/1'


def clean(value: Any) -> Any:
    """Return value with numpy scalars as Python numbers and NaN/inf as None (valid JSON)."""
    if isinstance(value, Mapping):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return [clean(v) for v in value.tolist()]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        number = float(value)
        return number if math.isfinite(number) else None
    return value


def write_atomic(path: Path, text: str) -> Path:
    """Write text to path through a temporary file in the same folder and os.replace."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent)
    try:
        with os.fdopen(fd, 'w', encoding='utf-8') as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _deg(value: float | None, digits: int = 3) -> str:
    if value is None or not math.isfinite(value):
        return '-'
    return f'{math.degrees(value):+.{digits}f}'


def _num(value: float | None, fmt: str = '.3f') -> str:
    if value is None or not math.isfinite(value):
        return '-'
    return format(value, fmt)


def _ms(value: float | None) -> str:
    return '-' if value is None or not math.isfinite(value) else f'{1000.0 * value:.2f}'


def _none_nan(value: Any) -> float:
    return math.nan if value is None else float(value)


def report_document(report: Mapping[str, Any]) -> list[Block]:
    """Return the report as document blocks: what report.md and report.html both show."""
    bag = report['bag']
    doc: list[Block] = [Heading(1, f'SBJ run analysis: {Path(bag["path"]).name}')]
    doc.append(bullets([
        ('bag: ', Code(bag['path']), f' (read by {bag["reader"]}; '
         f'{"complete" if bag["complete"] else "INCOMPLETE"})'),
        f'joint states: {bag["joint_states"]} samples over {_num(bag["duration"], ".2f")} s',
        f'times below are seconds since the first joint state '
        f'(t0 = {_num(bag["time_origin"], ".6f")} s ROS time)'], name='bag'))
    doc.append(Table(('topic', 'type', 'messages'), tuple(
        (Code(name), info['type'], str(info['count']))
        for name, info in sorted(bag['topics'].items())), name='topics'))
    doc.append(Heading(2, 'Missing or damaged'))
    if report['missing']:
        doc.append(bullets([(Strong(m['item']), f': {m["detail"]}') for m in report['missing']],
                           name='missing'))
    else:
        doc.append(Paragraph('Nothing missing: every topic of the graph is in the bag and the '
                             'storage is complete.'))
    if report['notes']:
        doc += [Paragraph('Notes:'), bullets(report['notes'], name='notes')]

    origin = _none_nan(bag['time_origin'])
    dev = report['deviation']
    doc += [Heading(2, 'Tracking at the nominal impacts (paper Section V.A)'),
            Paragraph(('Deviations recomputed from ', Code('/sbj/joint_states'),
                       f' at the {dev["impact_source"]} impact times (Hermite phi, linear phi\', '
                       'mirrored on the right); mean and sample standard deviation (ddof = 1); '
                       'impacts of a push recovery are excluded.'))]
    rows: list[tuple[Text, ...]] = [
        (f'{s["amplitude_deg"]:.2f}', str(s['impacts']), str(s['excluded']),
         _num(s['duration'], '.1f'), _deg(s['mean_delta_phi']), _deg(s['std_delta_phi']),
         _deg(s['mean_delta_phi_dot'], 2), _deg(s['std_delta_phi_dot'], 2))
        for s in report['statistics']]
    doc.append(Table(('amplitude [deg]', 'impacts', 'excluded', 'span [s]', 'mean Δφ [deg]',
                      'std Δφ [deg]', "mean Δφ' [deg/s]", "std Δφ' [deg/s]"),
                     tuple(rows) or (('-', '0', '-', '-', '-', '-', '-', '-'),),
                     name='statistics'))
    comp = dev['comparison']
    tol = dev['tolerance']
    doc.append(Heading(3, 'Deviation node against the recomputation'))
    if comp['compared']:
        verdict = 'agree' if comp['agree'] else 'DISAGREE'
        doc.append(Paragraph(
            f'{comp["compared"]} impacts compared: they {verdict} within the tolerance '
            f'|Δφ| <= {tol["delta_phi_deg"]:.4f} deg, |Δφ\'| <= '
            f'{tol["delta_phi_dot_deg_s"]:.3f} deg/s (1 % of the interval (23)); '
            f'max |node - recomputed| = {_deg(comp["max_abs_difference_delta_phi"], 5)} '
            f'deg and {_deg(comp["max_abs_difference_delta_phi_dot"], 4)} deg/s; '
            f'{comp["exceeding"]} impact(s) beyond the tolerance.'))
    else:
        doc.append(Paragraph('No impact could be compared (no /sbj/impact_deviation, or no '
                             'recomputed deviation at its impacts).'))
    unmatched: list[Text] = []
    if comp['only_node']:
        unmatched.append(f'only the node has impacts {comp["only_node"][:20]}')
    if comp['only_recomputed']:
        unmatched.append(f'only the recomputation has impacts {comp["only_recomputed"][:20]}')
    if dev['not_computed']:
        unmatched.append(f'{len(dev["not_computed"])} scheduled impact(s) without a recomputed '
                         f'deviation, e.g. {dev["not_computed"][0]["index"]}: '
                         f'{dev["not_computed"][0]["reason"]}')
    if unmatched:
        doc.append(bullets(unmatched, name='unmatched'))

    amp = report['amplitude']
    doc += [Heading(2, 'Amplitude'),
            Paragraph(f'{amp["peaks"]["count"]} measured peaks, from '
                      f'{_num(amp["peaks"]["min_deg"], ".2f")} to '
                      f'{_num(amp["peaks"]["max_deg"], ".2f")} deg.')]
    if amp['steps']:
        doc.append(Table(('t [s]', 'kind', 'from [deg]', 'to [deg]', 'half-swings to settle'),
                         tuple((f'{s["time"] - origin:.2f}', s['kind'], f'{s["before_deg"]:.2f}',
                                f'{s["after_deg"]:.2f}',
                                '-' if s['half_swings_to_settle'] is None
                                else str(s['half_swings_to_settle']))
                               for s in amp['steps']), name='steps'))
    if amp['levels']:
        doc.append(Table(('active [deg]', 'from t [s]', 'to t [s]', 'peaks', 'mean peak [deg]',
                          'std [deg]'),
                         tuple((f'{lv["amplitude_deg"]:.2f}', f'{lv["start"] - origin:.2f}',
                                f'{lv["end"] - origin:.2f}', str(lv['peaks']),
                                _num(lv['mean_peak_deg'], '.3f'), _num(lv['std_peak_deg']))
                               for lv in amp['levels']), name='levels'))
    if amp['measured_steps']:
        doc.append(Paragraph('Level changes of the measured peaks: ' + '; '.join(
            f't = {s["time"] - origin:.2f} s: {s["before_deg"]:.2f} -> {s["after_deg"]:.2f} deg'
            for s in amp['measured_steps'])))

    doc.append(Heading(2, 'Push recovery'))
    if report['pushes']:
        doc.append(Table(
            ('t [s]', 'source', 'Δφ [deg]', "Δφ' [deg/s]", 'peak Δφ [deg]', "peak Δφ' [deg/s]",
             'half-swings back inside (23)'),
            tuple((f'{p["time"] - origin:.2f}', p['source'], _deg(p['delta_phi'], 2),
                   _deg(p['delta_phi_dot'], 1), _deg(p['peak_delta_phi'], 2),
                   _deg(p['peak_delta_phi_dot'], 1),
                   'not recovered' if p['half_swings'] is None else
                   str(p['half_swings']) + ('' if p['settled_fully'] else ' (bag ended)'))
                  for p in report['pushes']), name='pushes'))
    else:
        doc.append(Paragraph('No push: no /sbj/sim/push record and no jump of the deviation out '
                             'of (23).'))

    ball = report['drops']
    doc.append(Heading(2, 'Ball'))
    if ball['available']:
        doc.append(Paragraph(f'{ball["count"]} drop(s); most paddle impacts of one ball: '
                             f'{ball["max_impacts"]}.'))
        if ball['events']:
            doc.append(bullets([f't = {d["time"] - origin:.2f} s after {d["impacts"]} impacts'
                                for d in ball['events']], name='drops'))
    else:
        doc.append(Paragraph('No /sbj/ball_state in the bag.'))

    doc += _service_blocks(report['service'], origin)
    trace = report.get('trace')
    doc.append(Heading(2, 'Critical path'))
    if trace and trace['impacts']:
        doc += [Paragraph(f'From /sbj/trace: {trace["impacts"]} impacts, {trace["complete"]} '
                          f'traced to the plant, {trace["fallbacks"]} fell back. Each hop from '
                          'the one before it on the path; the totals from the nominal impact.'),
                hop_table_block(trace)]
    else:
        doc.append(Paragraph('No /sbj/trace in the bag (recorded before the trace existed, or '
                             'without it).'))
    doc += [Heading(2, 'Plots'), Figures(tuple(report['plots']))]
    return doc


def _service_blocks(svc: Mapping[str, Any], origin: float) -> list[Block]:
    lat = svc['latency']
    items = []
    if svc['unanswered']:
        items.append(Item(f'{len(svc["unanswered"])} impact(s) got no trajectory before the '
                          'next impact.'))
    if svc['fallbacks'] is None:
        items.append(Item('fallbacks: unknown (no /sbj/commander/status)'))
    else:
        items.append(Item(
            f'fallbacks: {svc["fallbacks"]} of {svc["impact_count"]} impacts; last reason: '
            f'{svc["last_fallback_reason"] or "(none)"}',
            tuple(f't = {e["time"] - origin:.2f} s (#{e["fallbacks"]}): {e["reason"]}'
                  for e in svc['fallback_events'][:10])))
    return [Heading(2, 'Table service'),
            Paragraph(f'Latency from the nominal impact to the arrival of the next paddle '
                      f'trajectory (bag receive time minus impact stamp), {lat["count"]} impacts: '
                      f'p50 {_ms(lat["p50"])} ms, p99 {_ms(lat["p99"])} ms, max '
                      f'{_ms(lat["max"])} ms.'),
            BulletList(tuple(items), name='service')]


def render_markdown(report: Mapping[str, Any]) -> str:
    """Return the human-readable report (report.md) of a report dict."""
    return to_markdown(report_document(report))


def write_report(out: Path, report: Mapping[str, Any]) -> tuple[Path, Path, str]:
    """Write report.json and report.md atomically; return both paths and the markdown."""
    data = clean(report)
    markdown = render_markdown(data)
    json_path = write_atomic(out / 'report.json', json.dumps(data, indent=2) + '\n')
    md_path = write_atomic(out / 'report.md', markdown)
    latencies = data.get('service', {}).get('latencies', [])
    # One latency a line: the offline loop replays them (simulate --latency file:PATH).
    write_atomic(out / 'latency_s.txt', '# nominal impact to the arrival of the next '
                 'paddle trajectory [s]\n' + ''.join(f'{x["latency"]!r}\n' for x in latencies))
    return json_path, md_path, markdown
