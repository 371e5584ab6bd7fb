"""Message definitions for bag schemas: rosbags' Jazzy typestore plus the .msg files installed."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from . import ament
from .errors import PackageNotFoundError, TypeNotFoundError


@lru_cache(maxsize=1)
def _typestore() -> Typestore:
    return get_typestore(Stores.ROS2_JAZZY)


def _msg_file(msgtype: str, search: list[Path]) -> Path:
    package, _, name = msgtype.split('/')
    try:
        path = ament.share_directory(package, search) / 'msg' / f'{name}.msg'
    except PackageNotFoundError as err:
        raise TypeNotFoundError(f'no definition of {msgtype}: {err}') from err
    if not path.is_file():
        raise TypeNotFoundError(f'no definition of {msgtype}: {path} is missing')
    return path


def _register(msgtype: str, store: Typestore, search: list[Path]) -> None:
    """Add msgtype and what it uses to the store, reading .msg files the store lacks."""
    pending = [msgtype]
    while pending:
        current = pending.pop()
        if current in store.fielddefs:
            continue
        types = get_types_from_msg(_msg_file(current, search).read_text(), current)
        store.register(types)
        for _, (_, fields) in types.items():
            for _, desc in fields:
                pending.extend(_used_types(desc))


def _used_types(desc: tuple[object, object]) -> list[str]:
    """Return the message type a rosbags field description refers to, if any.

    Descriptions are (NAME, 'pkg/msg/T'), (BASE, ('uint8', 0)) or (ARRAY|SEQUENCE, (inner, n)).
    """
    node_type, detail = desc
    if getattr(node_type, 'name', '') == 'NAME' and isinstance(detail, str):
        return [detail]
    if isinstance(detail, tuple) and detail and isinstance(detail[0], tuple):
        return _used_types(detail[0])
    return []


def definition(msgtype: str, search: list[Path] | None = None) -> tuple[str, str]:
    """Return (ros2msg definition with dependencies, RIHS01 hash) of a message type."""
    store = _typestore()
    if msgtype not in store.fielddefs:
        _register(msgtype, store, ament.prefixes() if search is None else search)
    text, _ = store.generate_msgdef(msgtype, ros_version=2)
    return text, store.hash_rihs01(msgtype)
