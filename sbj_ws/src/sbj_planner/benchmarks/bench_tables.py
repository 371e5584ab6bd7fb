"""The table build, old code against new in one run: wall time, median entry, exact/relaxed.

Runs `build_tables` (same arguments) as separate processes, one after the other:
  old        the committed code (`git archive HEAD` of sbj_model and sbj_planner on PYTHONPATH,
             or --old-ref), its uncompiled SX route;
  new cold   the working tree with an empty compiled-code cache (the compile included);
  new warm   the working tree again, with the cache the cold run filled.
Wall time is the whole process (interpreter start, imports, workers, compile, solves), as a user
waits for it. The tables of each run are loaded and compared with the old ones: exact/relaxed
flags per entry, and the largest difference of the final errors and of the states.

Usage (repository root, after `source sbj_ws/setup.bash`):
  python sbj_ws/src/sbj_planner/benchmarks/bench_tables.py                # --all --jobs 2
  python sbj_ws/src/sbj_planner/benchmarks/bench_tables.py --amplitudes-deg 20 25 30 --repeat 2
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import dataclasses
import math
import os
from pathlib import Path
import re
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time

import numpy as np
from sbj_model import load_params, params_hash
from sbj_planner.ladder import PAPER_AMPLITUDES_DEG
from sbj_planner.table_store import AmplitudeTable, load_table, table_file_name
from sbj_planner.tables import weighted_error

REPO = Path(__file__).resolve().parents[4]
SOURCES = ('sbj_ws/src/sbj_model', 'sbj_ws/src/sbj_planner')
_RUN = ('import sys; from sbj_planner.build_tables import main; '
        'sys.exit(main(sys.argv[1:]))')
_ROW = re.compile(r'^\s*(\d+\.\d+)\s+(\d+)\s+(\d+)\s+\S+\s+\S+\s+\S+\s+\S+\s+(\S+)\s+(\S+)\s*$')


@dataclasses.dataclass
class Run:
    """One build_tables process."""

    label: str
    wall_s: float
    counts: dict[float, tuple[int, int]]   # amplitude deg -> (exact, relaxed)
    median_entry_ms: dict[float, float]
    tables: dict[float, AmplitudeTable]


def _export(ref: str, into: Path) -> Path:
    """Unpack sbj_model and sbj_planner at a git ref; return the folder to put on PYTHONPATH."""
    into.mkdir(parents=True)
    archive = into / 'old.tar'
    with archive.open('wb') as handle:
        subprocess.run(['git', '-C', str(REPO), 'archive', ref, *SOURCES], stdout=handle,
                       check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(into, filter='data')
    return into


def _pythonpath(root: Path) -> str:
    paths = [str(root / s) for s in SOURCES]
    return os.pathsep.join([*paths, os.environ.get('PYTHONPATH', '')])


def _build(label: str, root: Path, out: Path, args: Sequence[str], env_extra: dict[str, str],
           amplitudes_deg: Sequence[float]) -> Run:
    env = {**os.environ, 'PYTHONPATH': _pythonpath(root), **env_extra}
    started = time.perf_counter()
    done = subprocess.run([sys.executable, '-c', _RUN, *args, '--out', str(out), '--quiet'],
                          env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - started
    if done.returncode != 0:
        raise SystemExit(f'{label}: build_tables failed ({done.returncode}):\n{done.stdout}\n'
                         f'{done.stderr}')
    counts: dict[float, tuple[int, int]] = {}
    medians: dict[float, float] = {}
    for line in done.stdout.splitlines():
        match = _ROW.match(line)
        if match:
            amp = float(match[1])
            counts[amp] = (int(match[2]), int(match[3]))
            medians[amp] = float(match[4])
    expected_hash = params_hash(load_params())
    tables = {a: load_table(out / table_file_name(math.radians(a)), expected_hash)
              for a in amplitudes_deg}
    return Run(label, wall, counts, medians, tables)


def _compare(new: Run, old: Run) -> str:
    """Return how new's tables differ from old's: flags, then the entries both agree on."""
    changed: list[str] = []
    final = states = 0.0
    for a in sorted(old.tables):
        n, o = new.tables[a], old.tables[a]
        same = n.relaxed == o.relaxed
        for i, j in zip(*np.nonzero(~same), strict=True):
            changed.append(
                f'{a:g} deg ({i}, {j}): {"relaxed" if o.relaxed[i, j] else "exact"} -> '
                f'{"relaxed" if n.relaxed[i, j] else "exact"}, weighted final error '
                f'{weighted_error(o.final_error[i, j]):.3g} -> '
                f'{weighted_error(n.final_error[i, j]):.3g}')
        final = max(final, float(np.max(np.abs(n.final_error - o.final_error)[same])))
        states = max(states, float(np.max(np.abs(n.states - o.states)[same])))
    return (f'{len(changed)} entries changed flag{": " if changed else ""}{"; ".join(changed)}; '
            f'entries with the same flag: max |final error diff| {final:.1e} (rad, rad/s), '
            f'max |state diff| {states:.1e}')


def main(argv: Sequence[str] | None = None) -> int:
    """Run old, new cold and new warm builds; print the figures and the comparison."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--amplitudes-deg', type=float, nargs='+', default=None)
    parser.add_argument('--jobs', type=int, default=2)
    parser.add_argument('--repeat', type=int, default=1, help='rounds of (old, new warm)')
    parser.add_argument('--old-ref', default='HEAD', help='git ref of the old code')
    parser.add_argument('--old-uncompiled-flag', action='store_true',
                        help='old = the working tree with --uncompiled (instead of the ref)')
    args = parser.parse_args(argv)
    amplitudes = list(args.amplitudes_deg or PAPER_AMPLITUDES_DEG)
    which = ['--amplitudes-deg', *(f'{a:g}' for a in amplitudes)]
    common = [*which, '--jobs', str(args.jobs)]
    with tempfile.TemporaryDirectory(prefix='bench_tables_') as scratch_name:
        scratch = Path(scratch_name)
        cache = scratch / 'compiled'
        if args.old_uncompiled_flag:
            old_root, old_args = REPO, [*common, '--uncompiled']
        else:
            old_root, old_args = _export(args.old_ref, scratch / 'old'), common
        runs: list[Run] = []
        env = {'SBJ_COMPILED_CACHE': str(cache)}
        runs.append(_build('old', old_root, scratch / 'out_old0', old_args, env, amplitudes))
        runs.append(_build('new cold', REPO, scratch / 'out_cold', common, env, amplitudes))
        for k in range(args.repeat):
            if k:
                runs.append(_build('old', old_root, scratch / f'out_old{k}', old_args, env,
                                   amplitudes))
            runs.append(_build('new warm', REPO, scratch / f'out_warm{k}', common, env,
                               amplitudes))
    old = runs[0]
    print(f'{len(amplitudes)} amplitudes, --jobs {args.jobs}; old = '
          f'{"working tree --uncompiled" if args.old_uncompiled_flag else args.old_ref}')
    print(f'{"run":<9} {"wall s":>7} {"median of medians ms":>20}  exact/relaxed per amplitude')
    for run in runs:
        pairs = ' '.join(f'{a:g}:{e}/{r}' for a, (e, r) in sorted(run.counts.items()))
        print(f'{run.label:<9} {run.wall_s:7.2f} '
              f'{statistics.median(run.median_entry_ms.values()):20.2f}  {pairs}')
    for run in runs[1:]:
        print(f'{run.label}: {_compare(run, old)}')
    olds = [r.wall_s for r in runs if r.label == 'old']
    warms = [r.wall_s for r in runs if r.label == 'new warm']
    cold = next(r.wall_s for r in runs if r.label == 'new cold')
    print(f'ratios old / new: warm {statistics.median(olds) / statistics.median(warms):.2f}x, '
          f'cold {olds[0] / cold:.2f}x (wall, whole process)')
    for label in ('old', 'new warm'):
        medians = [m for r in runs if r.label == label for m in r.median_entry_ms.values()]
        print(f'{label}: median entry per amplitude {min(medians):.1f} to {max(medians):.1f} ms')
    return 0


if __name__ == '__main__':
    sys.exit(main())
