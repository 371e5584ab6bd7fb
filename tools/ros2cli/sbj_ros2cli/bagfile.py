"""Bag files without a ROS graph: writer, metadata.yaml, info layout, reindex.

A splitting, flushing writer on rosbags' storages, rosbag2's metadata.yaml (version 9), the layout
of `ros2 bag info` and the reindexing of crashed bags.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from io import BytesIO
import os
from pathlib import Path
import re
import sqlite3
import struct
import time
from typing import Any
import zlib

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapFileWriter
from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    MessageDefinition,
    MessageDefinitionFormat,
    Qos,
)
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.rosbag2.storage_mcap import (
    McapWriter,
    write_record,
    write_uint16,
    write_uint32,
    write_uint64,
)
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
import yaml

from .errors import Ros2CliError

VERSION = 9
EXTENSIONS = {'mcap': '.mcap', 'sqlite3': '.db3'}
# At most this much recorded data sits in memory only: the pending MCAP chunk is closed and
# handed to the OS (or the sqlite3 transaction committed) at least this often.
FLUSH_INTERVAL_S = 0.5
NO_TIME = 2**63 - 1


#: Where a Chunk record's uncompressed_crc lies, from the record's first byte.
_CHUNK_CRC_OFFSET = 1 + 8 + 3 * 8
#: MCAP's Message record, and the chunk size at which rosbags closes a chunk.
_MESSAGE_OPCODE = 0x05
_CHUNK_BYTES = 2**20


class McapStorage(McapWriter):
    """rosbags' MCAP storage, writing to rosbag2's file name and flushed on request."""

    def __init__(self, folder: Path, file_name: str) -> None:
        super().__init__(folder, CompressionMode.NONE)
        # rosbags names the file after the folder; rosbag2 numbers the files of a split bag.
        # The open file object keeps writing to the renamed file.
        target = folder / file_name
        self.path.rename(target)
        self.path = target

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview,
              send_timestamp: int | None = None) -> None:
        """Append a message record with its log time (received) and publish time (sent).

        rosbags writes the log time twice; rosbag2 writes the publisher's send time as the
        record's publish_time, which tells what the publisher did from what the receiving
        process's scheduling added (a player's timing is judged by it).
        """
        self.message_start_time = min(timestamp, self.message_start_time)
        self.message_end_time = max(timestamp, self.message_end_time)
        self.channel_stats[connection.id] += 1
        self.chunk.message_start_time = min(timestamp, self.chunk.message_start_time)
        self.chunk.message_end_time = max(timestamp, self.chunk.message_end_time)
        self.chunk.msgs[connection.id].append((timestamp, self.chunk.bio.tell()))
        record = BytesIO()
        write_uint16(record, connection.id)
        write_uint32(record, 0)
        write_uint64(record, timestamp)
        write_uint64(record, timestamp if send_timestamp is None else send_timestamp)
        record.write(data)
        write_record(self.chunk.bio, _MESSAGE_OPCODE, record)
        if self.chunk.bio.tell() > _CHUNK_BYTES:
            self.close_chunk()

    def close_chunk(self) -> None:
        """Close the pending chunk as rosbags does, then write its CRC-32 in the record.

        rosbags writes 0 ("no checksum") as the chunk's uncompressed_crc, so a reader cannot
        tell a garbled chunk from a good one; with the CRC, rosbags' and mcap's readers refuse
        it. The record: opcode (1), length (8), message start and end time and uncompressed
        size (3 x 8), then the CRC (4).
        """
        crc = zlib.crc32(self.chunk.bio.getvalue())
        chunk_start = self.bio.tell()
        super().close_chunk()
        end = self.bio.tell()
        self.bio.seek(chunk_start + _CHUNK_CRC_OFFSET)
        self.bio.write(struct.pack('<I', crc))
        self.bio.seek(end)

    def flush(self) -> None:
        """Close the pending chunk if it holds messages and pass all bytes to the OS."""
        if self.chunk.msgs:
            self.close_chunk()
        self.bio.flush()

    @property
    def size(self) -> int:
        """Bytes written so far, pending chunk included."""
        return self.bio.tell() + self.chunk.bio.tell()


class Sqlite3Storage(Sqlite3Writer):
    """rosbags' sqlite3 storage, writing to rosbag2's file name, committed on request."""

    def __init__(self, folder: Path, file_name: str) -> None:
        # Sqlite3Writer.__init__ with the file name given; rosbags would name it after the folder.
        self.path = folder / file_name
        self.conn = sqlite3.connect(f'file:{self.path}', uri=True)
        self.conn.executescript(self.SQLITE_SCHEMA)
        self.cursor = self.conn.cursor()

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview,
              send_timestamp: int | None = None) -> None:
        """Append a message (rosbag2's sqlite3 schema keeps the receive time only)."""
        super().write(connection, timestamp, data)

    def flush(self) -> None:
        """Commit what was written (rosbags commits only at close)."""
        self.conn.commit()

    @property
    def size(self) -> int:
        """Bytes of the database file."""
        return self.path.stat().st_size


STORAGES: dict[str, type[McapStorage] | type[Sqlite3Storage]] = {
    'mcap': McapStorage, 'sqlite3': Sqlite3Storage}


@dataclass(frozen=True)
class Topic:
    """A recorded topic as metadata.yaml describes it."""

    name: str
    msgtype: str
    offered_qos: tuple[Qos, ...] = ()
    type_description_hash: str = ''
    msgdef: str = ''
    serialization_format: str = 'cdr'


@dataclass
class FileStats:
    """Messages and time span of one storage file."""

    path: str
    start_ns: int = NO_TIME
    end_ns: int = 0
    count: int = 0

    def add(self, timestamp_ns: int) -> None:
        """Count one message."""
        self.count += 1
        self.start_ns = min(self.start_ns, timestamp_ns)
        self.end_ns = max(self.end_ns, timestamp_ns)


def qos_yaml(qos: Iterable[Qos]) -> str:
    """Serialize offered QoS profiles as rosbag2 (v9) does in storage metadata."""
    return yaml.safe_dump(dump_qos_v9(list(qos)), default_flow_style=False,
                          sort_keys=False).strip()


def metadata_dict(storage_id: str, files: list[FileStats],
                  topics: list[tuple[Topic, int]]) -> dict[str, Any]:
    """Build metadata.yaml (rosbag2 version 9) from per-file and per-topic statistics."""
    counted = [f for f in files if f.count]
    start = min((f.start_ns for f in counted), default=0)
    end = max((f.end_ns for f in counted), default=0)
    return {'rosbag2_bagfile_information': {
        'version': VERSION,
        'storage_identifier': storage_id,
        'duration': {'nanoseconds': end - start},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(f.count for f in files),
        'topics_with_message_count': [
            {'topic_metadata': {
                'name': t.name,
                'type': t.msgtype,
                'serialization_format': t.serialization_format,
                'offered_qos_profiles': dump_qos_v9(list(t.offered_qos)),
                'type_description_hash': t.type_description_hash,
            }, 'message_count': count}
            for t, count in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f.path for f in files],
        'files': [
            {'path': f.path,
             'starting_time': {'nanoseconds_since_epoch': f.start_ns if f.count else 0},
             'duration': {'nanoseconds': f.end_ns - f.start_ns if f.count else 0},
             'message_count': f.count}
            for f in files],
        'custom_data': None,
        'ros_distro': os.environ.get('ROS_DISTRO') or 'jazzy',
    }}


def write_metadata(folder: Path, metadata: dict[str, Any]) -> None:
    """Write metadata.yaml atomically."""
    tmp = folder / 'metadata.yaml.tmp'
    tmp.write_text(yaml.safe_dump(metadata, default_flow_style=False, sort_keys=False))
    tmp.replace(folder / 'metadata.yaml')


class BagWriter:
    """Write a rosbag2 folder: numbered storage files, split by size or duration.

    write() only appends to memory; flush_if_due() (called from a timer) bounds what a crash
    loses to FLUSH_INTERVAL_S plus the timer period; close() writes metadata.yaml.
    """

    def __init__(self, folder: Path, storage_id: str = 'mcap', max_bytes: int = 0,
                 max_duration_ns: int = 0, flush_interval_s: float = FLUSH_INTERVAL_S) -> None:
        if storage_id not in STORAGES:
            raise Ros2CliError(f"Storage '{storage_id}' is not supported (mcap, sqlite3)")
        self.folder = folder
        self.storage_id = storage_id
        self.max_bytes = max_bytes
        self.max_duration_ns = max_duration_ns
        self.flush_interval_s = flush_interval_s
        self.topics: list[Topic] = []
        self.counts: list[int] = []
        self.files: list[FileStats] = []
        self._connections: list[Connection] = []
        self._storage: McapStorage | Sqlite3Storage | None = None
        self._file: FileStats = FileStats('')
        self._file_types: set[str] = set()
        self._last_flush = time.monotonic()

    def open(self) -> None:
        """Create the folder (it must not exist) and the first storage file."""
        self.folder.mkdir(parents=True)
        self._open_file()

    def _open_file(self) -> None:
        name = f'{self.folder.name}_{len(self.files)}{EXTENSIONS[self.storage_id]}'
        self._storage = STORAGES[self.storage_id](self.folder, name)
        self._file = FileStats(name)
        self._file_types = set()
        self.files.append(self._file)
        for connection in self._connections:
            self._add_to_storage(connection)

    def _add_to_storage(self, connection: Connection) -> None:
        """Write the schema (once a file) and the channel of a connection."""
        assert self._storage is not None
        if connection.msgtype not in self._file_types:
            self._storage.add_msgtype(connection)
            self._file_types.add(connection.msgtype)
        assert isinstance(connection.ext, ConnectionExtRosbag2)
        self._storage.add_connection(connection, qos_yaml(connection.ext.offered_qos_profiles))

    def add_topic(self, topic: Topic) -> int:
        """Register a topic; return the connection id that write() takes."""
        connection = Connection(
            id=len(self._connections) + 1, topic=topic.name, msgtype=topic.msgtype,
            msgdef=MessageDefinition(MessageDefinitionFormat.MSG, topic.msgdef),
            digest=topic.type_description_hash, msgcount=0,
            ext=ConnectionExtRosbag2(topic.serialization_format, list(topic.offered_qos)),
            owner=None)
        self._connections.append(connection)
        self.topics.append(topic)
        self.counts.append(0)
        self._add_to_storage(connection)
        return connection.id

    def write(self, connection_id: int, timestamp_ns: int, data: bytes | memoryview,
              send_timestamp_ns: int | None = None) -> None:
        """Append one serialized message received at timestamp_ns (sent at send_timestamp_ns)."""
        storage, stats = self._storage, self._file
        assert storage is not None
        if stats.count and (
                (self.max_duration_ns and timestamp_ns - stats.start_ns > self.max_duration_ns)
                or (self.max_bytes and storage.size >= self.max_bytes)):
            self._split()
            storage, stats = self._storage, self._file
            assert storage is not None
        storage.write(self._connections[connection_id - 1], timestamp_ns, data, send_timestamp_ns)
        stats.add(timestamp_ns)
        self.counts[connection_id - 1] += 1

    def _split(self) -> None:
        self._close_file()
        self._open_file()

    def flush_if_due(self) -> None:
        """Flush when FLUSH_INTERVAL_S passed since the last flush."""
        now = time.monotonic()
        if self._storage is not None and now - self._last_flush >= self.flush_interval_s:
            self._storage.flush()
            self._last_flush = now

    def _close_file(self) -> None:
        assert self._storage is not None
        self._storage.close(VERSION, yaml.safe_dump(
            self.metadata()['rosbag2_bagfile_information'], sort_keys=False).strip())
        self._storage = None

    def metadata(self) -> dict[str, Any]:
        """Return metadata.yaml's content for what was written so far."""
        topics = list(zip(self.topics, self.counts, strict=True))
        return metadata_dict(self.storage_id, self.files, topics)

    def close(self) -> None:
        """Finish the storage file and write metadata.yaml."""
        if self._storage is not None:
            self._close_file()
        write_metadata(self.folder, self.metadata())


# ---- ros2 bag info ------------------------------------------------------------------------

def _seconds_text(ns: int) -> str:
    return f'{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}'


def _time_point_text(ns: int) -> str:
    local = time.localtime(ns // 1_000_000_000)
    return (f'{time.strftime("%b %e %Y", local)} {time.strftime("%H:%M:%S", local)}.'
            f'{ns % 1_000_000_000:09d} ({_seconds_text(ns)})')


def size_text(size: int) -> str:
    """Format a byte count as rosbag2 does: '512 B', '1.5 KiB', '2.0 MiB'."""
    value, units = float(size), ['B', 'KiB', 'MiB', 'GiB', 'TiB']
    index = 0
    while value >= 1024 and index < 4:
        value /= 1024
        index += 1
    return f'{value:.0f} {units[index]}' if index == 0 else f'{value:.1f} {units[index]}'


def is_service_event(name: str, msgtype: str) -> bool:
    """Tell whether a topic carries service introspection events."""
    return name.endswith('/_service_event') and '/srv/' in msgtype and msgtype.endswith('_Event')


def info_text(metadata: dict[str, Any], bag_size: int) -> str:
    """Format metadata.yaml as `ros2 bag info` prints it (labels padded to 19 columns)."""
    info = metadata['rosbag2_bagfile_information']
    start = info['starting_time']['nanoseconds_since_epoch']
    duration = info['duration']['nanoseconds']
    indent = ' ' * 19
    topics = sorted(info['topics_with_message_count'], key=lambda t: t['topic_metadata']['name'])
    plain = [t for t in topics
             if not is_service_event(t['topic_metadata']['name'], t['topic_metadata']['type'])]
    services = [t for t in topics if t not in plain]
    files = info.get('relative_file_paths') or ['']
    lines = ['', f'Files:             {files[0]}', *(indent + f for f in files[1:]),
             f'Bag size:          {size_text(bag_size)}',
             f'Storage id:        {info["storage_identifier"]}',
             f'ROS Distro:        {info.get("ros_distro") or "unknown"}',
             f'Duration:          {_seconds_text(duration)}s',
             f'Start:             {_time_point_text(start)}',
             f'End:               {_time_point_text(start + duration)}',
             f'Messages:          '
             f'{info["message_count"] - sum(t["message_count"] for t in services)}']
    topic_lines = [
        f'Topic: {t["topic_metadata"]["name"]} | Type: {t["topic_metadata"]["type"]} | '
        f'Count: {t["message_count"]} | '
        f'Serialization Format: {t["topic_metadata"]["serialization_format"]}' for t in plain]
    lines.append('Topic information: ' + (topic_lines[0] if topic_lines else ''))
    lines.extend(indent + line for line in topic_lines[1:])
    lines.append(f'Service:           {len(services)}')
    service_lines = [
        f'Service: {t["topic_metadata"]["name"].removesuffix("/_service_event")} | '
        f'Type: {t["topic_metadata"]["type"].removesuffix("_Event")} | '
        f'Event Count: {t["message_count"]} | '
        f'Serialization Format: {t["topic_metadata"]["serialization_format"]}'
        for t in services]
    lines.append('Service information: ' + (service_lines[0] if service_lines else ''))
    lines.extend(' ' * 21 + line for line in service_lines[1:])
    return '\n'.join(lines)


def read_metadata(folder: Path) -> dict[str, Any]:
    """Load a bag's metadata.yaml."""
    path = folder / 'metadata.yaml'
    try:
        return dict(yaml.safe_load(path.read_text()))
    except OSError as err:
        raise Ros2CliError(f"Could not read metadata for {folder}: {err.strerror}. "
                           f"If the recording crashed, run 'ros2 bag reindex {folder}'.") from err


def bag_size(folder: Path, metadata: dict[str, Any]) -> int:
    """Sum the sizes of the bag's storage files."""
    paths = metadata['rosbag2_bagfile_information'].get('relative_file_paths', [])
    return sum((folder / Path(p).name).stat().st_size for p in paths
               if (folder / Path(p).name).exists())


# ---- ros2 bag reindex ---------------------------------------------------------------------

def storage_files(folder: Path, storage_id: str | None = None) -> tuple[str, list[Path]]:
    """Find the storage files of a bag folder in split order; return (storage id, files)."""
    ids = [storage_id] if storage_id else list(EXTENSIONS)
    for sid in ids:
        files = list(folder.glob(f'*{EXTENSIONS[sid]}'))
        if files:
            def split_index(path: Path) -> tuple[int, str]:
                match = re.search(r'_(\d+)$', path.stem)
                return (int(match[1]) if match else -1, path.name)
            return sid, sorted(files, key=split_index)
    raise Ros2CliError(f'No storage files found in {folder}')


@dataclass
class _ScannedTopic:
    topic: Topic
    count: int = 0


@dataclass
class _Scan:
    stats: FileStats
    topics: list[_ScannedTopic] = field(default_factory=list)


def _hash_of(msgtype: str, msgdef: str) -> str:
    """Compute RIHS01 of a type from its stored ros2msg definition ('' when impossible)."""
    try:
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(msgdef, msgtype))
        return store.hash_rihs01(msgtype)
    except Exception:  # a definition rosbags cannot parse leaves the hash empty
        return ''


def _topic_from_channel(channel: Channel, schema: Schema | None) -> Topic:
    msgdef = schema.data.decode() if schema is not None else ''
    msgtype = schema.name if schema is not None else ''
    qos_text = channel.metadata.get('offered_qos_profiles', '')
    return Topic(channel.topic, msgtype, tuple(parse_qos(yaml.safe_load(qos_text) or [])),
                 channel.metadata.get('topic_type_hash') or _hash_of(msgtype, msgdef), msgdef,
                 channel.message_encoding)


def _scan_complete_mcap(path: Path) -> _Scan | None:
    """Read the summary of an intact MCAP file; None when it has none (a crashed recording)."""
    try:
        with path.open('rb') as stream:
            summary = make_reader(stream).get_summary()
    except (McapError, ValueError, OSError, EOFError):
        return None
    if summary is None or summary.statistics is None:
        return None
    stats = summary.statistics
    scan = _Scan(FileStats(path.name, stats.message_start_time, stats.message_end_time,
                           stats.message_count))
    for cid, channel in sorted(summary.channels.items()):
        topic = _topic_from_channel(channel, summary.schemas.get(channel.schema_id))
        scan.topics.append(_ScannedTopic(topic, stats.channel_message_counts.get(cid, 0)))
    return scan


def _complete_records(path: Path) -> Iterator[Any]:
    """Yield the records of an MCAP file up to where it was cut off."""
    with path.open('rb') as stream:
        records = StreamReader(stream, validate_crcs=False).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except Exception:  # a truncated record ends what can be read
                return
            yield record


def repair_mcap(path: Path) -> _Scan:
    """Rewrite a truncated MCAP file (no summary, cut-off last chunk) into a complete one."""
    tmp = path.with_name(path.name + '.reindex')
    scan = _Scan(FileStats(path.name))
    schemas: dict[int, tuple[int, Schema]] = {}
    channels: dict[int, tuple[int, _ScannedTopic]] = {}
    with tmp.open('wb') as out:
        writer = McapFileWriter(out, compression=CompressionType.NONE)
        writer.start(profile='ros2', library='sbj_ros2cli reindex')
        for record in _complete_records(path):
            if isinstance(record, Schema) and record.id not in schemas:
                schemas[record.id] = (
                    writer.register_schema(record.name, record.encoding, record.data), record)
            elif isinstance(record, Channel) and record.id not in channels:
                new_schema, schema = schemas.get(record.schema_id, (0, None))
                entry = _ScannedTopic(_topic_from_channel(record, schema))
                channels[record.id] = (writer.register_channel(
                    record.topic, record.message_encoding, new_schema, record.metadata), entry)
                scan.topics.append(entry)
            elif isinstance(record, Message) and record.channel_id in channels:
                new_channel, entry = channels[record.channel_id]
                writer.add_message(new_channel, record.log_time, record.data,
                                   record.publish_time, record.sequence)
                entry.count += 1
                scan.stats.add(record.log_time)
            elif isinstance(record, Footer):
                break
        writer.finish()
    tmp.replace(path)
    return scan


def _scan_sqlite3(path: Path) -> _Scan:
    scan = _Scan(FileStats(path.name))
    with sqlite3.connect(path) as conn:
        rows = conn.execute(
            'SELECT t.name, t.type, t.serialization_format, t.offered_qos_profiles, '
            't.type_description_hash, COUNT(m.id), MIN(m.timestamp), MAX(m.timestamp) '
            'FROM topics t LEFT JOIN messages m ON m.topic_id = t.id GROUP BY t.id ORDER BY t.id')
        for name, msgtype, fmt, qos_text, digest, count, first, last in rows:
            topic = Topic(name, msgtype, tuple(parse_qos(yaml.safe_load(qos_text or '') or [])),
                          digest or '', '', fmt)
            scan.topics.append(_ScannedTopic(topic, count))
            if count:
                scan.stats.count += count
                scan.stats.start_ns = min(scan.stats.start_ns, first)
                scan.stats.end_ns = max(scan.stats.end_ns, last)
    return scan


def reindex(folder: Path, storage_id: str | None = None) -> dict[str, Any]:
    """Rebuild metadata.yaml of a bag from its storage files; repair cut-off MCAP files."""
    sid, paths = storage_files(folder, storage_id)
    scans = []
    for path in paths:
        if sid == 'sqlite3':
            scans.append(_scan_sqlite3(path))
        else:
            scans.append(_scan_complete_mcap(path) or repair_mcap(path))
    merged: dict[tuple[str, str, tuple[Qos, ...]], list[Any]] = {}
    for scan in scans:
        for entry in scan.topics:
            key = (entry.topic.name, entry.topic.msgtype, entry.topic.offered_qos)
            merged.setdefault(key, [entry.topic, 0])[1] += entry.count
    metadata = metadata_dict(sid, [s.stats for s in scans],
                             [(topic, count) for topic, count in merged.values()])
    write_metadata(folder, metadata)
    return metadata
