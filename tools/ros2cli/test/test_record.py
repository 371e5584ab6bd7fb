"""ros2 bag record at 1 kHz + 100 Hz: counts, readers, info, split, SIGKILL then reindex.

One 10 s load serves all assertions: three recorders run side by side on it, one plain, one
split every 3 s recording everything (-a), and one killed with SIGKILL after about 5 s.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
import json
from pathlib import Path
import re
import signal
import subprocess
import sys

from mcap.reader import make_reader
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
import yaml

PUBLISHER = Path(__file__).resolve().parents[1] / 'benchmarks' / 'load_publisher.py'
TOPICS = {'/sbj/joint_states': 'js', '/sbj/markers': 'markers'}
STORE = get_typestore(Stores.ROS2_JAZZY)
DURATION_S = 10
KILL_AFTER_JS = 5000
Ros2 = Callable[..., subprocess.CompletedProcess[str]]


@dataclass
class Recording:
    """What the load published and where the bags are."""

    root: Path
    published: dict[str, int] = field(default_factory=dict)
    published_at_kill: dict[str, int] = field(default_factory=dict)
    returncodes: dict[str, int] = field(default_factory=dict)
    logs: dict[str, str] = field(default_factory=dict)


def counts(folder: Path) -> Counter[str]:
    """Count the messages per topic by reading the whole bag with AnyReader."""
    with AnyReader([folder], default_typestore=STORE) as reader:
        return Counter(c.topic for c, _, _ in reader.messages())


@pytest.fixture(scope='module')
def recording(tmp_path_factory: pytest.TempPathFactory, ros2_command: str) -> Iterator[Recording]:
    """Run the load once with three recorders."""
    result = Recording(tmp_path_factory.mktemp('record'))
    commands = {
        'plain': ['-o', str(result.root / 'plain'), *TOPICS],
        'split': ['-o', str(result.root / 'split'), '-a', '-d', '3'],
        'killed': ['-o', str(result.root / 'killed'), *TOPICS],
    }
    recorders = {
        name: subprocess.Popen([ros2_command, 'bag', 'record', *args], stderr=subprocess.PIPE,
                               text=True)
        for name, args in commands.items()}
    publisher = subprocess.Popen(
        [sys.executable, str(PUBLISHER), '--duration', str(DURATION_S), '--wait-subscribers',
         str(len(recorders))], stdout=subprocess.PIPE, text=True)
    try:
        assert publisher.stdout is not None
        for line in publisher.stdout:
            event = json.loads(line)
            assert event['event'] != 'timeout', f'the recorders did not subscribe: {event}'
            if (event['event'] == 'progress' and event['js'] >= KILL_AFTER_JS
                    and not result.published_at_kill):
                recorders['killed'].send_signal(signal.SIGKILL)
                result.published_at_kill = {'js': event['js'], 'markers': event['markers']}
            if event['event'] == 'done':
                result.published = {'js': event['js'], 'markers': event['markers']}
        assert publisher.wait(timeout=30) == 0
        for name in ('plain', 'split'):
            recorders[name].send_signal(signal.SIGINT)
    finally:
        publisher.kill()
        for name, recorder in recorders.items():
            if recorder.poll() is None and name == 'killed':
                recorder.kill()
            _, result.logs[name] = recorder.communicate(timeout=30)
            result.returncodes[name] = recorder.returncode
    yield result


def test_sigint_closes_the_bag_with_exit_0(recording: Recording) -> None:
    assert recording.returncodes['plain'] == 0, recording.logs['plain']
    assert recording.returncodes['split'] == 0, recording.logs['split']
    assert "Subscribed to topic '/sbj/joint_states'" in recording.logs['plain']
    assert (recording.root / 'plain/metadata.yaml').is_file()


def test_counts_within_half_a_percent(recording: Recording) -> None:
    recorded = counts(recording.root / 'plain')
    for topic, key in TOPICS.items():
        sent = recording.published[key]
        assert sent >= (10_000 if key == 'js' else 1000) * DURATION_S // 10
        assert sent * 0.995 <= recorded[topic] <= sent, (topic, sent, recorded[topic])


def test_metadata_has_the_publishers_qos_and_type_hashes(recording: Recording) -> None:
    info = yaml.safe_load((recording.root / 'plain/metadata.yaml').read_text())[
        'rosbag2_bagfile_information']
    assert (info['version'], info['storage_identifier']) == (9, 'mcap')
    assert info['relative_file_paths'] == ['plain_0.mcap']
    topics = {t['topic_metadata']['name']: t['topic_metadata']
              for t in info['topics_with_message_count']}
    joint_states, markers = topics['/sbj/joint_states'], topics['/sbj/markers']
    assert joint_states['offered_qos_profiles'][0]['reliability'] == 'best_effort'
    assert markers['offered_qos_profiles'][0]['reliability'] == 'reliable'
    assert set(joint_states['offered_qos_profiles'][0]) == {
        'history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan', 'liveliness',
        'liveliness_lease_duration', 'avoid_ros_namespace_conventions'}
    assert joint_states['type_description_hash'] == STORE.hash_rihs01('sensor_msgs/msg/JointState')
    assert markers['type_description_hash'].startswith('RIHS01_')


def test_mcap_library_reads_the_bag(recording: Recording) -> None:
    with (recording.root / 'plain/plain_0.mcap').open('rb') as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        by_topic = {channel.topic: summary.statistics.channel_message_counts[cid]
                    for cid, channel in summary.channels.items()}
        assert by_topic == dict(counts(recording.root / 'plain'))
        schema = next(iter(summary.schemas.values()))
        assert schema.encoding == 'ros2msg'
        assert sum(1 for _ in reader.iter_messages()) == sum(by_topic.values())


def test_messages_deserialize(recording: Recording) -> None:
    with AnyReader([recording.root / 'plain'], default_typestore=STORE) as reader:
        connections = [c for c in reader.connections if c.topic == '/sbj/joint_states']
        positions = [reader.deserialize(raw, c.msgtype).position[0]
                     for c, _, raw in reader.messages(connections)]
    assert positions == sorted(positions)


def test_info_layout(recording: Recording, ros2: Ros2) -> None:
    result = ros2('bag', 'info', str(recording.root / 'plain'))
    assert result.returncode == 0, result.stderr
    lines = result.stdout.split('\n')
    recorded = counts(recording.root / 'plain')
    patterns = [
        '', r'Files:             plain_0\.mcap', r'Bag size:          \d+\.\d MiB',
        r'Storage id:        mcap', r'ROS Distro:        \w+', r'Duration:          \d+\.\d{9}s',
        r'Start:             \w{3} [ \d]\d \d{4} \d\d:\d\d:\d\d\.\d{9} \(\d+\.\d{9}\)',
        r'End:               \w{3} [ \d]\d \d{4} \d\d:\d\d:\d\d\.\d{9} \(\d+\.\d{9}\)',
        *map(re.escape, [
            f'Messages:          {sum(recorded.values())}',
            'Topic information: Topic: /sbj/joint_states | Type: sensor_msgs/msg/JointState | '
            f'Count: {recorded["/sbj/joint_states"]} | Serialization Format: cdr',
            '                   Topic: /sbj/markers | Type: visualization_msgs/msg/MarkerArray | '
            f'Count: {recorded["/sbj/markers"]} | Serialization Format: cdr',
            'Service:           0', 'Service information: ', ''])]
    assert len(lines) == len(patterns), result.stdout
    for line, pattern in zip(lines, patterns, strict=True):
        assert re.fullmatch(pattern, line), (line, pattern)


def test_split_by_duration(recording: Recording) -> None:
    info = yaml.safe_load((recording.root / 'split/metadata.yaml').read_text())[
        'rosbag2_bagfile_information']
    names = info['relative_file_paths']
    assert names == [f'split_{i}.mcap' for i in range(len(names))]
    assert len(names) >= 3
    assert all(f['duration']['nanoseconds'] <= 3.1e9 for f in info['files'])
    recorded = counts(recording.root / 'split')
    for topic, key in TOPICS.items():
        sent = recording.published[key]
        assert sent * 0.995 <= recorded[topic] <= sent, (topic, sent, recorded[topic])
    assert '/rosout' in recorded or '/rosout' in {
        t['topic_metadata']['name'] for t in info['topics_with_message_count']}


def test_sigkill_loses_at_most_a_second_and_reindex_recovers(recording: Recording,
                                                            ros2: Ros2) -> None:
    folder = recording.root / 'killed'
    assert recording.returncodes['killed'] == -signal.SIGKILL
    assert not (folder / 'metadata.yaml').exists()
    result = ros2('bag', 'reindex', str(folder))
    assert result.returncode == 0, result.stderr
    recorded = counts(folder)
    at_kill = recording.published_at_kill
    # Published when the kill was sent (the progress line is read a little later, hence +300).
    assert at_kill['js'] - 1000 <= recorded['/sbj/joint_states'] <= at_kill['js'] + 300
    assert at_kill['markers'] - 100 <= recorded['/sbj/markers'] <= at_kill['markers'] + 30


def test_existing_output_folder_is_refused(tmp_path: Path, ros2: Ros2) -> None:
    (tmp_path / 'out').mkdir()
    result = ros2('bag', 'record', '-o', str(tmp_path / 'out'), '/x')
    assert (result.returncode, result.stderr) == (
        1, f"[ERROR] [ros2bag]: Output folder '{tmp_path / 'out'}' already exists.\n")


def test_sigterm_also_closes_the_bag(tmp_path: Path, ros2_command: str) -> None:
    out = tmp_path / 'term'
    recorder = subprocess.Popen([ros2_command, 'bag', 'record', '-o', str(out), '-s', 'sqlite3',
                                 '/nobody/publishes/this'], stderr=subprocess.PIPE, text=True)
    assert recorder.stderr is not None
    for line in recorder.stderr:
        if 'Recording...' in line:
            break
    recorder.send_signal(signal.SIGTERM)
    _, log = recorder.communicate(timeout=30)
    assert recorder.returncode == 0, log
    info = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert (info['storage_identifier'], info['relative_file_paths'], info['message_count']) == (
        'sqlite3', ['term_0.db3'], 0)
