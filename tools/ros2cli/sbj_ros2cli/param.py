"""ros2 param list|get|set|dump|load|describe through a node's parameter services."""

from __future__ import annotations

import argparse
import re
import sys
from typing import Any

from rcl_interfaces.msg import Parameter, ParameterDescriptor, ParameterType, ParameterValue
from rcl_interfaces.srv import (
    DescribeParameters,
    GetParameters,
    GetParameterTypes,
    ListParameters,
    SetParameters,
)
import yaml

from .graph import GraphView, absolute_name, graph_view

#: rclpy's PARAMETER_SEPARATOR_STRING (not imported: rclpy.parameter loads all of rclpy).
PARAMETER_SEPARATOR = '.'

TYPE_NAMES = {
    ParameterType.PARAMETER_BOOL: 'boolean',
    ParameterType.PARAMETER_INTEGER: 'integer',
    ParameterType.PARAMETER_DOUBLE: 'double',
    ParameterType.PARAMETER_STRING: 'string',
    ParameterType.PARAMETER_BYTE_ARRAY: 'byte array',
    ParameterType.PARAMETER_BOOL_ARRAY: 'boolean array',
    ParameterType.PARAMETER_INTEGER_ARRAY: 'integer array',
    ParameterType.PARAMETER_DOUBLE_ARRAY: 'double array',
    ParameterType.PARAMETER_STRING_ARRAY: 'string array',
    ParameterType.PARAMETER_NOT_SET: 'not set',
}

# `ros2 param get` label and ParameterValue field of each type.
GET_LABELS = {
    ParameterType.PARAMETER_BOOL: ('Boolean value is:', 'bool_value'),
    ParameterType.PARAMETER_INTEGER: ('Integer value is:', 'integer_value'),
    ParameterType.PARAMETER_DOUBLE: ('Double value is:', 'double_value'),
    ParameterType.PARAMETER_STRING: ('String value is:', 'string_value'),
    ParameterType.PARAMETER_BYTE_ARRAY: ('Byte values are:', 'byte_array_value'),
    ParameterType.PARAMETER_BOOL_ARRAY: ('Boolean values are:', 'bool_array_value'),
    ParameterType.PARAMETER_INTEGER_ARRAY: ('Integer values are:', 'integer_array_value'),
    ParameterType.PARAMETER_DOUBLE_ARRAY: ('Double values are:', 'double_array_value'),
    ParameterType.PARAMETER_STRING_ARRAY: ('String values are:', 'string_array_value'),
}


def typed_value(text: str) -> ParameterValue:
    """Type a command-line VALUE exactly as `ros2 param set` does (YAML 1.1 via rclpy)."""
    from rclpy.parameter import get_parameter_value  # rclpy's own typing of a value

    return get_parameter_value(string_value=text)


def python_value(value: ParameterValue) -> Any:
    """Return the Python value of a ParameterValue (lists for arrays, None when not set)."""
    entry = GET_LABELS.get(value.type)
    if entry is None:
        return None
    raw = getattr(value, entry[1])
    return raw if value.type <= ParameterType.PARAMETER_STRING else list(raw)


def get_line(value: ParameterValue, hide_type: bool) -> str:
    """Format the answer of `ros2 param get`."""
    if value.type == ParameterType.PARAMETER_NOT_SET:
        return 'None' if hide_type else 'Parameter not set.'
    if value.type not in GET_LABELS:
        raise RuntimeError(f"Unknown parameter type '{value.type}'")
    shown = python_value(value)
    return str(shown) if hide_type else f'{GET_LABELS[value.type][0]} {shown}'


def nest_dotted(flat: dict[str, Any]) -> dict[str, Any]:
    """Nest 'a.b.c: v' into {'a': {'b': {'c': v}}} as `ros2 param dump` does."""
    nested: dict[str, Any] = {}
    for name, value in flat.items():
        *parents, leaf = name.split(PARAMETER_SEPARATOR)
        level = nested
        for parent in parents:
            level = level.setdefault(parent, {})
        level[leaf] = value
    return nested


def dump_text(node_name: str, flat: dict[str, Any]) -> str:
    """Render {node: {ros__parameters: ...}} YAML, the layout of `ros2 param dump`."""
    return yaml.dump({node_name: {'ros__parameters': nest_dotted(flat)}},
                     default_flow_style=False)


