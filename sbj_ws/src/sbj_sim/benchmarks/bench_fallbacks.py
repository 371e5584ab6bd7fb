"""Late and lost table answers offline: how many fall back, and whether the ball stays up.

The offline loop's table source draws each answer's latency (sbj_sim.latency): normal around
8 ms (sd 2 ms) as measured in the graph, plus a share of answers that come 60 ms after their
impact (after the transition began) and a share that never come. For each share, 60 s at
20 deg with the ball on the nominal and on the +-5 % robot (0.01 deg encoder noise), several
seeds; prints the drawn share, the fallback share the supervisor counted, and the drops.
Run: source sbj_ws/setup.bash && python sbj_ws/src/sbj_sim/benchmarks/bench_fallbacks.py
"""

from __future__ import annotations

import argparse
import sys

from sbj_model import load_params, scaled
from sbj_sim.closed_loop import LoopConfig, run
from sbj_sim.latency import LatencyModel
from sbj_sim.simulate import load_tables

ROBOTS = {'nominal': {}, '+-5 %': {'m1': 1.05, 'm2': 0.95, 'm3': 1.05, 'c_d': 0.95}}


def main() -> int:
    """Run the sweep and print a markdown table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--late', type=float, nargs='+', default=[0.0, 0.05, 0.1, 0.2, 0.3,
                                                                   0.5])
    parser.add_argument('--lost', type=float, default=0.0)
    parser.add_argument('--seeds', type=int, default=3)
    parser.add_argument('--duration-s', type=float, default=60.0)
    args = parser.parse_args()
    params = load_params()
    tables = load_tables(params, [20.0], None)
    print('| robot | late share asked | lost | fallbacks / requests | runs without a drop '
          '| std delta_phi deg | std delta_phi_dot deg/s |')
    print('|---|---|---|---|---|---|---|')
    for label, robot in ROBOTS.items():
        for late in args.late:
            latency = LatencyModel('normal', value_s=0.008, spread_s=0.002, late_fraction=late,
                                   loss_fraction=args.lost)
            fallbacks = requests = kept = 0
            std_phi, std_dot = [], []
            for seed in range(args.seeds):
                s = run(params, scaled(params, **robot), tables, LoopConfig(
                    duration_s=args.duration_s, latency=latency, encoder_noise_deg=0.01,
                    seed=seed)).summary
                fallbacks += s['fallbacks']
                requests += s['table_requests']
                kept += s['drops'] == 0
                std_phi.append(s['delta_phi_std_deg'])
                std_dot.append(s['delta_phi_dot_std_deg_s'])
            print(f'| {label} | {100 * late:g} % | {100 * args.lost:g} % | {fallbacks} / '
                  f'{requests} = {100 * fallbacks / requests:.1f} % | {kept} of {args.seeds} '
                  f'| {max(std_phi):.3f} | {max(std_dot):.2f} |', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
