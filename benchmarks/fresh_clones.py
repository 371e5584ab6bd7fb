"""Run the README's test command on N fresh clones of main, back to back; summarise each.

Each run: `git clone` of the repository's main branch into a new temporary folder, then
`make test` there (set-up included, as a newcomer types it), its output kept in a log. Prints
one line a clone (commit, exit code, pytest's last line, minutes) and the tally, and exits 1
unless every clone passed. A failing clone's log names the test; its folder is kept.
Run: python benchmarks/fresh_clones.py --clones 5
"""

from __future__ import annotations

import argparse
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time

REPO = Path(__file__).resolve().parents[1]
SUMMARY = re.compile(r'^=+ (.*(passed|failed|error).*) =+$')


def pytest_summary(log: str) -> str:
    """Return pytest's final tally line, or a note that there is none."""
    lines = [m.group(1) for line in log.splitlines() if (m := SUMMARY.match(line.strip()))]
    return lines[-1] if lines else '(no pytest summary: the run stopped before or in set-up)'


def run_clone(branch: str, keep_root: Path) -> tuple[str, int, str, float, Path]:
    """Clone, run `make test`; return (commit, exit code, summary, minutes, folder)."""
    folder = Path(tempfile.mkdtemp(prefix='sbj_clone_', dir=keep_root))
    started = time.monotonic()
    subprocess.run(['git', 'clone', '--quiet', '--branch', branch, str(REPO), str(folder)],
                   check=True)
    commit = subprocess.run(['git', '-C', str(folder), 'rev-parse', '--short', 'HEAD'],
                            capture_output=True, text=True, check=True).stdout.strip()
    log_path = folder / 'make_test.log'
    with log_path.open('w') as log:
        code = subprocess.call(['make', 'test'], cwd=folder, stdout=log,
                               stderr=subprocess.STDOUT)
    minutes = (time.monotonic() - started) / 60.0
    return commit, code, pytest_summary(log_path.read_text(errors='replace')), minutes, folder


def main() -> int:
    """Run the clones and print the tally."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--clones', type=int, default=5)
    parser.add_argument('--branch', default='main')
    args = parser.parse_args()
    # Started in the background by a shell without job control, this process has SIGINT
    # ignored, which `make test` and every process it starts would inherit.
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if args.clones < 1:
        parser.error('--clones must be at least 1')
    root = Path(tempfile.mkdtemp(prefix='sbj_fresh_clones_'))
    passed = 0
    for k in range(1, args.clones + 1):
        commit, code, summary, minutes, folder = run_clone(args.branch, root)
        ok = code == 0
        passed += ok
        print(f'clone {k}/{args.clones} at {commit}: exit {code}, {summary}, {minutes:.1f} min'
              + ('' if ok else f'; log kept in {folder / "make_test.log"}'), flush=True)
        if ok:
            shutil.rmtree(folder, ignore_errors=True)
    print(f'{passed} of {args.clones} fresh clones passed `make test`')
    return 0 if passed == args.clones else 1


if __name__ == '__main__':
    sys.exit(main())
