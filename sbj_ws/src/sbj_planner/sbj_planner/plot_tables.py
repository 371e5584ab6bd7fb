"""`ros2 run sbj_planner plot_tables`: the paper's Fig. 5, table entries around the nominal."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import math
from pathlib import Path
import sys

import numpy as np
from sbj_model import ModelError, load_params

from sbj_planner.errors import PlannerError
from sbj_planner.tables import BuildSettings, build, default_table_dir, load_or_none, table_path


def main(argv: Sequence[str] | None = None) -> int:
    """Plot a selection of one amplitude's entries (dashed) around the nominal (solid)."""
    parser = argparse.ArgumentParser(prog='ros2 run sbj_planner plot_tables', description=__doc__)
    parser.add_argument('--amplitude-deg', type=float, default=20.0)
    parser.add_argument('-o', '--out', type=Path, default=Path('fig5.png'))
    parser.add_argument('--params', type=Path, default=None)
    parser.add_argument('--table-dir', type=Path, default=None)
    args = parser.parse_args(argv)
    try:
        params = load_params(args.params)
        amplitude = math.radians(args.amplitude_deg)
        directory = args.table_dir or default_table_dir(params)
        table, why = load_or_none(directory, params, amplitude, BuildSettings())
        if table is None:
            print(f'plot_tables: building the {args.amplitude_deg:g} deg table ({why})',
                  file=sys.stderr)
            table = build(params, amplitude)
            table.save(table_path(directory, amplitude))
    except (ModelError, PlannerError, OSError, ValueError) as err:
        print(f'plot_tables: {err}', file=sys.stderr)
        return 1
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    na, nb = table.grid.shape
    # The corners and edge midpoints of the grid, as in the paper's selection.
    picks = sorted({(a, b) for a in (0, na // 2, na - 1) for b in (0, nb // 2, nb - 1)}
                   - {(na // 2, nb // 2)})
    tau = params.tau
    labels = ('phi [deg]', 'phi\' [deg/s]', 'z_p [m]', 'z_p\' [m/s]')
    scale = (180 / math.pi, 180 / math.pi, 1.0, 1.0)
    fig, axes = plt.subplots(5, 1, figsize=(8, 11), sharex=True)
    for a, b in picks:
        t = tau + table.t[a, b]
        style = ':' if table.relaxed[a, b] else '--'
        for k in range(4):
            axes[k].plot(t, table.states[a, b, :, k] * scale[k], style, lw=0.9)
        axes[4].step(t[:-1], table.controls[a, b], style, where='post', lw=0.9)
    t = tau + table.nominal_t
    for k in range(4):
        axes[k].plot(t, table.nominal_states[:, k] * scale[k], 'k-', lw=1.8)
        axes[k].set_ylabel(labels[k])
    axes[4].step(t[:-1], table.nominal_controls, 'k-', where='post', lw=1.8)
    axes[4].set_ylabel('u [m/s^2]')
    axes[4].set_xlabel('t after the left impact [s]')
    axes[0].set_title(f'Table at {args.amplitude_deg:g} deg: nominal (solid), exact entries '
                      f'(dashed), relaxed (dotted); {int(np.sum(~table.relaxed))} exact, '
                      f'{int(np.sum(table.relaxed))} relaxed of {na * nb}', fontsize=9)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    plt.close(fig)
    print(f'plot_tables: wrote {args.out}')
    return 0
