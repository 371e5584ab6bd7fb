"""ros2 node list|info."""

from __future__ import annotations

import argparse
import sys

from .graph import (
    NODE_INFO_SECTIONS,
    SPIN_TIME_HELP,
    NodeInfo,
    graph_view,
    is_hidden,
    is_hidden_node,
)

#: Stock's warning when several nodes share the name asked about (stderr).
NONUNIQUE_WARNING = ('There are {count} nodes in the graph with the exact name "{name}". '
                     'You are seeing information about only one of them.')
_SECTION_TITLES = {'subscribers': 'Subscribers', 'publishers': 'Publishers',
                   'service_servers': 'Service Servers', 'service_clients': 'Service Clients',
                   'action_servers': 'Action Servers', 'action_clients': 'Action Clients'}


def add_arguments(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register `ros2 node`."""
    parser = subparsers.add_parser('node', help='Various node related sub-commands')
    parser.set_defaults(parser=parser)
    verbs = parser.add_subparsers(title='Commands', metavar='')
    sub = verbs.add_parser('list', help='Output a list of available nodes')
    sub.add_argument('-a', '--all', action='store_true', help='Display all nodes even hidden ones')
    sub.add_argument('-c', '--count-nodes', action='store_true',
                     help='Only display the number of nodes discovered')
    sub.add_argument('--spin-time', type=float, default=None,
                     help=SPIN_TIME_HELP)
    sub.add_argument('--no-daemon', action='store_true',
                     help='Do not spawn nor use an already running daemon')
    sub.set_defaults(main=list_main)
    sub = verbs.add_parser('info', help='Output information about a node')
    sub.add_argument('node_name', help='Node name to request information')
    sub.add_argument('--include-hidden', action='store_true',
                     help='Display hidden topics, services, and actions as well')
    sub.add_argument('--spin-time', type=float, default=None, help=SPIN_TIME_HELP)
    sub.add_argument('--no-daemon', action='store_true',
                     help='Do not spawn nor use an already running daemon')
    sub.set_defaults(main=info_main)


def list_main(args: argparse.Namespace) -> int | str:
    """Print the full names of the nodes, sorted."""
    with graph_view(args.no_daemon) as graph:
        graph.settle_graph(args.spin_time)
        own = graph.own_name
        names = [n for n in graph.node_names(include_hidden=args.all) if n != own]
    if args.count_nodes:
        print(len(names))
    else:
        for name in names:
            print(name)
    return 0


def info_lines(name: str, info: NodeInfo, include_hidden: bool) -> list[str]:
    """Format `ros2 node info` as stock does.

    An empty section prints one empty line, as stock's print of an empty list does; hidden
    names (a token starting with '_') only with include_hidden.
    """
    lines = [name]
    for section in NODE_INFO_SECTIONS:
        lines.append(f'  {_SECTION_TITLES[section]}:')
        entries = [f'    {entry}: {", ".join(types)}' for entry, types in getattr(info, section)
                   if include_hidden or not is_hidden(entry)]
        lines += entries or ['']
    return lines


def info_main(args: argparse.Namespace) -> int | str:
    """Print what a node publishes, subscribes, serves and calls."""
    # The name as given, as stock: `ros2 node info talker` finds no node.
    name = args.node_name
    with graph_view(args.no_daemon) as graph:
        graph.settle_graph(args.spin_time)
        hidden_away = is_hidden_node(name) and not args.include_hidden
        info = None if hidden_away else graph.node_info(name)
    if info is None:
        return f"Unable to find node '{name}'"
    if info.count > 1:
        print(NONUNIQUE_WARNING.format(count=info.count, name=name), file=sys.stderr)
    for line in info_lines(name, info, args.include_hidden):
        print(line)
    return 0
