"""ros2 node list."""

from __future__ import annotations

import argparse

from .graph import SPIN_TIME_HELP, graph_view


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
