"""`python -m sbj_analysis analyze|identify ...`: the two commands without ros2 run."""

from __future__ import annotations

from collections.abc import Sequence
import sys

USAGE = ('usage: python -m sbj_analysis {analyze,identify} ...\n'
         '  analyze BAG [--out DIR] [--animate]      report and plots of a juggling run\n'
         '  identify BAG... [-o params.yaml]          model parameters from held-paddle swings\n')


def main(argv: Sequence[str] | None = None) -> int:
    """Dispatch to analyze or identify; return their exit code (2 on a bad command)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ('-h', '--help'):
        sys.stdout.write(USAGE)
        return 0 if args else 2
    command, rest = args[0], args[1:]
    if command == 'analyze':
        from sbj_analysis.analyze import main as run
    elif command == 'identify':
        from sbj_analysis.identify import main as run
    else:
        sys.stderr.write(f"sbj_analysis: unknown command '{command}'\n{USAGE}")
        return 2
    return run(rest)


if __name__ == '__main__':
    sys.exit(main())
