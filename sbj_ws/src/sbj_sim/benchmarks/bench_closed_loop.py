"""The paper's experiments in the offline closed loop, full length; prints the figures.

V.A: 60 s at 20 deg, true robot m1 +5 %, m2 -5 %, m3 +5 %, c_d -5 % and the reversed signs,
0.01 deg encoder noise, with the ball; V.B: 60 s with the ball at every amplitude of (30); V.C:
the push (3.9 deg, -53.5 deg/s) without the ball. Each for the feedback modes given.
Run: source sbj_ws/setup.bash && python sbj_ws/src/sbj_sim/benchmarks/bench_closed_loop.py
"""

from __future__ import annotations

import argparse
import math
import sys

from sbj_model import load_params, scaled
from sbj_planner.ladder import PAPER_AMPLITUDES_DEG
from sbj_sim.closed_loop import LoopConfig, Push, run
from sbj_sim.simulate import load_tables

MISMATCH = {'m1': 1.05, 'm2': 0.95, 'm3': 1.05, 'c_d': 0.95}


def row(name: str, s: dict) -> str:
    """Format one run's summary."""
    drops = '-' if s['drops'] is None else str(s['drops'])
    recovery = s['recovery_half_swings'][0] if s['recovery_half_swings'] else '-'
    return (f'| {name} | {s["impacts"]} | {s["delta_phi_mean_deg"]:+.3f} +- '
            f'{s["delta_phi_std_deg"]:.3f} | {s["delta_phi_dot_mean_deg_s"]:+.2f} +- '
            f'{s["delta_phi_dot_std_deg_s"]:.2f} | {drops} | {recovery} | '
            f'{s["real_time_factor"]:.0f}x |')


def main() -> int:
    """Run the experiments and print a markdown table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--feedback', nargs='+', default=['nearest', 'interpolated'])
    parser.add_argument('--bias-gain', type=float, nargs='+', default=[0.0, 0.3])
    parser.add_argument('--skip-sweep', action='store_true')
    args = parser.parse_args()
    params = load_params()
    tables = load_tables(params, list(PAPER_AMPLITUDES_DEG), None)
    print('| run | impacts | delta_phi deg | delta_phi_dot deg/s | drops | recovery half-swings '
          '| speed |')
    print('|---|---|---|---|---|---|---|')
    reversed_ = {k: 2.0 - v for k, v in MISMATCH.items()}
    for feedback in args.feedback:
        for gain in args.bias_gain:
            tag = f'{feedback}, bias gain {gain:g}'
            for label, mismatch in (('+5/-5 %', MISMATCH), ('reversed', reversed_)):
                s = run(params, scaled(params, **mismatch), tables, LoopConfig(
                    duration_s=60.0, encoder_noise_deg=0.01, feedback=feedback,
                    bias_gain=gain)).summary
                print(row(f'V.A {label}, {tag}', s))
            s = run(params, params, tables, LoopConfig(
                duration_s=60.0, ball=False, feedback=feedback, bias_gain=gain,
                pushes=(Push(10.0, math.radians(3.9), math.radians(-53.5)),))).summary
            print(row(f'V.C push, {tag}', s))
    if not args.skip_sweep:
        for amplitude in PAPER_AMPLITUDES_DEG:
            s = run(params, scaled(params, **MISMATCH), tables, LoopConfig(
                amplitude_deg=amplitude, duration_s=60.0, encoder_noise_deg=0.01,
                bias_gain=0.3)).summary
            print(row(f'V.B {amplitude:g} deg, +5/-5 %, nearest, bias gain 0.3', s))
    return 0


if __name__ == '__main__':
    sys.exit(main())
