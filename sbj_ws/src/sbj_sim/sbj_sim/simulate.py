"""`ros2 run sbj_sim simulate`: the offline closed loop from the command line, with a report."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import json
import math
import os
from pathlib import Path
import sys
import tempfile
from typing import Any

from sbj_model import ModelError, ModelParams, load_params, params_hash
from sbj_planner.errors import PlannerError
from sbj_planner.ladder import PAPER_AMPLITUDES_DEG, AmplitudeLadder
from sbj_planner.tables import (
    AmplitudeTable,
    BuildSettings,
    build,
    default_table_dir,
    load_or_none,
    table_path,
)

from sbj_sim.closed_loop import FEEDBACK_MODES, LoopConfig, LoopResult, Push, TableSet, run
from sbj_sim.latency import LatencyError, LatencyModel
from sbj_sim.plant import PlantError, plant_params


def write_json_atomically(path: Path, content: dict[str, Any]) -> None:
    """Write JSON to a temporary file beside path, then rename it over path."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent)
    try:
        with os.fdopen(fd, 'w') as f:
            json.dump(content, f, indent=2, allow_nan=True)
            f.write('\n')
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def needed_amplitudes(start_deg: float, targets_deg: Sequence[float]) -> list[float]:
    """Return the table amplitudes [deg] a run passes through, start and targets included."""
    ladder = AmplitudeLadder.from_deg(PAPER_AMPLITUDES_DEG)
    wanted = [start_deg, *targets_deg]
    for a in wanted:
        if not ladder.covers(math.radians(a)):
            raise PlannerError(ladder.why_not(math.radians(a)))
    low, high = math.radians(min(wanted)) - 1e-9, math.radians(max(wanted)) + 1e-9
    return [math.degrees(a) for a in ladder.amplitudes if low <= a <= high]


def load_tables(params: ModelParams, amplitudes_deg: Sequence[float], table_dir: Path | None,
                *, quiet: bool = False) -> TableSet:
    """Load the tables of these amplitudes, building (and caching) the missing ones."""
    directory = table_dir or default_table_dir(params)
    settings = BuildSettings()
    tables: dict[float, AmplitudeTable] = {}
    for amplitude_deg in amplitudes_deg:
        amplitude = math.radians(amplitude_deg)
        table, why = load_or_none(directory, params, amplitude, settings)
        if table is None:
            if not quiet:
                print(f'simulate: building the {amplitude_deg:g} deg table ({why})',
                      file=sys.stderr)
            table = build(params, amplitude, settings=settings)
            table.save(table_path(directory, amplitude))
        tables[amplitude] = table
    return TableSet(tables)


def parse_pair(text: str, what: str) -> tuple[float, float]:
    """Parse 'a,b' into two finite floats."""
    parts = text.split(',')
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 2 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f'{what} must be two numbers "a,b", got {text!r}')
    if abs(values[0]) > 20.0 or abs(values[1]) > 300.0:
        raise argparse.ArgumentTypeError(f'{what} must lie within 20 deg and 300 deg/s (the '
                                         f'paper pushed 3.9 deg, -53.5 deg/s), got {text!r}')
    return values[0], values[1]


def parse_step(text: str) -> tuple[float, float]:
    """Parse 'T:DEG' (time [s], target amplitude [deg])."""
    try:
        t, deg = (float(v) for v in text.split(':'))
    except ValueError as err:
        raise argparse.ArgumentTypeError(
            f'--amplitude-step takes TIME_S:AMPLITUDE_DEG, e.g. 20:25, got {text!r}') from err
    if not (math.isfinite(t) and t >= 0.0 and math.isfinite(deg)):
        raise argparse.ArgumentTypeError(
            f'--amplitude-step takes a time >= 0 s and a finite amplitude, got {text!r}')
    return t, deg


def _unwritable(path: Path | None) -> str:
    """Return why a file could not be written at path (checked before a long run), or ''."""
    if path is None:
        return ''
    folder = path.parent if str(path.parent) else Path('.')
    if path.is_dir():
        return 'is a folder'
    if not folder.is_dir():
        return f'the folder {folder} does not exist'
    if not os.access(folder, os.W_OK):
        return f'the folder {folder} is not writable'
    return ''


