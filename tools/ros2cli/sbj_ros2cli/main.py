"""The `ros2` entry point: one verb a module, argparse only, no plugin machinery."""

from __future__ import annotations

import argparse
from collections.abc import Callable
import importlib
import signal
import sys

from .errors import Ros2CliError

#: The commands, one module each, imported only when used: `ros2 node list` through the
#: daemon then loads no rclpy, rosbags or numpy (0.58 s of imports for all of them).
COMMANDS = ('bag', 'daemon', 'interface', 'node', 'param', 'run', 'service', 'topic')


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """Return the parser of `ros2` with all its commands, or with `only` that one."""
    parser = argparse.ArgumentParser(
        prog='ros2',
        description='ros2 is an extensible command-line tool for ROS 2. (This is the small '
                    'sbj_ros2cli subset for installs without ros2cli.)')
    subparsers = parser.add_subparsers(title='Commands', metavar='Call `ros2 <command> -h` '
                                       'for more detailed usage.')
    for command in COMMANDS if only is None else (only,):
        importlib.import_module(f'{__package__}.{command}').add_arguments(subparsers)
    return parser


def run_command(argv: list[str] | None = None) -> int | str:
    """Parse argv and run the command; return the exit code or the error message."""
    words = sys.argv[1:] if argv is None else argv
    parser = build_parser(words[0] if words and words[0] in COMMANDS else None)
    args = parser.parse_args(argv)
    # Each verb's parser sets `main` (set_defaults): argparse types it as Any.
    command: Callable[[argparse.Namespace], int | str] | None = getattr(args, 'main', None)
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
