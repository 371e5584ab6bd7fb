"""ros2 service list|call."""

from __future__ import annotations

import argparse
import time

import yaml

from . import msgyaml
from .graph import SPIN_TIME_HELP, absolute_name, direct_node, graph_view, is_hidden


def add_arguments(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register `ros2 service`."""
    parser = subparsers.add_parser('service', help='Various service related sub-commands')
    parser.set_defaults(parser=parser)
    verbs = parser.add_subparsers(title='Commands', metavar='')
    sub = verbs.add_parser('list', help='Output a list of available services')
    sub.add_argument('-t', '--show-types', action='store_true',
                     help='Additionally show the service type')
    sub.add_argument('-c', '--count-services', action='store_true',
                     help='Only display the number of services discovered')
    sub.add_argument('--include-hidden-services', action='store_true',
                     help='Consider hidden services as well')
    sub.add_argument('--spin-time', type=float, default=None,
                     help=SPIN_TIME_HELP)
    sub.add_argument('--no-daemon', action='store_true',
                     help='Do not spawn nor use an already running daemon')
    sub.set_defaults(main=list_main)
    sub = verbs.add_parser('call', help='Call a service')
    sub.add_argument('service_name',
                     help="Name of the ROS service to call to (e.g. '/add_two_ints')")
    sub.add_argument('service_type', help="Type of the ROS service (e.g. 'std_srvs/srv/Empty')")
    sub.add_argument('values', nargs='?', default='{}',
                     help='Values to fill the service request with in YAML format')
    sub.add_argument('-r', '--rate', metavar='N', type=float,
                     help='Repeat the call at a specific rate in Hz')
    sub.set_defaults(main=call_main)


def list_main(args: argparse.Namespace) -> int | str:
    """Print the services of the graph, sorted."""
    with graph_view(args.no_daemon) as graph:
        graph.settle_graph(args.spin_time)
        own = graph.own_name
        lines = [f'{name} [{", ".join(types)}]' if args.show_types else name
                 for name, types in sorted(graph.service_names_and_types())
                 if (args.include_hidden_services or not is_hidden(name))
                 and not (own and name.startswith(f'{own}/'))]
    if args.count_services:
        print(len(lines))
    else:
        for line in lines:
            print(line)
    return 0


def call_main(args: argparse.Namespace) -> int | str:
    """Call a service with a request built from YAML, print request and response."""
    srv_type = msgyaml.import_type(args.service_type, kind='srv')
    if not hasattr(srv_type, 'Request') or not hasattr(srv_type, 'Response'):
        return 'The passed type is not a service'
    values = yaml.safe_load(args.values)
    request = srv_type.Request()
    try:
        msgyaml.set_message_fields(request, values or {})
    except Exception as err:  # any bad field or value is reported, as stock does
        return f'Failed to populate field: {err}'
    period = None if args.rate is None else 1.0 / args.rate
    name = absolute_name(args.service_name)
    with direct_node() as dn:
        client = dn.node.create_client(srv_type, name)
        if not client.service_is_ready() and not dn.spin_until(client.service_is_ready, 1.0):
            print('waiting for service to become available...')
            dn.spin_until(client.service_is_ready, None)
        while True:
            print(f'requester: making request: {request!r}\n')
            last_call = time.monotonic()
            future = client.call_async(request)
            dn.spin_until(future.done, None)
            if future.exception() is not None:
                raise RuntimeError(f'Exception while calling service: {future.exception()!r}')
            print(f'response:\n{future.result()!r}\n')
            if period is None:
                return 0
            time.sleep(max(0.0, period - (time.monotonic() - last_call)))
