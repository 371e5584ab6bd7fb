"""`ros2 run sbj_analysis analyze BAG`: the report and plots of a recorded juggling run."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import dataclasses
import math
from pathlib import Path
import sys
from typing import Any

from sbj_analysis import __version__
from sbj_analysis.bagio import BagContents, read_bag
from sbj_analysis.deviation import (
    INTERVAL_DELTA_PHI,
    INTERVAL_DELTA_PHI_DOT,
    MAX_SAMPLE_GAP_S,
    TOLERANCE_DELTA_PHI,
    TOLERANCE_DELTA_PHI_DOT,
    compare_with_node,
    impacts_from_node,
    recompute_deviations,
)
from sbj_analysis.errors import AnalysisError, DataError
from sbj_analysis.metrics import (
    SETTLE_IMPACTS,
    amplitude_levels,
    ball_drops,
    commanded_steps,
    detect_pushes,
    fallback_events,
    measured_peaks,
    measured_steps,
    percentiles,
    service_latencies,
    statistics_by_amplitude,
)
from sbj_analysis.report import SCHEMA, write_report
from sbj_analysis.topics import (
    JOINT_STATES,
    OPTIONAL_TOPICS,
    PUSH,
    TOPICS,
    TRACE,
    Recording,
    extract,
)
from sbj_analysis.trace import hop_table, join, records_of


@dataclasses.dataclass(frozen=True)
class AnalysisOptions:
    """Settings of one analysis; tolerances in rad and rad/s."""

    out: Path
    animate: bool = False
    html: bool = False
    animate_seconds: float = 6.0
    plots: bool = True
    params_file: Path | None = None
    max_sample_gap_s: float = MAX_SAMPLE_GAP_S
    tolerance_delta_phi: float = TOLERANCE_DELTA_PHI
    tolerance_delta_phi_dot: float = TOLERANCE_DELTA_PHI_DOT


@dataclasses.dataclass(frozen=True)
class AnalysisResult:
    """What an analysis wrote: the report dict, the files, the markdown."""

    report: dict[str, Any]
    json_path: Path
    markdown_path: Path
    markdown: str
    files: list[Path]
    html_path: Path | None = None


def _missing(contents: BagContents, recording: Recording) -> list[dict[str, str]]:
    missing = []
    for topic, effect in TOPICS.items():
        if topic not in contents.types:
            missing.append({'item': topic, 'detail': f'not in the bag; without it: {effect}'})
        elif not contents.topic(topic):
            missing.append({'item': topic, 'detail': 'in the bag, but no message of it could be '
                                                     f'read; without it: {effect}'})
    if not contents.complete or contents.problems:
        for problem in contents.problems:
            missing.append({'item': 'storage', 'detail': problem})
    states = recording.joint_states
    if not contents.complete and states is not None:
        missing.append({'item': 'end of the recording',
                        'detail': 'the storage is incomplete; the analysis covers the joint '
                                  f'states up to t = {states.t[-1] - states.t[0]:.3f} s after '
                                  f'the first one (ROS time {states.t[-1]:.3f} s)'})
    return missing


def _deg_fields(name: str, value: float, rate: bool = False) -> dict[str, float]:
    return {name: value, f'{name}_deg_s' if rate else f'{name}_deg': math.degrees(value)}


def analyze_recording(contents: BagContents, options: AnalysisOptions) -> AnalysisResult:
    """Analyse decoded bag contents; write the reports (options.html: also HTML) and plots."""
    recording = extract(contents)
    states = recording.joint_states
    if states is None or len(states) < 2:
        found = ', '.join(sorted(contents.types)) or 'none'
        raise DataError(f'the bag {contents.path} has no usable {JOINT_STATES} (topics found: '
                        f'{found}); every measure needs the pendulum state: record '
                        f'{JOINT_STATES} (JointState with pendulum_joint and paddle_joint)')
    notes = list(recording.notes)
    missing = _missing(contents, recording)
    out = options.out
    out.mkdir(parents=True, exist_ok=True)

    impacts = recording.schedule
    impact_source = 'scheduled (/sbj/impact_schedule)'
    if not impacts and recording.deviations:
        impacts = impacts_from_node(recording.deviations)
        impact_source = "deviation node's (/sbj/impact_deviation stamps)"
        notes.append('no /sbj/impact_schedule: the impact times, sides and amplitudes are taken '
                     'from the /sbj/impact_deviation messages')
    deviations, not_computed = recompute_deviations(states, impacts,
                                                    max_sample_gap_s=options.max_sample_gap_s)
    comparison = compare_with_node(deviations, recording.deviations,
                                   tolerance_delta_phi=options.tolerance_delta_phi,
                                   tolerance_delta_phi_dot=options.tolerance_delta_phi_dot)
    if comparison.mismatched_impacts:
        notes.append(f'impacts {comparison.mismatched_impacts[:10]}: the deviation node used '
                     'another side or amplitude than the schedule')
    if not recording.pushes:
        notes.append(f'no {PUSH} record: pushes are detected from jumps of the deviation out '
                     'of the interval (23)')
    peaks = measured_peaks(states)
    steps = commanded_steps(recording.status, peaks) if recording.status is not None else []
    pushes = detect_pushes(deviations, recording.pushes,
                           amplitude_steps=[s.time for s in steps if s.kind == 'active'])
    excluded = {i for p in pushes for i in p.excluded}
    statistics = statistics_by_amplitude(deviations, excluded)
    end_time = float(states.t[-1])
    origin = float(states.t[0])

    levels = (amplitude_levels(recording.status, peaks, end_time)
              if recording.status is not None else [])
    level_changes = measured_steps(peaks)

    drops, dropped_at_start = ball_drops(recording.ball) if recording.ball is not None \
        else ([], False)
    if dropped_at_start:
        notes.append('the ball is already DROPPED at the start of the bag (not counted)')

    latencies, unanswered = service_latencies(impacts, recording.trajectories)
    latency = percentiles([x.latency for x in latencies])
    if latencies and latency['p50'] > 1.0:
        notes.append(f'the median latency is {latency["p50"]:.1f} s: the bag receive times and '
                     'the message stamps seem to use different clocks (sim time?)')
    status = recording.status
    events = fallback_events(status) if status is not None else []
    trace = hop_table(join(records_of(msg for _, msg in contents.topic(TRACE))))

    files: list[Path] = []
    plot_names: list[str] = []
    if options.plots or options.animate:
        files += _make_plots(out, recording, impacts, deviations, pushes, peaks, excluded,
                             options, notes)
        plot_names = [f.name for f in files]

    tol = options
    report: dict[str, Any] = {
        'schema': SCHEMA,
        'generated_by': f'sbj_analysis {__version__}',
        'bag': {
            'path': str(contents.path),
            'reader': contents.reader,
            'complete': contents.complete,
            'topics': {name: {'type': contents.types[name], 'count': contents.counts.get(name, 0)}
                       for name in sorted(contents.types)},
            'joint_states': len(states),
            'time_origin': origin,
            'first_time': origin,
            'last_time': end_time,
            'duration': end_time - origin,
        },
        'missing': missing,
        'notes': notes,
        'interval': {**_deg_fields('delta_phi', INTERVAL_DELTA_PHI),
                     **_deg_fields('delta_phi_dot', INTERVAL_DELTA_PHI_DOT, rate=True)},
        'deviation': {
            'impact_source': impact_source,
            'max_sample_gap': options.max_sample_gap_s,
            'tolerance': {**_deg_fields('delta_phi', tol.tolerance_delta_phi),
                          **_deg_fields('delta_phi_dot', tol.tolerance_delta_phi_dot, rate=True)},
            'comparison': {
                'compared': len(comparison.differences),
                'max_abs_difference_delta_phi': comparison.max_abs_delta_phi,
                'max_abs_difference_delta_phi_dot': comparison.max_abs_delta_phi_dot,
                'exceeding': comparison.exceeding,
                'agree': bool(comparison.differences) and comparison.exceeding == 0,
                'only_recomputed': comparison.only_recomputed,
                'only_node': comparison.only_node,
                'mismatched_side_or_amplitude': comparison.mismatched_impacts,
            },
            'impacts': _impact_rows(deviations, recording, comparison),
            'not_computed': [{'index': n.index, 'time': n.time, 'reason': n.reason}
                             for n in not_computed],
        },
        'statistics': [{
            **_deg_fields('amplitude', s.amplitude),
            'impacts': s.impacts, 'excluded': s.excluded,
            'duration': s.last_time - s.first_time,
            **_deg_fields('mean_delta_phi', s.mean_delta_phi),
            **_deg_fields('std_delta_phi', s.std_delta_phi),
            **_deg_fields('mean_delta_phi_dot', s.mean_delta_phi_dot, rate=True),
            **_deg_fields('std_delta_phi_dot', s.std_delta_phi_dot, rate=True),
        } for s in statistics],
        'amplitude': {
            'commanded': None if status is None else {
                'time': status.t, 'active': status.active_amplitude,
                'target': status.target_amplitude},
            'steps': [{'time': s.time, 'kind': s.kind, **_deg_fields('before', s.before),
                       **_deg_fields('after', s.after),
                       'half_swings_to_settle': s.half_swings_to_settle,
                       'settled_time': s.settled_time} for s in steps],
            'levels': [{**_deg_fields('amplitude', lv.amplitude), 'start': lv.start,
                        'end': lv.end, 'peaks': lv.peaks,
                        **_deg_fields('mean_peak', lv.mean_peak),
                        **_deg_fields('std_peak', lv.std_peak)} for lv in levels],
            'peaks': {
                'count': len(peaks),
                'min_deg': min((math.degrees(p.amplitude) for p in peaks), default=math.nan),
                'max_deg': max((math.degrees(p.amplitude) for p in peaks), default=math.nan),
                'time': [p.time for p in peaks], 'side': [p.side for p in peaks],
                'amplitude': [p.amplitude for p in peaks]},
            'measured_steps': [{'time': s.time, **_deg_fields('before', s.before),
                                **_deg_fields('after', s.after)} for s in level_changes],
        },
        'pushes': [{
            'source': p.source, 'time': p.time, 'onset_index': p.onset_index,
            'onset_time': p.onset_time,
            **_deg_fields('delta_phi', p.delta_phi),
            **_deg_fields('delta_phi_dot', p.delta_phi_dot, rate=True),
            **_deg_fields('peak_delta_phi', p.peak_delta_phi),
            **_deg_fields('peak_delta_phi_dot', p.peak_delta_phi_dot, rate=True),
            'half_swings': p.half_swings, 'recovered_index': p.recovered_index,
            'recovered_time': p.recovered_time, 'settled_fully': p.settled_fully,
            'settle_impacts': SETTLE_IMPACTS,
        } for p in pushes],
        'drops': {
            'available': recording.ball is not None,
            'count': len(drops),
            'events': [{'time': d.time, 'impacts': d.impacts, 'x': d.x, 'y': d.y}
                       for d in drops],
            'max_impacts': (int(recording.ball.impacts.max())
                            if recording.ball is not None and recording.ball.impacts.size
                            else None),
        },
        'trace': trace,
        'service': {
            'latency': latency,
            'latencies': [{'index': x.index, 'impact_time': x.impact_time,
                           'arrival_time': x.arrival_time, 'latency': x.latency}
                          for x in latencies],
            'unanswered': unanswered,
            'fallbacks': None if status is None else int(status.fallbacks[-1]),
            'impact_count': None if status is None else int(status.impact_count[-1]),
            'last_fallback_reason': None if status is None else status.last_fallback_reason[-1],
            'fallback_events': [{'time': e.time, 'fallbacks': e.fallbacks, 'reason': e.reason}
                                for e in events],
        },
        'plots': plot_names,
    }
    json_path, md_path, markdown = write_report(out, report)
    html_path = None
    if options.html:
        from sbj_analysis.html_report import write_html

        html_path = write_html(out, report)
    return AnalysisResult(report, json_path, md_path, markdown, files, html_path)


def _impact_rows(deviations: list[Any], recording: Recording, comparison: Any
                 ) -> list[dict[str, Any]]:
    node = {d.index: d for d in recording.deviations}
    diff = {d.index: d for d in comparison.differences}
    rows = []
    for d in deviations:
        row: dict[str, Any] = {'index': d.index, 'time': d.time, 'side': d.side,
                               'amplitude': d.amplitude, 'delta_phi': d.delta_phi,
                               'delta_phi_dot': d.delta_phi_dot, 'sample_gap': d.sample_gap,
                               'inside_interval': d.inside_interval()}
        if d.index in node:
            row['node_delta_phi'] = node[d.index].delta_phi
            row['node_delta_phi_dot'] = node[d.index].delta_phi_dot
            row['difference_delta_phi'] = diff[d.index].delta_phi
            row['difference_delta_phi_dot'] = diff[d.index].delta_phi_dot
            row['within_tolerance'] = diff[d.index].within_tolerance
        rows.append(row)
    return rows


def _make_plots(out: Path, recording: Recording, impacts: list[Any], deviations: list[Any],
                pushes: list[Any], peaks: list[Any], excluded: set[int],
                options: AnalysisOptions, notes: list[str]) -> list[Path]:
    from sbj_analysis import plots
    from sbj_analysis.nominal import NominalSource

    states = recording.joint_states
    assert states is not None
    source = NominalSource(options.params_file)
    if source.note:
        notes.append(source.note)
    files: list[Path | None] = []
    # The amplitude the most impacts were scheduled at: Figs. 4 and 5 show that one.
    counts: dict[float, int] = {}
    for impact in impacts:
        key = round(impact.amplitude, 9)
        counts[key] = counts.get(key, 0) + 1
    amplitude = max(counts, key=lambda k: counts[k]) if counts else None
    if options.plots:
        if amplitude is not None:
            swing = source.swing(amplitude)
            flight = swing.flight_time if swing is not None else 0.9375
            tau = swing.tau if swing is not None else 0.05
            reference = plots.choose_reference_impact(impacts, states, flight, tau, excluded,
                                                      amplitude)
            if reference is not None:
                files.append(plots.plot_nominal_vs_measured(
                    out / 'fig4_nominal_vs_measured.png', states, reference, source, notes))
            else:
                notes.append('Fig. 4: no impact whose whole swing is measured')
        else:
            notes.append('Fig. 4: no nominal impacts in the bag')
        files.append(plots.plot_paddle_trajectories(
            out / 'fig5_paddle_trajectories.png', recording.trajectories, impacts, source,
            amplitude, notes))
        for n, push in enumerate(pushes[:3]):
            files.append(plots.plot_push_response(
                out / f'fig6_push_response{"" if n == 0 else f"_{n + 1}"}.png', states, push,
                impacts, source))
        files.append(plots.plot_deviation_histograms(out / 'deviation_histograms.png',
                                                     deviations))
        files.append(plots.plot_amplitude_sweep(out / 'amplitude_sweep.png', recording.status,
                                                peaks, float(states.t[0])))
    if options.animate:
        from sbj_analysis.animation import write_animation

        start = min((i.time for i in impacts), default=float(states.t[0]))
        start = max(start - 0.5, float(states.t[0]))
        files.append(write_animation(out / 'animation.gif', states, recording.ball,
                                     source.geometry(), start, options.animate_seconds))
    return [f for f in files if f is not None]


def analyze_bag(bag: str | Path, options: AnalysisOptions) -> AnalysisResult:
    """Read a bag and analyse it (see analyze_recording)."""
    contents = read_bag(bag, set(TOPICS) | set(OPTIONAL_TOPICS))
    return analyze_recording(contents, options)


def build_parser(prog: str = 'ros2 run sbj_analysis analyze') -> argparse.ArgumentParser:
    """Return the command-line parser of analyze."""
    parser = argparse.ArgumentParser(
        prog=prog, description='Analyse a recorded SBJ run: deviation statistics (paper V.A), '
        'comparison with the deviation node, amplitude steps, push recovery, ball drops, table '
        'service latency and fallbacks; plots (Figs. 4-6). Writes report.json and report.md '
        '(with --html also report.html) into --out and prints report.md.')
    parser.add_argument('bag', type=Path, help='the bag folder (or an .mcap file)')
    parser.add_argument('--out', type=Path, default=None,
                        help='output folder (default: <bag>_analysis next to the bag)')
    parser.add_argument('--animate', action='store_true',
                        help='also write animation.gif of pendulum, paddle and ball')
    parser.add_argument('--animate-seconds', type=float, default=6.0,
                        help='length of the animation [s] (default 6)')
    parser.add_argument('--no-plots', action='store_true', help='write the reports only')
    parser.add_argument('--html', action='store_true',
                        help='also write report.html: the whole report with every figure (and '
                        'the animation) embedded, one file readable offline')
    parser.add_argument('--params', type=Path, default=None,
                        help='model parameter file of the nominal trajectory (default nominal)')
    parser.add_argument('--max-sample-gap-s', type=float, default=MAX_SAMPLE_GAP_S,
                        help='widest sample gap still interpolated [s] (default 0.02, as the '
                        'deviation node)')
    parser.add_argument('--tolerance-deg', type=float,
                        default=math.degrees(TOLERANCE_DELTA_PHI),
                        help='agreement tolerance of delta_phi with the node [deg] (default '
                        '0.005)')
    parser.add_argument('--tolerance-deg-s', type=float,
                        default=math.degrees(TOLERANCE_DELTA_PHI_DOT),
                        help='agreement tolerance of delta_phi_dot [deg/s] (default 0.03)')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the analysis; return 0, or 1 with the reason on stderr."""
    parser = build_parser()
    args = parser.parse_args(argv)
    for name in ('animate_seconds', 'max_sample_gap_s', 'tolerance_deg', 'tolerance_deg_s'):
        value = getattr(args, name)
        if not (math.isfinite(value) and value > 0.0):
            parser.error(f'--{name.replace("_", "-")} must be a positive number, got {value}')
    bag = args.bag.resolve()
    out = args.out or bag.with_name(bag.name.removesuffix('.mcap') + '_analysis')
    options = AnalysisOptions(out=out, animate=args.animate, html=args.html,
                              animate_seconds=args.animate_seconds, plots=not args.no_plots,
                              params_file=args.params, max_sample_gap_s=args.max_sample_gap_s,
                              tolerance_delta_phi=math.radians(args.tolerance_deg),
                              tolerance_delta_phi_dot=math.radians(args.tolerance_deg_s))
    try:
        result = analyze_bag(args.bag, options)
    except AnalysisError as err:
        print(f'analyze: error: {err}', file=sys.stderr)
        return 1
    except OSError as err:
        print(f'analyze: error: {err}', file=sys.stderr)
        return 1
    sys.stdout.write(result.markdown)
    html = f', {result.html_path}' if result.html_path else ''
    print(f'\nanalyze: wrote {result.json_path}, {result.markdown_path}{html} and '
          f'{len(result.files)} plot(s) into {out}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
