"""ROS parameters as the Foxglove app sees them, and the app's values back as ROS values.

The app names a parameter `<node>.<parameter>` (`/sbj/commander.amplitude_deg`), as the stock
foxglove_bridge does; node names hold no '.', so the first '.' separates the two. A value
the app sends is converted to the type the parameter already has (the app sends 25 for 25.0),
and refused with a sentence when it cannot be: the node is never asked to change a type.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import math

from foxglove import AnyNativeParameterValue, Parameter, ParameterType
from rcl_interfaces.msg import ParameterType as RosType
from rcl_interfaces.msg import ParameterValue


class ParameterConversionError(ValueError):
    """A value from the app does not fit the parameter's type; the message says what would."""


_TYPE_NAMES = {
    RosType.PARAMETER_BOOL: 'a bool',
    RosType.PARAMETER_INTEGER: 'an integer',
    RosType.PARAMETER_DOUBLE: 'a double',
    RosType.PARAMETER_STRING: 'a string',
    RosType.PARAMETER_BYTE_ARRAY: 'a byte array',
    RosType.PARAMETER_BOOL_ARRAY: 'a bool array',
    RosType.PARAMETER_INTEGER_ARRAY: 'an integer array',
    RosType.PARAMETER_DOUBLE_ARRAY: 'a double array',
    RosType.PARAMETER_STRING_ARRAY: 'a string array',
}


def qualified_name(node: str, parameter: str) -> str:
    """Return the app's name of a node's parameter."""
    return f'{node}.{parameter}'


def split_qualified_name(name: str) -> tuple[str, str]:
    """Return (node, parameter) of an app name; ValueError if it names no node's parameter."""
    node, dot, parameter = name.partition('.')
    if not dot or not node.startswith('/') or not parameter:
        raise ValueError(f'{name!r} is not a parameter name of the form /node.parameter '
                         '(for example /sbj/commander.amplitude_deg)')
    return node, parameter


def to_app(name: str, value: ParameterValue) -> Parameter:
    """Return a ROS parameter value as the app's Parameter (floats marked as floats)."""
    kind = value.type
    if kind == RosType.PARAMETER_BOOL:
        return Parameter(name, value=bool(value.bool_value))
    if kind == RosType.PARAMETER_INTEGER:
        return Parameter(name, value=int(value.integer_value))
    if kind == RosType.PARAMETER_DOUBLE:
        return Parameter(name, value=float(value.double_value), type=ParameterType.Float64)
    if kind == RosType.PARAMETER_STRING:
        return Parameter(name, value=str(value.string_value))
    if kind == RosType.PARAMETER_BYTE_ARRAY:
        return Parameter(name, value=b''.join(bytes(b) for b in value.byte_array_value))
    if kind == RosType.PARAMETER_BOOL_ARRAY:
        return Parameter(name, value=[bool(v) for v in value.bool_array_value])
    if kind == RosType.PARAMETER_INTEGER_ARRAY:
        return Parameter(name, value=[int(v) for v in value.integer_array_value])
    if kind == RosType.PARAMETER_DOUBLE_ARRAY:
        return Parameter(name, value=[float(v) for v in value.double_array_value],
                         type=ParameterType.Float64Array)
    if kind == RosType.PARAMETER_STRING_ARRAY:
        return Parameter(name, value=[str(v) for v in value.string_array_value])
    return Parameter(name)


def _describe(value: object) -> str:
    return f'{value!r} (a {type(value).__name__})'


def _as_bool(value: object) -> bool | None:
    return value if isinstance(value, bool) else None


def _as_int(value: object) -> int | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return value
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        return int(value)
    return None


def _as_float(value: object) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value)


def _as_str(value: object) -> str | None:
    return value if isinstance(value, str) else None


def _as_bytes(value: object) -> list[bytes] | None:
    return [bytes([b]) for b in value] if isinstance(value, bytes) else None


Parse = Callable[[object], object]

#: ROS type -> (the ParameterValue field, the conversion of one value or None).
_SCALARS: dict[int, tuple[str, Parse]] = {
    RosType.PARAMETER_BOOL: ('bool_value', _as_bool),
    RosType.PARAMETER_INTEGER: ('integer_value', _as_int),
    RosType.PARAMETER_DOUBLE: ('double_value', _as_float),
    RosType.PARAMETER_STRING: ('string_value', _as_str),
    RosType.PARAMETER_BYTE_ARRAY: ('byte_array_value', _as_bytes),
}
_ARRAYS: dict[int, tuple[str, Parse]] = {
    RosType.PARAMETER_BOOL_ARRAY: ('bool_array_value', _as_bool),
    RosType.PARAMETER_INTEGER_ARRAY: ('integer_array_value', _as_int),
    RosType.PARAMETER_DOUBLE_ARRAY: ('double_array_value', _as_float),
    RosType.PARAMETER_STRING_ARRAY: ('string_array_value', _as_str),
}


def _elements(value: object, parse: Parse) -> list[object] | None:
    if not isinstance(value, Sequence) or isinstance(value, str | bytes):
        return None
    out = [parse(item) for item in value]
    return None if any(item is None for item in out) else out


def from_app(value: AnyNativeParameterValue | None, kind: int) -> ParameterValue:
    """Return the app's value as a ROS value of the parameter's type `kind`.

    Raises ParameterConversionError, saying what was sent and what the parameter takes.
    """
    if kind in _SCALARS:
        field, parse = _SCALARS[kind]
        converted = parse(value)
    elif kind in _ARRAYS:
        field, parse = _ARRAYS[kind]
        converted = _elements(value, parse)
    else:
        raise ParameterConversionError('the parameter is not declared by the node')
    if converted is None:
        raise ParameterConversionError(
            f'got {_describe(value)}; the parameter takes {_TYPE_NAMES[kind]}')
    result = ParameterValue(type=kind)
    setattr(result, field, converted)
    return result
