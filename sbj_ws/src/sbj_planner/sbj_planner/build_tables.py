"""`ros2 run sbj_planner build_tables`: build the lookup tables, in parallel over processes."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
import math
import multiprocessing
from pathlib import Path
import sys
import tempfile
import threading
import time

from sbj_model import ModelError, ModelParams, load_params
from tqdm import tqdm

from sbj_planner.errors import PlannerError
from sbj_planner.ladder import PAPER_AMPLITUDES_DEG
from sbj_planner.tables import (
    BuildSettings,
    DeviationGrid,
    TableSummary,
    build,
    default_table_dir,
    load_or_none,
    table_path,
)

#: One build at a time in a process. CasADi's solvers and the functions the lru caches share are
#: not thread-safe: Dask workers with several threads, or several workers in one process
#: (LocalCluster(processes=False)), crashed (malloc heap corruption) building two amplitudes.
_BUILD_LOCK = threading.Lock()


def build_and_save(params: ModelParams, amplitude_rad: float, grid: DeviationGrid,
                   settings: BuildSettings, out: Path, compiled: bool = True) -> TableSummary:
    """Build one amplitude's table and write it (a worker process runs this).

    compiled: the RK4 stage compiled to C from the disk cache (see `tables.build`).
    """
    with _BUILD_LOCK:
        table = build(params, amplitude_rad, grid=grid, settings=settings, compiled=compiled)
    table.save(table_path(out, amplitude_rad))
    return TableSummary.of(table)


def make_executor(jobs: int, scheduler: str | None) -> Executor:
    """Return the executor: local processes, or a Dask cluster at a scheduler address."""
    if scheduler:
        try:
            from distributed import Client
        except ImportError as err:
            raise PlannerError('--scheduler needs dask.distributed (pip install distributed)'
                               ) from err
        # distributed has no type hints: its Client and executor are untyped.
        return Client(scheduler).get_executor()  # type: ignore[no-untyped-call,no-any-return]
    # Fresh interpreters: casadi objects and the parent's threads never cross a fork.
    return ProcessPoolExecutor(max_workers=jobs,
                               mp_context=multiprocessing.get_context('spawn'))


def format_summary(rows: Sequence[TableSummary]) -> str:
    """Return the summary table the CLI prints."""
    lines = [f'{"amp deg":>8} {"exact":>5} {"relaxed":>7} {"worst e_phi deg":>15} '
             f'{"worst e_phid deg/s":>18} {"max |u|":>8} {"z_p range m":>15} '
             f'{"median ms":>9} {"seconds":>7}']
    for r in sorted(rows, key=lambda r: r.amplitude_deg):
        lines.append(
            f'{r.amplitude_deg:8.2f} {r.exact:5d} {r.relaxed:7d} '
            f'{r.worst_final_error_deg:15.5f} {r.worst_final_error_deg_s:18.5f} '
            f'{r.max_abs_u:8.3f} {r.z_p_min:7.4f}-{r.z_p_max:.4f} '
            f'{1000 * r.median_entry_s:9.2f} {r.seconds:7.2f}')
    return '\n'.join(lines)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """Parse the command line."""
    parser = argparse.ArgumentParser(prog='ros2 run sbj_planner build_tables',
                                     description=__doc__)
    which = parser.add_mutually_exclusive_group()
    which.add_argument('--amplitudes-deg', type=float, nargs='+', metavar='DEG',
                       help='amplitudes to build (default: all of the paper\'s (30))')
    which.add_argument('--all', action='store_true', help="all 13 amplitudes of (30)")
    parser.add_argument('--out', type=Path, default=None,
                        help='output folder (default: the user cache folder for these '
                        'parameters)')
    parser.add_argument('--params', type=Path, default=None,
                        help='model parameter file (default: the nominal file)')
    parser.add_argument('--solver', choices=('fatrop', 'ipopt'), default='fatrop')
    parser.add_argument('--jobs', type=int, default=2, help='worker processes (default 2)')
    parser.add_argument('--intervals', type=int, default=60, help='control intervals N')
    parser.add_argument('--grid', type=int, nargs=2, default=(7, 7), metavar=('NA', 'NB'),
                        help='grid points in delta_phi and delta_phi_dot (default 7 7)')
    parser.add_argument('--span-deg', type=float, nargs=2, default=(0.5, 3.0),
                        metavar=('PHI', 'PHI_DOT'),
                        help='half widths of the intervals (23): deg and deg/s '
                        '(default 0.5 3)')
    parser.add_argument('--scheduler', default=None, metavar='tcp://HOST:PORT',
                        help='run on a Dask distributed cluster instead of local processes')
    parser.add_argument('--missing-only', action='store_true',
                        help='skip amplitudes whose table in --out loads and was built with '
                        'these settings')
    parser.add_argument('--uncompiled', action='store_true',
                        help='solve with the uncompiled (SX) functions instead of the stage '
                        'compiled to C and cached on disk (slower; same tables within solver '
                        'tolerance)')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f'--jobs must be at least 1, got {args.jobs}')
    if args.intervals < 2:
        parser.error(f'--intervals must be at least 2, got {args.intervals}')
    if min(args.grid) < 1:
        parser.error(f'--grid needs at least one point per axis, got {args.grid}')
    if not all(math.isfinite(a) and a >= 0 for a in args.span_deg):
        parser.error(f'--span-deg must be finite and non-negative, got {args.span_deg}')
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Build the tables; print a summary; exit non-zero if any amplitude failed."""
    args = parse_args(argv)
    try:
        params = load_params(args.params)
    except (ModelError, OSError) as err:
        print(f'build_tables: {err}', file=sys.stderr)
        return 1
    amplitudes_deg = args.amplitudes_deg or list(PAPER_AMPLITUDES_DEG)
    grid = DeviationGrid.uniform(args.span_deg[0], args.span_deg[1], *args.grid)
    settings = BuildSettings(n_intervals=args.intervals, solver=args.solver)
    out = args.out or default_table_dir(params)
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix='.write_test_'):
            pass
    except OSError as err:
        print(f'build_tables: cannot write tables into {out}: {err.strerror}; give a folder '
              'you can write with --out', file=sys.stderr)
        return 1
    if args.missing_only:
        present = [a for a in amplitudes_deg
                   if load_or_none(out, params, math.radians(a), settings)[0] is not None]
        amplitudes_deg = [a for a in amplitudes_deg if a not in present]
        if present:
            print(f'build_tables: {len(present)} tables already in {out}, kept')
        if not amplitudes_deg:
            return 0
    print(f'build_tables: {len(amplitudes_deg)} amplitudes x {grid.shape[0] * grid.shape[1]} '
          f'entries, {args.solver}, N = {args.intervals}, '
          f'{"uncompiled" if args.uncompiled else "compiled stage"}, '
          f'{f"on {args.scheduler}" if args.scheduler else f"{args.jobs} jobs"}, into {out}')
    started = time.perf_counter()
    rows: list[TableSummary] = []
    failures: list[str] = []
    try:
        executor = make_executor(args.jobs, args.scheduler)
    except (PlannerError, OSError, ValueError) as err:
        print(f'build_tables: {err}', file=sys.stderr)
        return 1
    with executor, tqdm(total=len(amplitudes_deg), unit='amp', disable=args.quiet,
                        file=sys.stderr) as bar:
        futures: dict[Future[TableSummary], float] = {
            executor.submit(build_and_save, params, math.radians(a), grid, settings, out,
                            not args.uncompiled): a
            for a in amplitudes_deg}
        for future in as_completed(futures):
            amp = futures[future]
            try:
                rows.append(future.result())
            except (PlannerError, ModelError) as err:
                failures.append(f'{amp:g} deg: {err}')
            bar.update(1)
            bar.set_postfix_str(f'{amp:g} deg')
    if rows:
        print(format_summary(rows))
    print(f'build_tables: {len(rows)} tables in {time.perf_counter() - started:.2f} s wall')
    for failure in failures:
        print(f'build_tables: FAILED {failure}', file=sys.stderr)
    return 1 if failures else 0
