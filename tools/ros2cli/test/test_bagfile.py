"""Bag writer, metadata.yaml, info layout and reindex, with synthetic messages (no graph)."""

from __future__ import annotations

from collections import Counter
import os
from pathlib import Path
import shutil
import time

from mcap.reader import make_reader
import pytest
from rosbags.highlevel import AnyReader
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.typesys import Stores, get_typestore
from sbj_ros2cli import bagfile
from sbj_ros2cli.bagfile import BagWriter, Topic
import yaml

STORE = get_typestore(Stores.ROS2_JAZZY)
INFINITE = QosTime(9223372036, 854775807)
RELIABLE = Qos(QosHistory.UNKNOWN, 0, QosReliability.RELIABLE, QosDurability.VOLATILE, INFINITE,
               INFINITE, QosLiveliness.AUTOMATIC, INFINITE, False)
T0 = 1_700_000_000_000_000_000
S = 1_000_000_000


def string_topic(name: str = '/chatter') -> Topic:
    msgdef, _ = STORE.generate_msgdef('std_msgs/msg/String', ros_version=2)
    return Topic(name, 'std_msgs/msg/String', (RELIABLE,),
                 STORE.hash_rihs01('std_msgs/msg/String'), msgdef)


def cdr(text: str) -> bytes:
    return bytes(STORE.serialize_cdr(STORE.types['std_msgs/msg/String'](data=text),
                                     'std_msgs/msg/String'))


def read_all(folder: Path) -> list[tuple[str, int, str]]:
    with AnyReader([folder], default_typestore=STORE) as reader:
        return [(c.topic, t, reader.deserialize(raw, c.msgtype).data)
                for c, t, raw in reader.messages()]


