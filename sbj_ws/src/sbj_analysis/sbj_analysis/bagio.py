"""Read a rosbag2 recording with the message types stored in it, also when it is damaged.

A complete bag (a folder with metadata.yaml) is read with rosbags' AnyReader, which registers
the message definitions the recorder stored in the bag (our sbj_interfaces types included), so
no ROS installation is needed. A bag whose recorder was killed (an MCAP file without summary and
footer, no metadata.yaml) is read by scanning the MCAP records directly: every complete record
is kept, an uncompressed chunk cut off at the end is read up to its last complete record, and
what was lost is said in `BagContents.problems`.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator
import dataclasses
from pathlib import Path
import struct
from typing import Any
import zlib

from sbj_analysis.errors import BagError

MCAP_MAGIC = b'\x89MCAP0\r\n'
_OP_FOOTER = 0x02
_OP_SCHEMA = 0x03
_OP_CHANNEL = 0x04
_OP_MESSAGE = 0x05
_OP_CHUNK = 0x06
_IDL_SEPARATOR = '=' * 80 + '\n'


@dataclasses.dataclass
class BagContents:
    """The decoded messages of a bag, by topic, in receive-time order.

    Attributes:
        path: the bag as given.
        reader: 'rosbag2' (AnyReader with metadata.yaml) or 'mcap-scan' (records read directly).
        messages: topic -> [(receive time [ns], message)], sorted by receive time.
        types: topic -> message type name, for every topic in the bag (decoded or not).
        counts: topic -> number of records found (decodable or not).
        complete: the storage ended properly (footer, or metadata.yaml and a valid file).
        problems: what is damaged or missing at the file level, one sentence each.

    """

    path: Path
    reader: str
    messages: dict[str, list[tuple[int, Any]]]
    types: dict[str, str]
    counts: dict[str, int]
    complete: bool
    problems: list[str]

    def topic(self, name: str) -> list[tuple[int, Any]]:
        """Return the (receive time [ns], message) list of a topic, empty if absent."""
        return self.messages.get(name, [])


def read_bag(path: str | Path, topics: Collection[str] | None = None) -> BagContents:
    """Read a bag folder, an .mcap file or a folder of .mcap files; decode only `topics`."""
    bag = Path(path)
    if not bag.exists():
        raise BagError(f'{bag} does not exist; give the folder `ros2 bag record` wrote (with '
                       'metadata.yaml and the .mcap file) or an .mcap file')
    wanted = None if topics is None else set(topics)
    if bag.is_file():
        return _read_file(bag, wanted)
    if (bag / 'metadata.yaml').is_file():
        try:
            return _read_anyreader(bag, wanted)
        except BagError:
            raise
        except Exception as err:  # rosbags raises several unrelated types on damaged storage
            mcaps = _mcap_files(bag)
            if not mcaps:
                raise BagError(f'rosbags cannot read the bag {bag}: {err}; it has no .mcap file '
                               'to scan instead') from err
            contents = scan_mcap_files(bag, mcaps, wanted)
            contents.problems.insert(0, f'rosbags could not read the bag ({err}); its .mcap '
                                        'files were scanned record by record instead')
            return contents
    mcaps = _mcap_files(bag)
    if mcaps:
        contents = scan_mcap_files(bag, mcaps, wanted)
        contents.problems.insert(0, 'no metadata.yaml (the recorder did not finish, e.g. it was '
                                    'killed); the .mcap files were scanned record by record')
        return contents
    if list(bag.glob('*.db3')):
        raise BagError(f'{bag} holds sqlite3 (.db3) storage but no metadata.yaml; only MCAP '
                       'storage can be read without it: run `ros2 bag reindex` on the folder '
                       'first')
    raise BagError(f'{bag} is not a bag: it has neither metadata.yaml nor an .mcap file; give '
                   'the folder `ros2 bag record` wrote')


def _mcap_files(folder: Path) -> list[Path]:
    def key(p: Path) -> tuple[str, int]:
        stem, _, number = p.stem.rpartition('_')
        return (stem, int(number)) if number.isdigit() else (p.stem, -1)

    return sorted(folder.glob('*.mcap'), key=key)


def _read_file(bag: Path, wanted: set[str] | None) -> BagContents:
    if bag.suffix == '.db3':
        raise BagError(f'{bag} is an sqlite3 bag file; pass the folder that holds it and its '
                       'metadata.yaml')
    if bag.suffix == '.bag':
        return _read_anyreader(bag, wanted)
    with bag.open('rb') as stream:
        magic = stream.read(len(MCAP_MAGIC))
    if magic != MCAP_MAGIC:
        raise BagError(f'{bag} is not a bag: not an MCAP file (wrong magic bytes) and not a '
                       'folder with metadata.yaml')
    return scan_mcap_files(bag, [bag], wanted)


def _read_anyreader(bag: Path, wanted: set[str] | None) -> BagContents:
    from rosbags.highlevel import AnyReader

    messages: dict[str, list[tuple[int, Any]]] = {}
    types: dict[str, str] = {}
    counts: dict[str, int] = {}
    problems: list[str] = []
    undecodable: dict[str, int] = {}
    with AnyReader([bag], default_typestore=fallback_typestore()) as reader:
        for connection in reader.connections:
            types[connection.topic] = connection.msgtype
            counts[connection.topic] = counts.get(connection.topic, 0) + connection.msgcount
        selected = [c for c in reader.connections if wanted is None or c.topic in wanted]
        for connection, timestamp, raw in reader.messages(connections=selected):
            try:
                msg = reader.deserialize(raw, connection.msgtype)
            except Exception:  # a corrupt record must not end the analysis
                undecodable[connection.topic] = undecodable.get(connection.topic, 0) + 1
                continue
            messages.setdefault(connection.topic, []).append((timestamp, msg))
    problems += [f'{n} message(s) on {topic} could not be decoded and were skipped'
                 for topic, n in undecodable.items()]
    return BagContents(bag, 'rosbag2', messages, types, counts, True, problems)


def fallback_typestore() -> Any:
    """Return a ROS 2 Jazzy typestore with sbj_interfaces added where their .msg files exist.

    Used only for connections whose bag carries no message definition.
    """
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    folder = interface_msg_dir()
    if folder is not None:
        types: dict[str, Any] = {}
        for file in sorted(folder.glob('*.msg')):
            types.update(get_types_from_msg(file.read_text(encoding='utf-8'),
                                            f'sbj_interfaces/msg/{file.stem}'))
        store.register(types)
    return store


def interface_msg_dir() -> Path | None:
    """Return the folder of the sbj_interfaces .msg files (source tree or install), if any."""
    source = Path(__file__).resolve().parents[2] / 'sbj_interfaces' / 'msg'
    if source.is_dir():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory
    except ImportError:
        return None
    try:
        installed = Path(get_package_share_directory('sbj_interfaces')) / 'msg'
    except (LookupError, ValueError):
        return None
    return installed if installed.is_dir() else None


# --- the MCAP record scanner ------------------------------------------------------------------


@dataclasses.dataclass
class _Scan:
    schemas: dict[int, tuple[str, str, str]] = dataclasses.field(default_factory=dict)
    channels: dict[int, tuple[str, int]] = dataclasses.field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = dataclasses.field(default_factory=list)
    footer: bool = False
    problems: list[str] = dataclasses.field(default_factory=list)


class _TruncatedError(Exception):
    pass


def _string(body: memoryview, offset: int) -> tuple[str, int]:
    (length,) = struct.unpack_from('<I', body, offset)
    end = offset + 4 + length
    if end > len(body):
        raise _TruncatedError
    return bytes(body[offset + 4:end]).decode('utf-8', errors='replace'), end


def _records(data: memoryview) -> Iterator[tuple[int, memoryview, bool]]:
    """Yield (opcode, body, whole) for each record; a cut-off last record has whole=False."""
    offset = 0
    while offset < len(data):
        if offset + 9 > len(data):
            yield -1, data[offset:], False
            return
        opcode = data[offset]
        (length,) = struct.unpack_from('<Q', data, offset + 1)
        start = offset + 9
        end = start + length
        if end > len(data):
            yield opcode, data[start:], False
            return
        yield opcode, data[start:end], True
        offset = end


def _decompress(compression: str, payload: bytes, size: int) -> bytes:
    if compression == '':
        return payload
    if compression == 'zstd':
        import zstandard

        return zstandard.ZstdDecompressor().decompress(payload, max_output_size=size)
    if compression == 'lz4':
        import lz4.frame

        return bytes(lz4.frame.decompress(payload))
    raise ValueError(f'unsupported chunk compression {compression!r}')


def _scan_records(data: memoryview, scan: _Scan, where: str, *, top: bool) -> bool:
    """Parse records into scan; return False where the data ended inside a record."""
    for opcode, body, whole in _records(data):
        try:
            if opcode == _OP_FOOTER and top:
                scan.footer = True
                return True
            if opcode == _OP_SCHEMA and whole:
                (sid,) = struct.unpack_from('<H', body, 0)
                name, offset = _string(body, 2)
                encoding, offset = _string(body, offset)
                definition, _ = _string(body, offset)
                scan.schemas[sid] = (name, encoding, definition)
            elif opcode == _OP_CHANNEL and whole:
                cid, sid = struct.unpack_from('<HH', body, 0)
                topic, _ = _string(body, 4)
                scan.channels[cid] = (topic, sid)
            elif opcode == _OP_MESSAGE and whole:
                (cid,) = struct.unpack_from('<H', body, 0)
                (log_time,) = struct.unpack_from('<Q', body, 6)
                scan.messages.append((cid, log_time, bytes(body[22:])))
            elif opcode == _OP_CHUNK:
                if len(body) < 32:
                    raise _TruncatedError
                (size,) = struct.unpack_from('<Q', body, 16)
                compression, offset = _string(body, 28)
                (length,) = struct.unpack_from('<Q', body, offset)
                payload = body[offset + 8:offset + 8 + length]
                if whole and len(payload) == length:
                    inner = _decompress(compression, bytes(payload), size)
                    (crc,) = struct.unpack_from('<I', body, 24)
                    if crc and zlib.crc32(inner) != crc:
                        # 0 means "not computed" (rosbags' own writer); ours writes it.
                        scan.problems.append(f'{where}: a chunk fails its CRC check '
                                             '(garbled); its messages were skipped')
                        continue
                    if not _scan_records(memoryview(inner), scan, where, top=False):
                        scan.problems.append(f'{where}: a chunk ends inside a record')
                elif compression == '':
                    _scan_records(payload, scan, where, top=False)
                    scan.problems.append(f'{where}: the last chunk is cut off; read up to its '
                                         'last complete record')
                    return False
                else:
                    scan.problems.append(f'{where}: the last chunk ({compression}) is cut off '
                                         'and cannot be decompressed; its messages are lost')
                    return False
        except (_TruncatedError, struct.error):
            scan.problems.append(f'{where}: a damaged record was skipped')
            continue
        except (ValueError, ImportError, OSError) as err:
            scan.problems.append(f'{where}: a chunk could not be decompressed ({err}); its '
                                 'messages are lost')
            continue
        if not whole:
            return False
    return True


def scan_mcap_files(bag: Path, files: list[Path], wanted: set[str] | None) -> BagContents:
    """Read MCAP files record by record, tolerating a missing summary, footer or tail."""
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    messages: dict[str, list[tuple[int, Any]]] = {}
    types: dict[str, str] = {}
    counts: dict[str, int] = {}
    problems: list[str] = []
    complete = True
    store = get_typestore(Stores.EMPTY)
    fallback = None
    registered: set[str] = set()
    for file in files:
        try:
            raw = file.read_bytes()
        except OSError as err:
            raise BagError(f'cannot read {file}: {err.strerror}') from err
        if raw[:len(MCAP_MAGIC)] != MCAP_MAGIC:
            raise BagError(f'{file} is not an MCAP file (wrong magic bytes)')
        scan = _Scan()
        data = memoryview(raw)[len(MCAP_MAGIC):]
        ended = _scan_records(data, scan, file.name, top=True)
        problems += scan.problems
        if not scan.footer:
            complete = False
            if ended:
                problems.append(f'{file.name}: no summary and no footer (the recorder did not '
                                'close the file); all complete records were read')
            else:
                problems.append(f'{file.name}: the file ends inside a record (cut off at '
                                f'{len(raw)} bytes); messages after that point are lost')
        for name, encoding, definition in scan.schemas.values():
            if name in registered or not definition:
                continue
            try:
                if encoding == 'ros2msg':
                    store.register(get_types_from_msg(definition, name))
                elif encoding in ('ros2idl', 'omgidl'):
                    typs: dict[str, Any] = {}
                    parts = definition.split(_IDL_SEPARATOR) if definition.startswith(
                        _IDL_SEPARATOR + 'IDL: ') else [definition]
                    for part in parts:
                        text = part.split('\n', 1)[1] if part.startswith('IDL: ') else part
                        if text.strip():
                            typs.update(get_types_from_idl(text))
                    store.register(typs)
                registered.add(name)
            except Exception as err:  # a bad definition loses its topic, not the bag
                problems.append(f'{file.name}: the stored definition of {name} could not be '
                                f'parsed ({err})')
        undecodable: dict[str, int] = {}
        for cid, log_time, payload in scan.messages:
            channel = scan.channels.get(cid)
            if channel is None:
                continue
            topic, sid = channel
            msgtype = scan.schemas.get(sid, ('', '', ''))[0]
            types[topic] = msgtype
            counts[topic] = counts.get(topic, 0) + 1
            if wanted is not None and topic not in wanted:
                continue
            try:
                if msgtype in registered:
                    msg = store.deserialize_cdr(payload, msgtype)
                else:
                    fallback = fallback or fallback_typestore()
                    msg = fallback.deserialize_cdr(payload, msgtype)
            except Exception:  # a record cut or corrupted inside its payload
                undecodable[topic] = undecodable.get(topic, 0) + 1
                continue
            messages.setdefault(topic, []).append((log_time, msg))
        for topic, sid in scan.channels.values():
            types.setdefault(topic, scan.schemas.get(sid, ('', '', ''))[0])
            counts.setdefault(topic, 0)
        problems += [f'{file.name}: {n} message(s) on {topic} could not be decoded'
                     for topic, n in undecodable.items()]
    for records in messages.values():
        records.sort(key=lambda item: item[0])
    return BagContents(bag, 'mcap-scan', messages, types, counts, complete, problems)
