"""Typed parameter declarations with descriptors and ranges."""

from __future__ import annotations

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from sbj_ros.node_main import StartupError

_TYPES = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
}

Value = bool | int | float | str | list[float] | list[str]


def _parameter_type(default: Value) -> int:
    if isinstance(default, list):
        if default and all(isinstance(v, str) for v in default):
            return ParameterType.PARAMETER_STRING_ARRAY
        return ParameterType.PARAMETER_DOUBLE_ARRAY
    return _TYPES[type(default)]


def declare(
    node: Node,
    name: str,
    default: Value,
    description: str,
    *,
    low: float | None = None,
    high: float | None = None,
    step: float = 0.0,
    read_only: bool = False,
    additional_constraints: str = '',
) -> Parameter:
    """Declare one typed parameter; a range is given by both low and high."""
    descriptor = ParameterDescriptor(
        description=description,
        type=_parameter_type(default),
        read_only=read_only,
        additional_constraints=additional_constraints,
    )
    if (low is None) != (high is None):
        raise ValueError(f'parameter {name}: give both low and high, or neither')
    if low is not None and high is not None:
        if isinstance(default, bool) or not isinstance(default, (int, float)):
            raise ValueError(f'parameter {name}: a range needs a numeric default')
        if isinstance(default, int):
            descriptor.integer_range = [
                IntegerRange(from_value=int(low), to_value=int(high), step=int(step))
            ]
        else:
            descriptor.floating_point_range = [
                FloatingPointRange(from_value=float(low), to_value=float(high), step=float(step))
            ]
    try:
        parameter = node.declare_parameter(name, default, descriptor)
    except InvalidParameterValueException:
        where = '' if low is None else f' [{low:g}, {high:g}]'
        raise StartupError(f'parameter {name}: the value given is outside its range{where} '
                           f'({description}); give one inside it') from None
    except InvalidParameterTypeException:
        raise StartupError(f'parameter {name}: the value given is not {_type_name(default)} '
                           f'({description}); for example -p '
                           f'{name}:={_example(default)}') from None
    if parameter.value is None:
        raise StartupError(f'parameter {name} was given no value (an empty list?): '
                           f'{description}; for example -p "{name}:={_example(default)}"')
    return parameter


def _type_name(default: Value) -> str:
    if isinstance(default, list):
        return 'a list of strings' if default and isinstance(default[0], str) \
            else 'a list of floats (write 20.0, not 20)'
    return {bool: 'true or false', int: 'an integer', float: 'a float (write 20.0, not 20)',
            str: 'a string'}[type(default)]


def _example(default: Value) -> str:
    if isinstance(default, list):
        return '[' + ', '.join(repr(v) if isinstance(v, str) else f'{float(v)!r}'
                               for v in default[:2]) + ']'
    if isinstance(default, bool):
        return 'true' if default else 'false'
    if isinstance(default, float):
        return repr(float(default))
    return str(default)


#: Priority is applied again this long after start [s], for the middleware's later threads.
PRIORITY_REAPPLY_S = 3.0


def declare_priority(node: Node) -> int:
    """Declare `priority` and give the node's threads SCHED_FIFO at it (sbj_ros.realtime).

    Call it last in the constructor (the middleware's threads exist then); it is applied
    once more a few seconds later, for threads the middleware starts on discovery.
    """
    from sbj_ros.realtime import MAX_PRIORITY, set_process_priority

    priority = int(declare(
        node, 'priority', 0, 'SCHED_FIFO priority of this node\'s threads (1-90), so that a '
        'loaded machine does not delay the critical path; 0: the normal scheduler. Refused '
        'without CAP_SYS_NICE or an rtprio limit: the node then warns and runs normally.',
        low=0, high=MAX_PRIORITY, read_only=True).value)
    if priority <= 0:
        return priority
    outcome = set_process_priority(priority)
    if outcome.startswith('SCHED_FIFO'):
        node.get_logger().info(outcome)
    else:
        node.get_logger().warning(outcome)

    def reapply() -> None:
        timer.cancel()
        set_process_priority(priority)

    timer = node.create_timer(PRIORITY_REAPPLY_S, reapply)
    return priority
