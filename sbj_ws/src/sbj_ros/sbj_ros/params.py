"""Typed parameter declarations with descriptors and ranges."""

from __future__ import annotations

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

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
    return node.declare_parameter(name, default, descriptor)