def describe_lines(descriptor: ParameterDescriptor) -> list[str]:
    """Format one descriptor as `ros2 param describe` prints it."""
    lines = [f'Parameter name: {descriptor.name}',
             f'  Type: {TYPE_NAMES.get(descriptor.type, "not set")}']
    if descriptor.description:
        lines.append(f'  Description: {descriptor.description}')
    lines.append('  Constraints:')
    if descriptor.read_only:
        lines.append('    Read only: true')
    ranges = list(descriptor.floating_point_range) + list(descriptor.integer_range)
    if ranges:
        lines.append(f'    Min value: {ranges[0].from_value}')
        lines.append(f'    Max value: {ranges[0].to_value}')
        if ranges[0].step:
            lines.append(f'    Step: {ranges[0].step}')
    if descriptor.additional_constraints:
        lines.append(f'    Additional constraints: {descriptor.additional_constraints}')
    return lines


def set_result_line(result: Any, name: str | None = None) -> tuple[str, bool]:
    """Format a SetParametersResult as set (name None) or load print it; say if it succeeded."""
    if name is None:
        text = 'Set parameter successful' if result.successful else 'Setting parameter failed'
    else:
        text = f'Set parameter {name} {"successful" if result.successful else "failed"}'
    if result.reason:
        text += f': {result.reason}'
    return text, bool(result.successful)