def test_split_by_duration_names_files_like_rosbag2(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / 'bag', max_duration_ns=3 * S)
    writer.open()
    chatter = writer.add_topic(string_topic())
    for i in range(20):  # one message each 0.5 s for 10 s
        writer.write(chatter, T0 + i * S // 2, cdr(f'm{i}'))
    writer.close()
    info = yaml.safe_load((tmp_path / 'bag/metadata.yaml').read_text())[
        'rosbag2_bagfile_information']
    assert info['relative_file_paths'] == [f'bag_{i}.mcap' for i in range(3)]
    assert [f['message_count'] for f in info['files']] == [7, 7, 6]
    assert all(f['duration']['nanoseconds'] <= 3 * S for f in info['files'])
    assert (info['version'], info['storage_identifier'], info['message_count']) == (9, 'mcap', 20)
    assert info['duration']['nanoseconds'] == 19 * S // 2
    assert info['topics_with_message_count'][0]['topic_metadata']['offered_qos_profiles'][0][
        'reliability'] == 'reliable'
    assert [m[2] for m in read_all(tmp_path / 'bag')] == [f'm{i}' for i in range(20)]


def test_split_by_size(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / 'bag', max_bytes=20_000, flush_interval_s=0.0)
    writer.open()
    chatter = writer.add_topic(string_topic())
    for i in range(300):
        writer.write(chatter, T0 + i * 1000, cdr('x' * 200))
        writer.flush_if_due()  # closes a chunk each message, so the file size grows as we go
    writer.close()
    sizes = [(tmp_path / 'bag' / f.path).stat().st_size for f in writer.files]
    assert len(sizes) > 2
    assert len(read_all(tmp_path / 'bag')) == 300


def test_sqlite3_storage(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / 'bag', storage_id='sqlite3')
    writer.open()
    chatter = writer.add_topic(string_topic())
    for i in range(5):
        writer.write(chatter, T0 + i, cdr(str(i)))
    writer.close()
    assert (tmp_path / 'bag/bag_0.db3').is_file()
    assert [m[2] for m in read_all(tmp_path / 'bag')] == ['0', '1', '2', '3', '4']


def test_info_layout(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv('TZ', 'UTC')
    time.tzset()
    try:
        topics = [(string_topic('/b'), 3), (string_topic('/a'), 2),
                  (Topic('/srv/_service_event', 'std_srvs/srv/Empty_Event'), 4)]
        files = [bagfile.FileStats('x_0.mcap', T0, T0 + S + 5, 5),
                 bagfile.FileStats('x_1.mcap', T0 + 2 * S, T0 + 3 * S + 5, 4)]
        text = bagfile.info_text(bagfile.metadata_dict('mcap', files, topics), 1536)
    finally:
        monkeypatch.delenv('TZ')
        time.tzset()
    assert text.split('\n') == [
        '',
        'Files:             x_0.mcap',
        '                   x_1.mcap',
        'Bag size:          1.5 KiB',
        'Storage id:        mcap',
        f'ROS Distro:        {os.environ.get("ROS_DISTRO") or "jazzy"}',
        'Duration:          3.000000005s',
        'Start:             Nov 14 2023 22:13:20.000000000 (1700000000.000000000)',
        'End:               Nov 14 2023 22:13:23.000000005 (1700000003.000000005)',
        'Messages:          5',
        'Topic information: Topic: /a | Type: std_msgs/msg/String | Count: 2 | '
        'Serialization Format: cdr',
        '                   Topic: /b | Type: std_msgs/msg/String | Count: 3 | '
        'Serialization Format: cdr',
        'Service:           1',
        'Service information: Service: /srv | Type: std_srvs/srv/Empty | Event Count: 4 | '
        'Serialization Format: cdr',
    ]
    assert bagfile.size_text(512) == '512 B'
    assert bagfile.size_text(3 * 2**20) == '3.0 MiB'


def _crashed_copy(tmp_path: Path, storage_id: str, cut: int | None) -> tuple[Path, int]:
    """Record 100 messages, flush, record 50 more; copy the folder as a crash would leave it."""
    writer = BagWriter(tmp_path / 'bag', storage_id=storage_id, flush_interval_s=0.0)
    writer.open()
    chatter = writer.add_topic(string_topic())
    for i in range(100):
        writer.write(chatter, T0 + i * 1000, cdr(f'm{i}'))
    writer.flush_if_due()
    storage_file = tmp_path / 'bag' / writer.files[0].path
    flushed_size = storage_file.stat().st_size
    for i in range(100, 150):
        writer.write(chatter, T0 + i * 1000, cdr(f'm{i}'))
    if cut is not None:
        writer.flush_if_due()  # the second chunk reaches the file, then is cut below
    crashed = tmp_path / 'crashed'
    shutil.copytree(tmp_path / 'bag', crashed)
    if cut is not None:
        with (crashed / storage_file.name).open('r+b') as stream:
            stream.truncate(flushed_size + cut)
    writer.close()
    return crashed, flushed_size


@pytest.mark.parametrize('cut', [None, 1, 500])
def test_reindex_mcap_cut_off_anywhere(tmp_path: Path, cut: int | None) -> None:
    crashed, _ = _crashed_copy(tmp_path, 'mcap', cut)
    assert not (crashed / 'metadata.yaml').exists()
    metadata = bagfile.reindex(crashed)
    info = metadata['rosbag2_bagfile_information']
    assert info['message_count'] == 100
    assert info['relative_file_paths'] == ['bag_0.mcap']
    topic = info['topics_with_message_count'][0]
    assert topic['topic_metadata']['type_description_hash'] == STORE.hash_rihs01(
        'std_msgs/msg/String')
    assert topic['topic_metadata']['offered_qos_profiles'][0]['reliability'] == 'reliable'
    assert [m[2] for m in read_all(crashed)] == [f'm{i}' for i in range(100)]
    with (crashed / 'bag_0.mcap').open('rb') as stream:
        assert make_reader(stream).get_summary().statistics.message_count == 100


def test_reindex_sqlite3_keeps_committed_messages(tmp_path: Path) -> None:
    crashed, _ = _crashed_copy(tmp_path, 'sqlite3', None)
    info = bagfile.reindex(crashed)['rosbag2_bagfile_information']
    assert (info['storage_identifier'], info['message_count']) == ('sqlite3', 100)
    assert len(read_all(crashed)) == 100


def test_reindex_of_an_intact_bag_reproduces_its_metadata(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / 'bag', max_duration_ns=S)
    writer.open()
    a, b = writer.add_topic(string_topic('/a')), writer.add_topic(string_topic('/b'))
    for i in range(30):
        writer.write(a if i % 3 else b, T0 + i * S // 10, cdr(str(i)))
    writer.close()
    original = yaml.safe_load((tmp_path / 'bag/metadata.yaml').read_text())
    (tmp_path / 'bag/metadata.yaml').unlink()
    assert bagfile.reindex(tmp_path / 'bag') == original
    assert Counter(m[0] for m in read_all(tmp_path / 'bag')) == {'/a': 20, '/b': 10}


def test_chunks_carry_their_crc_so_a_garbled_byte_is_refused(tmp_path: Path) -> None:
    from mcap.stream_reader import StreamReader
    from rosbags.rosbag2.errors import ReaderError

    writer = BagWriter(tmp_path / 'bag', flush_interval_s=0.0)
    writer.open()
    chatter = writer.add_topic(string_topic())
    for i in range(200):
        writer.write(chatter, T0 + i * 1000, cdr(f'message number {i}'))
        if i % 50 == 49:
            writer.flush_if_due()
    writer.close()
    path = tmp_path / 'bag' / writer.files[0].path
    with path.open('rb') as stream:
        chunks = [r for r in StreamReader(stream, emit_chunks=True, validate_crcs=True).records
                  if type(r).__name__ == 'Chunk']
    assert len(chunks) >= 4 and all(c.uncompressed_crc != 0 for c in chunks)
    assert len(read_all(tmp_path / 'bag')) == 200
    data = bytearray(path.read_bytes())
    where = data.find(b'message number 123')
    data[where + 15] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(ReaderError, match='Chunk checksum mismatch'):
        read_all(tmp_path / 'bag')
