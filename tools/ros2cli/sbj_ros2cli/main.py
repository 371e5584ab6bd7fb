"""The `ros2` entry point: one verb a module, argparse only, no plugin machinery."""

from __future__ import annotations

import argparse
import signal
import sys

from . import bag, node, param, run, service, topic
from .errors import Ros2CliError

COMMANDS = (bag, node, param, run, service, topic)


def build_parser() -> argparse.ArgumentParser:
    """Return the parser of `ros2` with all its commands."""
    parser = argparse.ArgumentParser(
        prog='ros2',
        description='ros2 is an extensible command-line tool for ROS 2. (This is the small '
                    'sbj_ros2cli subset for installs without ros2cli.)')
    subparsers = parser.add_subparsers(title='Commands', metavar='Call `ros2 <command> -h` '
                                       'for more detailed usage.')
    for command in COMMANDS:
        command.add_arguments(subparsers)
    return parser


def run_command(argv: list[str] | None = None) -> int | str:
    """Parse argv and run the command; return the exit code or the error message."""
    parser = build_parser()
    args = parser.parse_args(argv)
    command = getattr(args, 'main', None)
    if command is None:
        (args.parser if hasattr(args, 'parser') else parser).print_help()
        return 0
    try:
        return command(args)
    except KeyboardInterrupt:
        return signal.SIGINT
    except (Ros2CliError, RuntimeError) as err:
        return str(err)


def main(argv: list[str] | None = None) -> None:
    """Run `ros2` and exit as ros2cli does: an int is the exit code, a message means exit 1."""
    sys.exit(run_command(argv))