def add_arguments(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register `ros2 param` and its verbs."""
    parser = subparsers.add_parser('param', help='Various param related sub-commands')
    parser.set_defaults(parser=parser)
    verbs = parser.add_subparsers(title='Commands', metavar='')

    def verb(name: str, help_text: str, func: Any, node_optional: bool = False
             ) -> argparse.ArgumentParser:
        sub = verbs.add_parser(name, help=help_text)
        sub.add_argument('node_name', nargs='?' if node_optional else None,
                         help='Name of the ROS node')
        sub.add_argument('--include-hidden-nodes', action='store_true',
                         help='Consider hidden nodes as well')
        sub.add_argument('--timeout', metavar='N', type=int, default=1,
                         help='Wait for N seconds until node becomes available '
                              '(default %(default)s sec)')
        sub.add_argument('--no-daemon', action='store_true',
                         help='Do not spawn nor use an already running daemon')
        sub.set_defaults(main=func)
        return sub

    sub = verb('list', 'Output a list of available parameters', list_main, node_optional=True)
    sub.add_argument('--param-prefixes', nargs='+', default=[],
                     help='Only list parameters with the provided prefixes')
    sub.add_argument('--param-type', action='store_true',
                     help='Print parameter types with parameter names')
    sub.add_argument('--filter', dest='filter_regex',
                     help='Only list parameters matching this regular expression')
    sub = verb('get', 'Get parameter', get_main)
    sub.add_argument('parameter_name', help='Name of the parameter')
    sub.add_argument('--hide-type', action='store_true', help='Hide the type information')
    sub = verb('set', 'Set parameter', set_main)
    sub.add_argument('parameter_name', help='Name of the parameter')
    sub.add_argument('value', help='Value of the parameter')
    verb('dump', 'Show all of the parameters of a node in a YAML file format', dump_main)
    sub = verb('load', 'Load parameter file for a node', load_main)
    sub.add_argument('parameter_file', help='Parameter file')
    sub.add_argument('--no-use-wildcard', action='store_true',
                     help="Do not load parameters in the '/**' namespace into the node")
    sub = verb('describe', 'Show descriptive information about declared parameters',
               describe_main)
    sub.add_argument('parameter_names', nargs='+', help='Names of the parameters')


#: The parameter services are idempotent: a request unanswered this long is sent again.
RESEND_AFTER_S = 2.0


def _call(dn: GraphView, srv_type: Any, name: str, request: Any) -> Any:
    return dn.call(srv_type, name, request, resend_after_s=RESEND_AFTER_S)


def _node_or_error(dn: GraphView, args: argparse.Namespace) -> str | None:
    name = absolute_name(args.node_name)
    return name if dn.wait_for_node(name, args.timeout, args.include_hidden_nodes) else None


def list_main(args: argparse.Namespace) -> int | str:
    """List parameter names, sorted, two spaces in; with a header line per node for all nodes."""
    with graph_view(args.no_daemon) as dn:
        if args.node_name:
            name = _node_or_error(dn, args)
            if name is None:
                return 'Node not found'
            nodes = [name]
        else:
            dn.settle_graph(None)
            services = {n for n, _ in dn.service_names_and_types()}
            nodes = [n for n in dn.node_names(args.include_hidden_nodes)
                     if f'{n.rstrip("/")}/list_parameters' in services]
        pattern = re.compile(args.filter_regex) if args.filter_regex else None
        for node_name in nodes:
            request = ListParameters.Request(prefixes=args.param_prefixes)
            names = sorted(_call(dn, ListParameters, f'{node_name}/list_parameters',
                                   request).result.names)
            names = [n for n in names if pattern is None or pattern.match(n)]
            types: dict[str, str] = {}
            if args.param_type:
                response = _call(dn, GetParameterTypes, f'{node_name}/get_parameter_types',
                                   GetParameterTypes.Request(names=names))
                types = {n: TYPE_NAMES.get(t, 'not set')
                         for n, t in zip(names, response.types, strict=True)}
            if not args.node_name:
                print(f'{node_name}:')
            for name in names:
                print(f'  {name} (type: {types[name]})' if args.param_type else f'  {name}')
    return 0


def get_main(args: argparse.Namespace) -> int | str:
    """Print one parameter value with its type label."""
    with graph_view(args.no_daemon) as dn:
        node_name = _node_or_error(dn, args)
        if node_name is None:
            return 'Node not found'
        response = _call(dn, GetParameters, f'{node_name}/get_parameters',
                           GetParameters.Request(names=[args.parameter_name]))
    if not response.values:
        return 'Parameter not set'
    print(get_line(response.values[0], args.hide_type))
    return 0


def set_main(args: argparse.Namespace) -> int | str:
    """Set one parameter; report the node's verdict (exit 0 either way, as stock)."""
    parameter = Parameter(name=args.parameter_name, value=typed_value(args.value))
    with graph_view(args.no_daemon) as dn:
        node_name = _node_or_error(dn, args)
        if node_name is None:
            return 'Node not found'
        response = _call(dn, SetParameters, f'{node_name}/set_parameters',
                           SetParameters.Request(parameters=[parameter]))
    text, ok = set_result_line(response.results[0])
    print(text, file=sys.stdout if ok else sys.stderr)
    return 0


def dump_main(args: argparse.Namespace) -> int | str:
    """Print all parameters of the node as a parameter file."""
    with graph_view(args.no_daemon) as dn:
        node_name = _node_or_error(dn, args)
        if node_name is None:
            return 'Node not found'
        names = sorted(_call(dn, ListParameters, f'{node_name}/list_parameters',
                               ListParameters.Request()).result.names)
        values = _call(dn, GetParameters, f'{node_name}/get_parameters',
                         GetParameters.Request(names=names)).values
    print(dump_text(node_name, {n: python_value(v) for n, v in zip(names, values, strict=True)}))
    return 0


def load_main(args: argparse.Namespace) -> int | str:
    """Set the parameters of a parameter file on the node, one line per parameter."""
    with graph_view(args.no_daemon) as dn:
        node_name = _node_or_error(dn, args)
        if node_name is None:
            return 'Node not found'
        from rclpy.parameter import parameter_dict_from_yaml_file

        parameters = list(parameter_dict_from_yaml_file(
            args.parameter_file, use_wildcard=not args.no_use_wildcard).values())
        response = _call(dn, SetParameters, f'{node_name}/set_parameters',
                           SetParameters.Request(parameters=parameters))
    for parameter, result in zip(parameters, response.results, strict=True):
        text, ok = set_result_line(result, parameter.name)
        print(text, file=sys.stdout if ok else sys.stderr)
    return 0


def describe_main(args: argparse.Namespace) -> int | str:
    """Print the descriptors of the named parameters."""
    with graph_view(args.no_daemon) as dn:
        node_name = _node_or_error(dn, args)
        if node_name is None:
            return 'Node not found'
        response = _call(dn, DescribeParameters, f'{node_name}/describe_parameters',
                           DescribeParameters.Request(names=args.parameter_names))
    for descriptor in response.descriptors:
        print('\n'.join(describe_lines(descriptor)))
    return 0
