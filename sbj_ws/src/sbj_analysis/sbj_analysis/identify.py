"""`ros2 run sbj_analysis identify BAG...`: model parameters from held-paddle swings."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import dataclasses
import json
import math
from pathlib import Path
import sys
from typing import Any

from sbj_analysis import __version__
from sbj_analysis.bagio import read_bag
from sbj_analysis.errors import AnalysisError, IdentificationError
from sbj_analysis.identification import (
    COMBINATION_UNITS,
    COMBINATIONS,
    PHYSICAL,
    RATIOS,
    SCALE_REFERENCE,
    FitOptions,
    FitResult,
    Segment,
    closest_parameters,
    fit,
    held_segments,
    identifiability,
    verify_combination_map,
)
from sbj_analysis.report import clean, write_atomic
from sbj_analysis.topics import JOINT_STATES, joint_states_of

#: A combination counts as identified by the data when its data-only std is below this.
IDENTIFIED_STD = 0.01
#: Default prior std of the log-combinations around the seed (the CAD values' uncertainty).
PRIOR_STD = 0.1

SCHEMA = 'sbj_analysis.identification/1'


@dataclasses.dataclass(frozen=True)
class IdentificationOutcome:
    """The result of `identify_bags`: the report dict, the parameter set and the fit."""

    report: dict[str, Any]
    params: Any
    fit: FitResult
    segments: list[Segment]


def load_segments(bags: Sequence[str | Path], *, max_rate_hz: float = 500.0
                  ) -> tuple[list[Segment], list[str]]:
    """Return the held-paddle segments of all bags, with notes on what was left out."""
    segments: list[Segment] = []
    notes: list[str] = []
    for bag in bags:
        contents = read_bag(bag, {JOINT_STATES})
        notes += [f'{Path(bag).name}: {p}' for p in contents.problems]
        states, more = joint_states_of(contents.topic(JOINT_STATES))
        notes += [f'{Path(bag).name}: {n}' for n in more]
        if states is None:
            raise IdentificationError(f'{bag} has no usable {JOINT_STATES} (topics: '
                                      f'{", ".join(sorted(contents.types)) or "none"}); record '
                                      'the held-paddle swings with the joint states')
        found, more = held_segments(states, Path(bag).name, max_rate_hz=max_rate_hz)
        notes += more
        if not found:
            notes.append(f'{Path(bag).name}: no stretch of at least 2 s with the paddle held '
                         'and the pendulum swinging')
        segments += found
    if not segments:
        raise IdentificationError('none of the bags holds a free swing with the paddle held '
                                  '(at least 2 s within 0.5 mm); record swings released at '
                                  '20-25 deg with the paddle fixed at a few positions')
    return segments, notes


def identify_bags(bags: Sequence[str | Path], *, seed_file: str | Path | None = None,
                  options: FitOptions | None = None, max_rate_hz: float = 500.0
                  ) -> IdentificationOutcome:
    """Fit the identifiable combinations to the bags and build the closest parameter set."""
    import sbj_model

    try:
        seed = sbj_model.load_params(seed_file)
    except sbj_model.ModelError as err:
        raise IdentificationError(f'the seed parameters cannot be loaded: {err}') from err
    segments, notes = load_segments(bags, max_rate_hz=max_rate_hz)
    return identify_segments(segments, notes, seed, seed_file=seed_file, options=options)


def identify_segments(segments: list[Segment], notes: list[str], seed: Any, *,
                      seed_file: str | Path | None = None, options: FitOptions | None = None
                      ) -> IdentificationOutcome:
    """Fit held-paddle segments (from bags or in memory) and build the closest parameter set.

    What `identify_bags` does once the segments are read; the in-process calibration calls it
    with the samples it recorded.
    """
    check = verify_combination_map(seed)
    positions = sorted({round(s.z_p, 3) for s in segments})
    if len(positions) < 3:
        notes.append(f'only {len(positions)} paddle position(s) ({positions} m): the z-dependence '
                     'of the inertia is barely determined; record at least three')
    opts = options or FitOptions(prior_std=PRIOR_STD)
    result = fit(segments, seed, opts)
    if not result.converged:
        notes.append(f'the fit stopped after {result.iterations} iterations without meeting '
                     f'the step tolerance (largest continuity gap {result.max_gap:.1e} rad)')
    analysis = identifiability(result, seed)
    params, scale, mismatch = closest_parameters(seed, result.combinations)
    report = _report(seed, seed_file, result, analysis, params, scale, mismatch, segments,
                     notes, opts, check)
    return IdentificationOutcome(report, params, result, segments)


def _report(seed: Any, seed_file: str | Path | None, result: FitResult, analysis: dict[str, Any],
            params: Any, scale: float, mismatch: float, segments: list[Segment],
            notes: list[str], options: FitOptions, check: float) -> dict[str, Any]:
    import numpy as np

    data_std = {name: float(math.sqrt(max(result.data_covariance[i, i], 0.0)))
                for i, name in enumerate(result.free)}
    combos = {}
    for name in COMBINATIONS:
        fixed = name == SCALE_REFERENCE
        combos[name] = {
            'unit': COMBINATION_UNITS[name], 'seed': result.seed_combinations[name],
            'fitted': result.combinations[name],
            'relative_change': math.exp(result.log_change[name]) - 1.0,
            'relative_std': result.std(name), 'relative_std_data': data_std.get(name, 0.0),
            'fixed': fixed,
        }
    ratios = {}
    for name, (numerator, denominator, unit) in RATIOS.items():
        value, std = result.ratio(name)
        vector = np.zeros(len(result.free))
        if numerator in result.free:
            vector[result.free.index(numerator)] += 1.0
        if denominator in result.free:
            vector[result.free.index(denominator)] -= 1.0
        std_data = math.sqrt(max(float(vector @ result.data_covariance @ vector), 0.0))
        seed_value = result.seed_combinations[numerator] / (
            result.seed_combinations[denominator] if denominator else 1.0)
        ratios[name] = {'unit': unit, 'seed': seed_value, 'fitted': value,
                        'relative_change': value / seed_value - 1.0, 'relative_std': std,
                        'relative_std_data': std_data,
                        'identified_by_data': std_data <= IDENTIFIED_STD}
    physical_flags = {p['name']: p['individually_identifiable']
                      for p in analysis['physical']['parameters']}
    physical = {name: {'seed': float(getattr(seed, name)), 'identified': float(getattr(params,
                                                                                       name)),
                       'relative_change': float(getattr(params, name)) / float(getattr(seed, name))
                       - 1.0,
                       'individually_identifiable': physical_flags[name]}
                for name in PHYSICAL}
    return {
        'schema': SCHEMA,
        'generated_by': f'sbj_analysis {__version__}',
        'seed_file': str(seed_file) if seed_file else 'nominal',
        'runs': [{'source': s.source, 'z_p': s.z_p, 'z_p_spread': s.z_p_spread,
                  'duration': s.duration, 'samples': int(s.t.size),
                  'amplitude_start_deg': math.degrees(float(np.max(np.abs(s.phi[:200])))),
                  'residual_rms': rms}
                 for s, (_, _, _, rms) in zip(segments, result.segment_rms, strict=True)],
        'fit': {'method': 'Gauss-Newton, condensed multiple shooting, RK4 per sample',
                'interval': options.interval_s, 'iterations': result.iterations,
                'converged': result.converged, 'residual_std': result.sigma,
                'residuals': result.n_residuals, 'max_continuity_gap': result.max_gap,
                'prior_relative_std': options.prior_std,
                'covariance_names': list(result.free),
                'covariance': result.covariance, 'data_covariance': result.data_covariance,
                'scale_fixed_by': f'{SCALE_REFERENCE} = m1 lc1 + (m2 + m3) l1 at its seed value',
                'combination_map_check': check},
        'combinations': combos,
        'ratios': ratios,
        'identifiability': analysis,
        'unidentifiable': [
            'a uniform scale of every mass, inertia and c_d (A0, P, m3, K1, K2, c_d together) '
            'leaves phi\'\' unchanged: fixed by holding K1 at the seed value; the parameter file '
            f'takes the scale closest to the seed ({scale:.4f})',
            'individually, only ' + ', '.join(n for n, f in physical_flags.items() if f) +
            ' are identifiable; ' + ', '.join(n for n, f in physical_flags.items() if not f) +
            ' only in the combinations (the file holds the set closest to the seed)',
        ] + [f'{name}: data std {r["relative_std_data"]:.1%}, not identified by these data '
             '(the value leans on the seed prior)'
             for name, r in ratios.items() if not r['identified_by_data']],
        'parameters': physical,
        'parameter_file': {'scale': scale, 'combination_mismatch': mismatch},
        'notes': notes,
    }


def format_summary(report: dict[str, Any], out: Path) -> str:
    """Return the human-readable summary printed by identify."""
    fit_info = report['fit']
    lines = [f'identify: {len(report["runs"])} held-paddle swing(s):']
    for run in report['runs']:
        lines.append(f'  {run["source"]}: z_p = {run["z_p"]:.4f} m, {run["duration"]:.1f} s from '
                     f'{run["amplitude_start_deg"]:.1f} deg, residual RMS '
                     f'{run["residual_rms"]:.2e} rad')
    lines.append(f'fit: {fit_info["method"]}, nodes every {fit_info["interval"]} s, '
                 f'{fit_info["iterations"]} iterations, '
                 f'{"converged" if fit_info["converged"] else "NOT converged"}; residual std '
                 f'{fit_info["residual_std"]:.2e} rad; prior std '
                 f'{fit_info["prior_relative_std"]} around the seed')
    lines += ['', f'{"combination":<14}{"seed":>12}{"fitted":>12}{"change":>9}{"std data":>10}'
                  f'{"std":>9}']
    for name, c in report['combinations'].items():
        std = 'fixed' if c['fixed'] else f'{c["relative_std"]:.2%}'
        std_data = 'fixed' if c['fixed'] else f'{c["relative_std_data"]:.2%}'
        lines.append(f'{name + " [" + c["unit"] + "]":<14}{c["seed"]:>12.6g}{c["fitted"]:>12.6g}'
                     f'{c["relative_change"]:>+9.2%}{std_data:>10}{std:>9}')
    lines += ['', f'{"scale-free":<14}{"seed":>12}{"fitted":>12}{"change":>9}{"std data":>10}'
                  f'{"std":>9}  identified by the data']
    for name, r in report['ratios'].items():
        lines.append(f'{name + " [" + r["unit"] + "]":<14}{r["seed"]:>12.6g}{r["fitted"]:>12.6g}'
                     f'{r["relative_change"]:>+9.2%}{r["relative_std_data"]:>10.2%}'
                     f'{r["relative_std"]:>9.2%}  {"yes" if r["identified_by_data"] else "no"}')
    ident = report['identifiability']
    lines += ['', 'identifiability (SVD of the sensitivity Jacobian, log-combinations):']
    for c in ident['combinations']:
        flag = '' if c['structurally_identifiable'] else '  UNIDENTIFIABLE'
        lines.append(f'  sv {c["singular_value"]:10.3e} (std {c["std_along"]:.1e}){flag}: '
                     f'{c["description"]}')
    lines.append(f'  physical parameters: rank {ident["physical"]["rank"]} of {len(PHYSICAL)}; '
                 'null space:')
    lines += [f'    {n["description"]}' for n in ident['physical']['null_space']]
    lines += ['', 'not identifiable:'] + [f'  - {u}' for u in report['unidentifiable']]
    lines += ['', f'{"parameter":<10}{"seed":>12}{"file":>12}{"change":>9}']
    for name, p in report['parameters'].items():
        lines.append(f'{name:<10}{p["seed"]:>12.6g}{p["identified"]:>12.6g}'
                     f'{p["relative_change"]:>+9.2%}'
                     f'{"" if p["individually_identifiable"] else "  (in combinations only)"}')
    if report['notes']:
        lines += ['', 'notes:'] + [f'  - {n}' for n in report['notes']]
    lines += ['', f'wrote {out} (loads with sbj_model.load_params)']
    return '\n'.join(lines) + '\n'


def build_parser(prog: str = 'ros2 run sbj_analysis identify') -> argparse.ArgumentParser:
    """Return the command-line parser of identify."""
    parser = argparse.ArgumentParser(
        prog=prog, description='Identify the SBJ model parameters the data can determine from '
        'free swings recorded with the paddle held at several positions (paper Section II.B). '
        'Writes a parameter file every node accepts and a JSON report next to it.')
    parser.add_argument('bags', nargs='+', type=Path, help='bags with /sbj/joint_states')
    parser.add_argument('-o', '--output', type=Path, default=Path('identified_params.yaml'),
                        help='parameter file to write (default identified_params.yaml)')
    parser.add_argument('--seed-params', type=Path, default=None,
                        help='parameter file the fit starts from (default: the nominal file)')
    parser.add_argument('--report', type=Path, default=None,
                        help='JSON report (default: <output stem>.identification.json)')
    parser.add_argument('--interval-s', type=float, default=0.15,
                        help='shooting interval [s] (default 0.15)')
    parser.add_argument('--prior-std', type=float, default=PRIOR_STD,
                        help='relative std of the seed prior on each combination (default 0.1; '
                        '0 disables it)')
    parser.add_argument('--max-rate-hz', type=float, default=500.0,
                        help='thin the joint states to at most this rate (default 500)')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the identification; return 0, or 1 with the reason on stderr."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not 0.02 <= args.interval_s <= 1.0:
        parser.error('--interval-s must lie in [0.02, 1.0] s')
    if args.prior_std < 0.0 or args.max_rate_hz <= 0.0:
        parser.error('--prior-std must not be negative and --max-rate-hz must be positive')
    options = FitOptions(interval_s=args.interval_s,
                         prior_std=args.prior_std if args.prior_std > 0.0 else None)
    try:
        import sbj_model
    except ImportError as err:
        print(f'identify: error: sbj_model is not importable ({err}); source sbj_ws/setup.bash '
              '(identification needs the model and casadi)', file=sys.stderr)
        return 1
    try:
        outcome = identify_bags(args.bags, seed_file=args.seed_params, options=options,
                                max_rate_hz=args.max_rate_hz)
        comment = (f'Identified by sbj_analysis {__version__} from '
                   f'{", ".join(str(b) for b in args.bags)}\n'
                   f'seed: {args.seed_params or "nominal"}; see the identification report for '
                   'what the data determine')
        sbj_model.save_params(outcome.params, args.output, comment=comment)
        sbj_model.load_params(args.output)
        report_path = args.report or args.output.with_name(args.output.stem
                                                           + '.identification.json')
        write_atomic(report_path, json.dumps(clean(outcome.report), indent=2) + '\n')
    except (AnalysisError, sbj_model.ModelError, OSError) as err:
        print(f'identify: error: {err}', file=sys.stderr)
        return 1
    sys.stdout.write(format_summary(outcome.report, args.output))
    print(f'identify: wrote {args.output} and {report_path}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
