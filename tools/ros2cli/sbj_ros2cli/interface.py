"""ros2 interface show|list|package|packages: the .msg/.srv/.action files of the ament index.

The files come from `<prefix>/share/<pkg>/msg|srv|action/` of the package's prefix (ament.py);
the list of a package's interfaces from its `rosidl_interfaces` resource, as rosidl_runtime_py
reads them for stock ros2cli. Lines are parsed one at a time with rosidl_adapter's parser (the
wheels have it: colcon uses it to build sbj_interfaces), as stock's `show` does, to tell
comments from fields and to find the nested types. No rclpy, no graph.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
import io
import os
from pathlib import Path
import sys

from . import ament
from .errors import PackageNotFoundError, Ros2CliError

INTERFACES_RESOURCE = 'share/ament_index/resource_index/rosidl_interfaces'
#: The separator of request and response (.srv), and of goal, result and feedback (.action).
SEPARATOR = '---'
#: `ros2 interface list` sections: title, namespace, file suffixes.
KINDS = (('Messages', 'msg', ('.idl', '.msg')), ('Services', 'srv', ('.idl', '.srv')),
         ('Actions', 'action', ('.idl', '.action')))


class InterfaceLookupError(Ros2CliError):
    """A malformed interface name, an unknown package or a missing interface file."""


# ---- the ament index


def interface_packages(search: Iterable[Path]) -> dict[str, Path]:
    """Return the packages that generate interfaces with the prefix of each (the first wins)."""
    found: dict[str, Path] = {}
    for prefix in search:
        folder = prefix / INTERFACES_RESOURCE
        if not folder.is_dir():
            continue
        for entry in sorted(folder.iterdir()):
            if not entry.name.startswith('.') and entry.is_file():
                found.setdefault(entry.name, prefix)
    return found


def index_entries(packages: Iterable[str] | None, search: list[Path]) -> dict[str, list[str]]:
    """Return each package's `rosidl_interfaces` lines (`msg/String.msg`, ...).

    None: every package that has any. A named package the index does not know raises
    InterfaceLookupError("Unknown package 'x'"), as stock's.
    """
    known = interface_packages(search)
    names = sorted(known) if packages is None else list(packages)
    entries: dict[str, list[str]] = {}
    for package in names:
        try:
            ament.package_prefix(package, search)
        except PackageNotFoundError as err:
            raise InterfaceLookupError(f"Unknown package '{package}'") from err
        if package in known:
            entries[package] = (known[package] / INTERFACES_RESOURCE / package
                                ).read_text().splitlines()
    return entries


def interface_names(entries: Iterable[str], namespace: str | None = None,
                    suffixes: tuple[str, ...] = ()) -> list[str]:
    """Return the public interfaces of index lines, sorted: `msg/String`, `srv/SetBool`, ...

    As rosidl_runtime_py: names with an underscore (generated parts such as
    `srv/SetBool_Request`) are left out; namespace and suffixes choose one kind, None all.
    """
    names = set()
    for entry in entries:
        if '_' in entry:
            continue
        if namespace is not None and not (entry.startswith(f'{namespace}/')
                                          and entry.endswith(suffixes)):
            continue
        names.add(entry.rsplit('.', 1)[0])
    return sorted(names)


def interface_path(identifier: str, search: list[Path]) -> Path:
    """Return the definition file of `pkg/msg/T` (or `pkg/msg/T.msg`), as stock finds it.

    Without a suffix the namespace is tried as one (`.msg`), then `.idl`.
    """
    parts = identifier.split('/')
    if len(parts) < 2:
        raise InterfaceLookupError(
            f"Invalid name '{identifier}'. Expected at least two parts separated by '/'")
    if not all(parts):
        raise InterfaceLookupError(f"Invalid name '{identifier}'. Must not contain empty parts")
    if '..' in parts:
        raise InterfaceLookupError(f"Invalid name '{identifier}'. Must not contain '..'")
    try:
        prefix = ament.package_prefix(parts[0], search)
    except PackageNotFoundError as err:
        raise InterfaceLookupError(f"Unknown package '{parts[0]}'") from err
    path = prefix / 'share' / identifier
    if '.' not in parts[-1]:
        with_namespace = path.with_name(f'{path.name}.{parts[-2]}')
        if with_namespace.exists():
            return with_namespace
        path = path.with_name(f'{path.name}.idl')
    if not path.exists():
        raise InterfaceLookupError(f"Could not find the interface '{path}'")
    return path


# ---- ros2 interface show, pure


@dataclass(frozen=True)
class DefinitionLine:
    """One line of a .msg/.srv/.action file, parsed alone by rosidl_adapter."""

    text: str  # the line without its trailing whitespace
    is_comment: bool  # the whole line is a comment
    trailing_comment: str | None  # the comment after a field or constant
    nested_type: str | None  # `pkg/msg/T` of a field of a message type

    @classmethod
    def parse(cls, package: str, name: str, text: str) -> DefinitionLine:
        """Parse one line of the definition of package/name."""
        from rosidl_adapter.parser import InvalidSpecification, InvalidValue, parse_message_string

        if text == SEPARATOR:
            return cls(text, False, None, None)
        try:
            spec = parse_message_string(pkg_name=package, msg_name=name, message_string=text)
        except (InvalidSpecification, InvalidValue) as err:
            raise Ros2CliError(f'{package}/{name}: cannot parse the line {text!r}: {err}'
                               ) from err
        trailing = None
        nested = None
        if spec.fields:
            field = spec.fields[0]
            trailing = next(iter(field.annotations.get('comment', [])), None)
            type_text = str(field.type)
            if '/' in type_text:  # pkg/T, pkg/T[], pkg/T[<=3]: a message of its own
                nested = type_text.split('[', 1)[0].replace('/', '/msg/')
        elif spec.constants:
            trailing = next(iter(spec.constants[0].annotations.get('comment', [])), None)
        return cls(text, bool(spec.annotations.get('comment')), trailing, nested)

    def shown(self, comments: bool) -> str | None:
        """Return the line as `show` prints it; None when it is left out (no comments)."""
        if comments:
            return self.text
        if not self.text or self.is_comment:
            return None
        if self.trailing_comment is not None:
            return self.text[:self.text.find(self.trailing_comment) - 1].strip()
        return self.text


def show_lines(identifier: str, read: Callable[[str], str], comments: bool = True,
               nested_comments: bool = False, indent: int = 0) -> Iterator[str]:
    """Yield the lines `ros2 interface show` prints, each nested type after its field.

    read(identifier) returns the file's text. Nested definitions are indented one tab per level
    and, as stock, shown without comments and blank lines unless nested_comments
    (--all-comments); comments=False (--no-comments) drops them at the top too.
    """
    parts = identifier.split('/')
    if len(parts) != 3:
        raise InterfaceLookupError(
            f"Invalid name '{identifier}'. Expected three parts separated by '/'")
    package, _, name = parts
    name = name.split('.', 1)[0]  # `String.msg` names the file; the parser wants `String`
    for raw in io.StringIO(read(identifier)):
        line = DefinitionLine.parse(package, name, raw.rstrip())
        text = line.shown(comments)
        if text is not None:
            yield '\t' * indent + text if text else ''
        if line.nested_type:
            yield from show_lines(line.nested_type, read, nested_comments, nested_comments,
                                  indent + 1)


def list_lines(entries: dict[str, list[str]], kinds: Iterable[str]) -> list[str]:
    """Return `ros2 interface list`: per kind its title and `    pkg/msg/T` lines, sorted."""
    lines: list[str] = []
    for title, namespace, suffixes in KINDS:
        if namespace not in kinds:
            continue
        lines.append(f'{title}:')
        for package in sorted(entries):
            lines += [f'    {package}/{n}'
                      for n in interface_names(entries[package], namespace, suffixes)]
    return lines


# ---- the verbs


class _ReadStdinPipe(argparse.Action):
    """Take the type from stdin when it is '-' (`ros2 topic type /t | ros2 interface show -`)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        value = str(values)
        if value == '-':
            if sys.stdin.isatty():
                parser.error('expected stdin pipe')
            value = sys.stdin.readline().strip()
        if not value:
            parser.error('the passed value is empty')
        setattr(namespace, self.dest, value)


