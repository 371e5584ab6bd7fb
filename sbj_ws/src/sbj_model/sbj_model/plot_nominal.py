"""Draw the paper's Fig. 4: the nominal trajectory over one swing, left impact to right impact.

Usage: ros2 run sbj_model plot_nominal --amplitude-deg 20 -o fig4.png
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import math
from pathlib import Path
import sys

from matplotlib.figure import Figure
import numpy as np

from sbj_model.errors import ModelError
from sbj_model.ocp import DEFAULT_INTERVALS, SOLVERS, NominalTrajectory, nominal_trajectory
from sbj_model.params import ModelParams, load_params

_PROG = 'plot_nominal'


def _amplitude_deg(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
    if not 0.0 < value < 90.0:
        raise argparse.ArgumentTypeError(f'{value} deg is outside (0, 90) deg')
    return value


def _intervals(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
    if value < 2:
        raise argparse.ArgumentTypeError(f'need at least 2 intervals, got {value}')
    return value


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=_PROG, description="Draw the nominal trajectory of one swing (the paper's Fig. 4).")
    parser.add_argument('--amplitude-deg', type=_amplitude_deg, default=20.0,
                        help='juggling amplitude Phi in degrees (default 20)')
    parser.add_argument('-o', '--output', type=Path, default=Path('fig4.png'),
                        help='image file to write; the extension picks the format '
                             '(default fig4.png)')
    parser.add_argument('--params', type=Path, default=None,
                        help='model parameter file (default: the nominal file)')
    parser.add_argument('--solver', choices=SOLVERS, default='fatrop',
                        help='NLP solver (default fatrop)')
    parser.add_argument('--intervals', type=_intervals, default=DEFAULT_INTERVALS,
                        help=f'shooting intervals N (default {DEFAULT_INTERVALS})')
    return parser


def draw_nominal(params: ModelParams, nominal: NominalTrajectory) -> Figure:
    """Return a figure of phi, phi', z_p, z_p' and u over one swing (angles in degrees)."""
    constants = nominal.constants
    tau = params.tau
    t_flight = constants.flight_time
    figure = Figure(figsize=(7.0, 9.0), constrained_layout=True)
    axes = figure.subplots(5, 1, sharex=True)
    labels = (r'$\phi$ [deg]', r'$\dot\phi$ [deg/s]', r'$z_p$ [m]', r'$\dot z_p$ [m/s]',
              r'$u$ [m/s$^2$]')
    scale = (180.0 / math.pi, 180.0 / math.pi, 1.0, 1.0)

    # The paddle is exact and piecewise quadratic; sample it finely.
    fine = np.linspace(-tau, t_flight + tau, 2001)
    paddle_z, paddle_v, _ = nominal.paddle_reference(fine)
    transition = (fine >= tau) & (fine <= t_flight - tau)
    impacts = (constants.impact_state_left, constants.impact_state_right)
    boundaries = (constants.state_after_left_strike, constants.state_before_right_strike)
    for i in range(4):
        ax = axes[i]
        for strike in (nominal.strike_left, nominal.strike_right):
            ax.plot(strike.t, strike.states[:, i] * scale[i], 'k-', lw=1.6)
        if i < 2:
            ax.plot(nominal.t, nominal.states[:, i] * scale[i], 'k--', lw=1.2)
        else:
            values = paddle_z if i == 2 else paddle_v
            ax.plot(fine[transition], values[transition], 'k--', lw=1.2)
        ax.plot([0.0, t_flight], [s[i] * scale[i] for s in impacts], 'ko', ms=6)
        ax.plot([tau, t_flight - tau], [s[i] * scale[i] for s in boundaries], 'ks', ms=5)
        ax.set_ylabel(labels[i])
        ax.grid(True, alpha=0.3)
    axes[2].axhline(params.z_p_min, color='0.6', lw=0.8)
    axes[2].axhline(params.z_p_max, color='0.6', lw=0.8)

    ax = axes[4]
    for strike in (nominal.strike_left, nominal.strike_right):
        ax.plot(strike.t, strike.controls, 'k-', lw=1.6)
    ax.step(nominal.t, np.append(nominal.controls, nominal.controls[-1]), 'k--', lw=1.2,
            where='post')
    for limit in (-params.u_max, params.u_max):
        ax.axhline(limit, color='0.6', lw=0.8)
    ax.set_ylabel(labels[4])
    ax.set_xlabel(r'$t - t_{i,l}$ [s]')
    ax.grid(True, alpha=0.3)
    ax.set_xlim(-tau, t_flight + tau)
    axes[0].set_title(
        rf'Nominal trajectory at $\Phi$ = {math.degrees(constants.amplitude):.1f} deg, '
        rf'$\int u^2 dt$ = {nominal.cost:.2f} m$^2$/s$^3$' '\n'
        r'strikes (solid), impacts ($\bullet$), boundary states ($\blacksquare$), '
        r'optimised transition (dashed)', fontsize=9)
    return figure


def main(argv: Sequence[str] | None = None) -> int:
    """Solve the nominal problem and write Fig. 4; return the exit status."""
    args = _parser().parse_args(argv)
    try:
        params = load_params(args.params)
        nominal = nominal_trajectory(params, math.radians(args.amplitude_deg),
                                     n_intervals=args.intervals, solver=args.solver)
    except ModelError as err:
        print(f'{_PROG}: error: {err}', file=sys.stderr)
        return 1
    figure = draw_nominal(params, nominal)
    try:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        figure.savefig(args.output, dpi=150)
    except (OSError, ValueError) as err:
        print(f'{_PROG}: error: cannot write {args.output}: {err}', file=sys.stderr)
        return 1
    print(f'{_PROG}: wrote {args.output} (amplitude {args.amplitude_deg:g} deg, cost '
          f'{nominal.cost:.4f} m^2/s^3, {args.solver} {nominal.solve_time_s * 1e3:.1f} ms)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
