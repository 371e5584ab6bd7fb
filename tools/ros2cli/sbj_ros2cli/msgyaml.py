"""Messages to and from YAML the way ros2cli prints and fills them.

rosidl_runtime_py (message_to_yaml, set_message_fields) has no wheel; this is the part of it the
verbs need, driven by get_fields_and_field_types(), which every generated message class has.
"""

from __future__ import annotations

import array
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
import importlib
import re
import sys
from typing import Any

import numpy as np
import yaml

from .errors import TypeNotFoundError

_FIELD_TYPE = re.compile(
    r'^(?:sequence<(?P<seq>[^,>]+)(?:,\s*(?P<bound>\d+))?>|(?P<arr>[^\[]+)\[(?P<size>\d+)\])$')


@dataclass(frozen=True)
class FieldType:
    """One entry of get_fields_and_field_types(), parsed."""

    element: str  # 'double', 'string', 'std_msgs/Header', ...
    kind: str  # 'single', 'array', 'bounded', 'sequence'
    size: int = 0

    @property
    def is_message(self) -> bool:
        """Tell whether the element type is a message."""
        return '/' in self.element

    @property
    def element_name(self) -> str:
        """Name the element type as rosidl does ('pkg/msg/Name', 'string', 'double')."""
        if self.is_message:
            package, _, name = self.element.rpartition('/')
            return f'{package.split("/")[0]}/msg/{name}'
        return 'string' if self.element.startswith('string') else (
            'wstring' if self.element.startswith('wstring') else self.element)


def parse_field_type(text: str) -> FieldType:
    """Parse a field type string such as 'sequence<double>', 'double[9]' or 'std_msgs/Header'."""
    match = _FIELD_TYPE.match(text.strip())
    if match is None:
        return FieldType(text.strip(), 'single')
    if match['seq'] is not None:
        if match['bound'] is not None:
            return FieldType(match['seq'].strip(), 'bounded', int(match['bound']))
        return FieldType(match['seq'].strip(), 'sequence')
    return FieldType(match['arr'].strip(), 'array', int(match['size']))


def import_type(type_name: str, kind: str = 'msg') -> Any:
    """Import an interface class from 'pkg/msg/Name' (or 'pkg/Name')."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], kind, parts[1]]
    if len(parts) != 3 or not all(parts):
        raise TypeNotFoundError(f'The passed {"message" if kind == "msg" else "service"} type '
                                'is invalid')
    try:
        module = importlib.import_module(f'{parts[0]}.{parts[1]}')
        return getattr(module, parts[2])
    except (ImportError, AttributeError) as err:
        raise TypeNotFoundError(
            f'The passed {"message" if kind == "msg" else "service"} type is invalid') from err


def message_type_of_field(field: FieldType) -> Any:
    """Import the message class of a field whose element is a message."""
    package, _, name = field.element.rpartition('/')
    return import_type(f'{package.split("/")[0]}/msg/{name}')


def _abbreviate(value: Any, field: FieldType) -> str:
    if field.kind == 'array':
        return f'<array type: {field.element_name}[{field.size}]>'
    if field.kind == 'bounded':
        return f'<sequence type: {field.element_name}[{field.size}], length: {len(value)}>'
    return f'<sequence type: {field.element_name}, length: {len(value)}>'


def message_to_ordereddict(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False,
                           no_str: bool = False) -> OrderedDict[str, Any]:
    """Convert a message to an OrderedDict in field order (rosidl_runtime_py's rules)."""
    result: OrderedDict[str, Any] = OrderedDict()
    for name, type_text in msg.get_fields_and_field_types().items():
        result[name] = _convert(getattr(msg, name), parse_field_type(type_text),
                                truncate_length, no_arr, no_str)
    return result


def _convert(value: Any, field: FieldType | None, truncate_length: int | None, no_arr: bool,
             no_str: bool) -> Any:
    if isinstance(value, bytes):
        text = ''.join(chr(c) for c in value[:truncate_length])
        return text + '...' if truncate_length is not None and len(value) > truncate_length \
            else text
    if isinstance(value, str):
        if no_str:
            return f'<string length: <{len(value)}>>'
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + '...'
        return value
    if isinstance(value, list | tuple | array.array | np.ndarray):
        if no_arr and field is not None and field.kind != 'single':
            return _abbreviate(value, field)
        items = [_convert(v, None, truncate_length, no_arr, no_str)
                 for v in value[:truncate_length]]
        if truncate_length is not None and len(value) > truncate_length:
            items.append('...')
        return tuple(items) if isinstance(value, tuple) else items
    if isinstance(value, np.number | np.bool_):
        return value.item()
    if isinstance(value, bool | int | float):
        return value
    return message_to_ordereddict(value, truncate_length=truncate_length, no_arr=no_arr,
                                  no_str=no_str)


class _Dumper(yaml.Dumper):
    """yaml's default Dumper plus OrderedDict as a plain mapping in insertion order."""


def _represent_ordereddict(dumper: yaml.Dumper, data: OrderedDict[str, Any]) -> yaml.Node:
    return yaml.nodes.MappingNode(
        'tag:yaml.org,2002:map',
        [(dumper.represent_data(k), dumper.represent_data(v)) for k, v in data.items()])


_Dumper.add_representer(OrderedDict, _represent_ordereddict)


def message_to_yaml(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False,
                    no_str: bool = False, flow_style: bool = False) -> str:
    """Render a message as `ros2 topic echo` does (block style, lists one item a line)."""
    return yaml.dump(
        message_to_ordereddict(msg, truncate_length=truncate_length, no_arr=no_arr,
                               no_str=no_str),
        Dumper=_Dumper, allow_unicode=True, width=sys.maxsize, default_flow_style=flow_style)


def set_message_fields(msg: Any, values: dict[str, Any]) -> list[Callable[[Any], None]]:
    """Fill a message from a dict as `ros2 topic pub` does.

    Unknown field names raise AttributeError ("'X' object has no attribute 'y'"). A Header given
    as 'auto' or a Time given as 'now' is left for the caller: the returned setters take a stamp.
    """
    stamp_setters: list[Callable[[Any], None]] = []
    _fill(msg, values, stamp_setters)
    return stamp_setters


def _fill(msg: Any, values: Any, stamp_setters: list[Callable[[Any], None]]) -> None:
    if not isinstance(values, dict):
        raise TypeError(f'Value "{values}" is invalid, it should be a dict')
    types = msg.get_fields_and_field_types()
    for name, given in values.items():
        current = getattr(msg, name)  # an unknown name raises AttributeError here
        field = parse_field_type(types[name])
        qualified = f'{type(current).__module__}.{type(current).__name__}'
        if qualified == 'std_msgs.msg._header.Header' and given == 'auto':
            stamp_setters.append(partial(setattr, current, 'stamp'))
            continue
        if qualified == 'builtin_interfaces.msg._time.Time' and given == 'now':
            stamp_setters.append(partial(setattr, msg, name))
            continue
        if field.is_message and field.kind != 'single':
            element_type = message_type_of_field(field)
            value: Any = []
            for item in given:
                sub = element_type()
                _fill(sub, item, stamp_setters)
                value.append(sub)
        elif isinstance(current, array.array):
            value = array.array(current.typecode, given)
        elif isinstance(current, np.ndarray):
            value = np.array(given, dtype=current.dtype)
        elif field.is_message:
            value = type(current)()
            _fill(value, given, stamp_setters)
        elif type(given) is type(current):
            value = given
        else:
            value = type(current)(given)
        setattr(msg, name, value)