def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser."""
    parser = argparse.ArgumentParser(prog='ros2 run sbj_sim simulate', description=__doc__)
    parser.add_argument('--amplitude-deg', type=float, default=20.0)
    parser.add_argument('--duration-s', type=float, default=60.0)
    parser.add_argument('--params', type=Path, default=None,
                        help='planning model parameter file (default: the nominal file)')
    robot = parser.add_mutually_exclusive_group()
    robot.add_argument('--true-params', type=Path, default=None,
                       help='parameter file of the simulated "true" robot')
    robot.add_argument('--scale', default='',
                       help='scale factors of the true robot, e.g. m1=1.05,m2=0.95,c_d=0.95')
    parser.add_argument('--encoder-noise-deg', type=float, default=0.0)
    parser.add_argument('--push-at-s', type=float, default=None,
                        help='push the pendulum at this time after the first impact')
    parser.add_argument('--push-deg', type=lambda s: parse_pair(s, '--push-deg'),
                        default=(3.9, -53.5), help='the push: DELTA_PHI_DEG,DELTA_PHI_DOT_DEG_S')
    ball = parser.add_mutually_exclusive_group()
    ball.add_argument('--ball', dest='ball', action='store_true', default=True)
    ball.add_argument('--no-ball', dest='ball', action='store_false')
    parser.add_argument('--feedback', choices=FEEDBACK_MODES, default='nearest',
                        help='nearest (29), interpolated, or online re-planning of (27)')
    parser.add_argument('--bias-gain', type=float, default=0.0,
                        help='integral action on the deviation (beyond the paper; 0: off)')
    parser.add_argument('--amplitude-step', type=parse_step, action='append', default=[],
                        metavar='T:DEG', help='at T s after the first impact, target DEG')
    parser.add_argument('--latency-ms', type=float, default=8.0,
                        help='from a nominal impact to its new trajectory acting (fixed)')
    parser.add_argument('--latency', default=None, metavar='MODEL',
                        help='latency model of the table answers instead of --latency-ms: '
                        'fixed:MS, normal:MEAN_MS,STD_MS, lognormal:MEDIAN_MS,SIGMA or '
                        'file:PATH (one latency [s] a line, as analyze writes latency_s.txt)')
    parser.add_argument('--late-fraction', type=float, default=0.0,
                        help='share of table answers that come 60 ms after their impact')
    parser.add_argument('--lost-fraction', type=float, default=0.0,
                        help='share of table answers that never come')
    parser.add_argument('--swing-up-from-deg', type=float, default=None,
                        help='start near rest at this amplitude and swing up with the paddle '
                        'alone, then juggle (beyond the paper)')
    parser.add_argument('--identification-run', type=Path, default=None, metavar='DIR',
                        help='instead of juggling: record free swings with the paddle held at '
                        '--paddle-positions into bags under DIR, for sbj_analysis identify')
    parser.add_argument('--paddle-positions', type=float, nargs='+',
                        default=[0.02, 0.09, 0.16], metavar='Z_M')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--table-dir', type=Path, default=None)
    parser.add_argument('--report', type=Path, default=None, help='write the JSON report here')
    parser.add_argument('--plot', type=Path, default=None, help='write a PNG here')
    parser.add_argument('--quiet', action='store_true')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one closed loop; print its summary; write the report and plot if asked."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not (args.duration_s > 0 and math.isfinite(args.duration_s)):
        parser.error(f'--duration-s must be positive, got {args.duration_s}')
    if args.swing_up_from_deg is not None and not 0.3 <= args.swing_up_from_deg < \
            args.amplitude_deg:
        parser.error(f'--swing-up-from-deg must lie in [0.3, {args.amplitude_deg:g}) deg, got '
                     f'{args.swing_up_from_deg}')
    if not 0.0 <= args.encoder_noise_deg <= 1.0:
        parser.error(f'--encoder-noise-deg must lie in [0, 1], got {args.encoder_noise_deg}')
    if args.push_at_s is not None and not (math.isfinite(args.push_at_s)
                                           and 0.0 <= args.push_at_s < args.duration_s):
        parser.error(f'--push-at-s must lie in [0, --duration-s), got {args.push_at_s}')
    if not 0.0 <= args.bias_gain <= 1.0:
        parser.error(f'--bias-gain must lie in [0, 1], got {args.bias_gain}')
    if not 0.0 <= args.latency_ms < 45.0:
        parser.error(f'--latency-ms must lie in [0, 45) (the transition starts 50 ms after the '
                     f'impact), got {args.latency_ms}')
    for flag, path in (('--report', args.report), ('--plot', args.plot)):
        why = _unwritable(path)
        if why:
            parser.error(f'{flag} {path}: {why}; give a path in a folder you can write')
    if args.identification_run is not None:
        return identification_main(args)
    try:
        latency = LatencyModel.parse(args.latency or f'fixed:{args.latency_ms}',
                                     late_fraction=args.late_fraction,
                                     loss_fraction=args.lost_fraction)
    except LatencyError as err:
        parser.error(str(err))
    try:
        planning = load_params(args.params)
        true_robot = plant_params(args.true_params or args.params, args.scale)
        amplitudes = needed_amplitudes(args.amplitude_deg,
                                       [deg for _, deg in args.amplitude_step])
        tables = load_tables(planning, amplitudes, args.table_dir, quiet=args.quiet)
        config = LoopConfig(
            amplitude_deg=args.amplitude_deg, duration_s=args.duration_s,
            feedback=args.feedback, ball=args.ball, latency=latency,
            encoder_noise_deg=args.encoder_noise_deg, seed=args.seed,
            bias_gain=args.bias_gain, swing_up_from_deg=args.swing_up_from_deg,
            pushes=() if args.push_at_s is None else (Push(
                args.push_at_s, math.radians(args.push_deg[0]),
                math.radians(args.push_deg[1])),),
            amplitude_steps=tuple(args.amplitude_step))
        result = run(planning, true_robot, tables, config)
    except (ModelError, PlannerError, PlantError, ValueError, OSError, RuntimeError) as err:
        print(f'simulate: {err}', file=sys.stderr)
        return 1
    report = result.as_dict()
    report['config'] = {**vars(args), 'planning_params_hash': params_hash(planning),
                        'true_params': true_robot.as_dict()}
    report['config'] = {k: (str(v) if isinstance(v, Path) else v)
                        for k, v in report['config'].items()}
    print(format_summary(result))
    if args.report is not None:
        write_json_atomically(args.report, report)
        print(f'simulate: report in {args.report}')
    if args.plot is not None:
        plot(result, args.plot)
        print(f'simulate: plot in {args.plot}')
    return 0


def identification_main(args: argparse.Namespace) -> int:
    """Record the identification runs the arguments ask for."""
    from sbj_sim.identification_run import record_identification_runs

    try:
        true_robot = plant_params(args.true_params or args.params, args.scale)
        bags = record_identification_runs(
            true_robot, args.identification_run, paddle_positions=args.paddle_positions,
            release_deg=args.amplitude_deg, duration_s=args.duration_s,
            encoder_noise_deg=args.encoder_noise_deg, seed=args.seed)
    except (ModelError, PlantError, ValueError, OSError) as err:
        print(f'simulate: {err}', file=sys.stderr)
        return 1
    for bag in bags:
        print(f'simulate: identification run in {bag}')
    print('simulate: identify with: ros2 run sbj_analysis identify '
          + ' '.join(str(b) for b in bags) + ' -o identified.yaml')
    return 0


def format_summary(result: LoopResult) -> str:
    """Return the summary in the layout of the paper's V.A, plus the run's counts."""
    s = result.summary
    lines = [
        f"impacts {s['impacts']}, simulated {s['simulated_s']:.1f} s in {s['wall_s']:.2f} s "
        f"({s['real_time_factor']:.0f}x real time)",
        f"delta_phi     {s['delta_phi_mean_deg']:+.3f} +- {s['delta_phi_std_deg']:.3f} deg",
        f"delta_phi_dot {s['delta_phi_dot_mean_deg_s']:+.3f} +- "
        f"{s['delta_phi_dot_std_deg_s']:.3f} deg/s",
        f"ball: {s['ball_impacts']} impacts, {s['drops']} drops" if s['drops'] is not None
        else 'ball: off',
        f"relaxed entries used {s['relaxed_entries_used']}, clamped selections "
        f"{s['clamped_selections']}, paddle clamps {s['paddle_clamps']}",
        f"latency {s['latency']}: {s['fallbacks']} fallbacks "
        f"{s['fallback_reasons'] or ''}".rstrip(),
    ]
    if s.get('swing_up_time_s') is not None:
        lines.append(f"swing-up with the paddle: {s['swing_up_time_s']:.1f} s to the hand-over")
    if s['recovery_half_swings']:
        lines.append(f"push recovery: {s['recovery_half_swings']} half-swings")
    return '\n'.join(lines)


def plot(result: LoopResult, path: Path) -> None:
    """Plot the swing, the deviations at the impacts and the ball's impact points."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np

    records = result.records
    t_imp = np.array([r.time for r in records])
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    axes[0].plot(result.t, np.degrees(result.states[:, 0]), lw=0.6)
    axes[0].set_ylabel('phi [deg]')
    axes[1].plot(t_imp, np.degrees([r.delta_phi for r in records]), '.')
    axes[1].axhspan(-0.5, 0.5, color='g', alpha=0.1)
    axes[1].set_ylabel('delta_phi [deg]')
    axes[2].plot(t_imp, np.degrees([r.delta_phi_dot for r in records]), '.')
    axes[2].axhspan(-3, 3, color='g', alpha=0.1)
    axes[2].set_ylabel('delta_phi_dot [deg/s]')
    hits = [(r.time, r.ball_impact_x) for r in records if r.ball_impact_x is not None]
    if hits:
        axes[3].plot(*zip(*[(t, 1000 * x) for t, x in hits], strict=True), '.')
    axes[3].set_ylabel('ball impact x [mm]')
    axes[3].set_xlabel('t [s]')
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