def _add_kind_arguments(parser: argparse.ArgumentParser, what: str,
                        action: str = 'store_true') -> None:
    parser.add_argument('-m', '--only-msgs', action=action,
                        help=f'{what} the message types')
    parser.add_argument('-s', '--only-srvs', action=action,
                        help=f'{what} the service types')
    parser.add_argument('-a', '--only-actions', action=action,
                        help=f'{what} the action types')


def add_arguments(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register `ros2 interface`."""
    parser = subparsers.add_parser('interface', help='Show information about ROS interfaces')
    parser.set_defaults(parser=parser)
    verbs = parser.add_subparsers(title='Commands', metavar='')
    sub = verbs.add_parser('show', help='Output the interface definition')
    comments = sub.add_mutually_exclusive_group()
    comments.add_argument('--all-comments', action='store_true',
                          help='Show all comments, including for nested interface definitions')
    comments.add_argument('--no-comments', action='store_true',
                          help='Show no comments or whitespace')
    sub.add_argument('type', action=_ReadStdinPipe,
                     help="Show an interface definition (e.g. 'example_interfaces/msg/String'). "
                          "Passing '-' reads the argument from stdin (e.g. "
                          "'ros2 topic type /chatter | ros2 interface show -').")
    sub.set_defaults(main=show_main)
    sub = verbs.add_parser('list', help='List all interface types available')
    _add_kind_arguments(sub, 'Print out only')
    sub.set_defaults(main=list_main)
    sub = verbs.add_parser('package',
                           help='Output a list of available interface types within one package')
    _add_kind_arguments(sub, 'Print out only')
    sub.add_argument('package_name', help="Name of the ROS package (e.g. 'example_interfaces')")
    sub.set_defaults(main=package_main)
    sub = verbs.add_parser('packages', help='Output a list of packages that provide interfaces')
    _add_kind_arguments(sub, 'Only list packages that generate', action='count')
    sub.set_defaults(main=packages_main)


def _chosen_kinds(args: argparse.Namespace) -> list[str]:
    """Return the namespaces -m/-s/-a chose, all three when none was given."""
    chosen = [namespace for flag, namespace in (('only_msgs', 'msg'), ('only_srvs', 'srv'),
                                                ('only_actions', 'action'))
              if getattr(args, flag)]
    return chosen or ['msg', 'srv', 'action']


def _print_lines(lines: Iterable[str]) -> int:
    """Print lines as they come; a reader that went away (`| head`) ends the output quietly."""
    try:
        for line in lines:
            print(line)
        sys.stdout.flush()
    except BrokenPipeError:
        # Python's advice: point stdout at devnull so that the flush at exit cannot fail again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1
    return 0


def show_main(args: argparse.Namespace) -> int | str:
    """Print an interface definition with its nested types expanded."""
    search = ament.prefixes()

    def read(identifier: str) -> str:
        path = interface_path(identifier, search)
        try:
            return path.read_text()
        except (OSError, UnicodeDecodeError) as err:
            raise InterfaceLookupError(f"Could not read the interface '{path}': {err}") from err

    # Printed as they come, as stock: a nested type that is missing ends the output there.
    return _print_lines(show_lines(args.type, read, comments=not args.no_comments,
                                   nested_comments=args.all_comments))


def list_main(args: argparse.Namespace) -> int | str:
    """Print every message, service and action type of the ament index."""
    return _print_lines(list_lines(index_entries(None, ament.prefixes()), _chosen_kinds(args)))


def package_main(args: argparse.Namespace) -> int | str:
    """Print the interface types of one package, sorted."""
    entries = index_entries([args.package_name], ament.prefixes()).get(args.package_name, [])
    if args.only_msgs or args.only_srvs or args.only_actions:
        names = [name for _title, namespace, suffixes in KINDS
                 if namespace in _chosen_kinds(args)
                 for name in interface_names(entries, namespace, suffixes)]
    else:
        names = interface_names(entries)
    return _print_lines(f'{args.package_name}/{name}' for name in names)


def packages_main(args: argparse.Namespace) -> int | str:
    """Print the packages that provide interfaces (of one kind with -m, -s or -a), sorted."""
    entries = index_entries(None, ament.prefixes())
    for flag, namespace, suffixes in (('only_msgs', 'msg', KINDS[0][2]),
                                      ('only_srvs', 'srv', KINDS[1][2]),
                                      ('only_actions', 'action', KINDS[2][2])):
        if getattr(args, flag):  # the first flag given decides, as stock's elif chain
            entries = {p: e for p, e in entries.items()
                       if interface_names(e, namespace, suffixes)}
            break
    return _print_lines(sorted(entries))
