"""ros2 run: start a package's executable with its arguments untouched, return its exit code."""

from __future__ import annotations

import argparse
from pathlib import Path
import shlex
import signal
import subprocess

from . import ament

MSG_PREFIX = '[ros2run]:'
_FORWARDED = {signal.SIGINT, signal.SIGTERM}
_SI_KERNEL = 0x80  # si_code of a signal the terminal sent to its whole foreground group


def add_arguments(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register `ros2 run`."""
    parser = subparsers.add_parser('run', help='Run a package specific executable')
    parser.add_argument(
        '--prefix',
        help='Prefix command, which should go before the executable. Command must be wrapped in '
             "quotes if it contains spaces (e.g. --prefix 'gdb -ex run --args').")
    parser.add_argument('package_name', help='Name of the ROS package')
    parser.add_argument('executable_name', help='Name of the executable')
    parser.add_argument('argv', nargs=argparse.REMAINDER,
                        help='Pass arbitrary arguments to the executable')
    parser.set_defaults(main=main)


def command_line(path: Path, argv: list[str], prefix: str | None) -> list[str]:
    """Build the child's argv: the shlex-split prefix, the executable, the arguments as given."""
    command = [str(path), *argv]
    return [*shlex.split(prefix), *command] if prefix is not None else command


def main(args: argparse.Namespace) -> int | str:
    """Find the executable in the ament index and run it."""
    path = ament.executable(args.package_name, args.executable_name, ament.prefixes())
    if path is None:
        return 'No executable found'
    try:
        returncode = run_forwarding_signals(command_line(path, args.argv, args.prefix))
    except OSError as err:
        return f'Could not start {path}: {err}'
    if returncode < 0 and -returncode in signal.valid_signals():
        print(MSG_PREFIX, signal.strsignal(-returncode))
    elif returncode != 0:
        print(MSG_PREFIX, f'Process exited with failure {returncode}')
    return returncode


def run_forwarding_signals(command: list[str]) -> int:
    """Run the command and pass SIGINT and SIGTERM on to it; return its exit code.

    A SIGINT typed at the terminal already reached the child (same foreground process group), so
    only signals sent to this process alone (kill, a supervisor, a test) are forwarded.
    """
    watched = {*_FORWARDED, signal.SIGCHLD}
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, watched)
    try:
        process = subprocess.Popen(  # preexec_fn: this process has one thread
            command, preexec_fn=lambda: signal.pthread_sigmask(signal.SIG_SETMASK, old_mask))
        while process.poll() is None:
            info = signal.sigtimedwait(watched, 0.5)
            if info is None or info.si_signo not in _FORWARDED or process.poll() is not None:
                continue
            if info.si_signo == signal.SIGINT and info.si_code == _SI_KERNEL:
                continue
            process.send_signal(info.si_signo)
        return process.returncode
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
