"""Identify a mismatched true robot from simulated swings, then compare the closed-loop bias.

1. record identification runs of the true robot (m1 +5 %, m2 -5 %, m3 +5 %, c_d -5 %), the
   paddle held at 0.02, 0.09 and 0.16 m, 20 s each from 25 deg;
2. identify with sbj_analysis; 3. build the 20 deg table for the identified parameters;
4. juggle 60 s at 20 deg with the paper's feedback, planning with the nominal and with the
   identified parameters: the mean of delta_phi_dot is the bias the model error leaves.
Run: source sbj_ws/setup.bash && python sbj_ws/src/sbj_sim/benchmarks/bench_identification.py
"""

from __future__ import annotations

from pathlib import Path
import sys
import tempfile

from sbj_analysis.identify import main as identify
from sbj_model import load_params, scaled
from sbj_sim.closed_loop import LoopConfig, run
from sbj_sim.identification_run import record_identification_runs
from sbj_sim.simulate import load_tables


def main() -> int:
    """Print the bias with nominal and with identified planning parameters."""
    nominal = load_params()
    true = scaled(nominal, m1=1.05, m2=0.95, m3=1.05, c_d=0.95)
    work = Path(tempfile.mkdtemp(prefix='sbj_ident_'))
    bags = record_identification_runs(true, work / 'runs', encoder_noise_deg=0.01)
    identified_file = work / 'identified.yaml'
    assert identify([str(b) for b in bags] + ['-o', str(identified_file)]) == 0
    identified = load_params(identified_file)
    print('| planning parameters | delta_phi deg | delta_phi_dot deg/s | drops |')
    print('|---|---|---|---|')
    for name, planning in (('nominal', nominal), ('identified', identified)):
        tables = load_tables(planning, [20.0], None, quiet=True)
        s = run(planning, true, tables, LoopConfig(duration_s=60.0,
                                                   encoder_noise_deg=0.01)).summary
        print(f'| {name} | {s["delta_phi_mean_deg"]:+.3f} +- {s["delta_phi_std_deg"]:.3f} | '
              f'{s["delta_phi_dot_mean_deg_s"]:+.3f} +- {s["delta_phi_dot_std_deg_s"]:.3f} | '
              f'{s["drops"]} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
