"""ros2msg schemas of installed interfaces: a type's definition followed by those it uses.

The Foxglove app decodes a CDR channel from its `ros2msg` schema, which is the format rosbag2
writes into MCAP files: the type's own .msg text, then for every type it uses, a line of 80
'=' and `MSG: pkg/msg/Type` before that type's text. rosbags generates it from its type store;
the types the store lacks (this workspace's `sbj_interfaces`) are read from the installed
.msg and .srv files, found through the ament index as every ROS tool finds them.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
import threading

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

#: The line that ends a service's request and starts its response in a .srv file.
SRV_SEPARATOR = '---'

_STORE_LOCK = threading.Lock()


class SchemaError(Exception):
    """An interface's definition cannot be found or read; the message names the file."""


@lru_cache(maxsize=1)
def _store() -> Typestore:
    return get_typestore(Stores.ROS2_JAZZY)


def interface_file(interface_type: str) -> Path:
    """Return the installed .msg/.srv file of 'pkg/msg/Name' or 'pkg/srv/Name'."""
    parts = interface_type.split('/')
    if len(parts) != 3 or parts[1] not in ('msg', 'srv') or not all(parts):
        raise SchemaError(f'{interface_type!r} is not an interface type of the form '
                          "'package/msg/Name' or 'package/srv/Name'")
    package, kind, name = parts
    try:
        share = Path(get_package_share_directory(package))
    except PackageNotFoundError as err:
        raise SchemaError(f'no definition of {interface_type}: package {package!r} is not '
                          'installed (source its workspace first)') from err
    path = share / kind / f'{name}.{kind}'
    if not path.is_file():
        raise SchemaError(f'no definition of {interface_type}: {path} is missing')
    return path


def _referenced_types(fields: Sequence[tuple[str, tuple[Nodetype, object]]]) -> list[str]:
    """Return the message types a rosbags field list refers to."""
    found = []
    for _, (node_type, detail) in fields:
        if node_type == Nodetype.NAME and isinstance(detail, str):
            found.append(detail)
        elif node_type in (Nodetype.ARRAY, Nodetype.SEQUENCE) and isinstance(detail, tuple):
            inner_type, inner_detail = detail[0]
            if inner_type == Nodetype.NAME and isinstance(inner_detail, str):
                found.append(inner_detail)
    return found


def _register(msgtype: str, text: str, store: Typestore) -> str:
    """Add a type given by its text, and every type it uses that the store lacks.

    Return the name the store knows the type by: rosbags files a service part
    'pkg/srv/Name_Request' as 'pkg/srv/msg/Name_Request'.
    """
    pending = [(msgtype, text)]
    registered = ''
    while pending:
        name, definition = pending.pop()
        types = get_types_from_msg(definition, name)
        registered = registered or next(iter(types))
        store.register(types)
        for _, fields in types.values():
            for used in _referenced_types(fields):
                if used not in store.fielddefs:
                    pending.append((used, interface_file(used).read_text()))
    return registered


def message_schema(msgtype: str) -> str:
    """Return the ros2msg schema of a message type ('sensor_msgs/msg/JointState')."""
    store = _store()
    with _STORE_LOCK:
        if msgtype not in store.fielddefs:
            _register(msgtype, interface_file(msgtype).read_text(), store)
        text, _ = store.generate_msgdef(msgtype, ros_version=2)
    return text


def service_schemas(srvtype: str) -> tuple[str, str]:
    """Return the ros2msg schemas of a service's request and response ('pkg/srv/Name')."""
    text = interface_file(srvtype).read_text()
    lines = text.splitlines()
    if lines.count(SRV_SEPARATOR) != 1:
        raise SchemaError(f'{interface_file(srvtype)} has {lines.count(SRV_SEPARATOR)} '
                          f"'{SRV_SEPARATOR}' lines; a service has exactly one")
    cut = lines.index(SRV_SEPARATOR)
    store = _store()
    schemas = []
    package, _, name = srvtype.split('/')
    for suffix, part in (('_Request', lines[:cut]), ('_Response', lines[cut + 1:])):
        stored = f'{package}/srv/msg/{name}{suffix}'
        with _STORE_LOCK:
            if stored not in store.fielddefs:
                stored = _register(f'{srvtype}{suffix}', '\n'.join(part) + '\n', store)
            schemas.append(store.generate_msgdef(stored, ros_version=2)[0])
    return schemas[0], schemas[1]
