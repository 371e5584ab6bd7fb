"""ros2 bag play: the pure schedule and QoS rules, then playback over DDS.

Over DDS: a bag recorded from a 200 Hz + 20 Hz publisher is played while `ros2 bag record`
records it again (bytes, order and timing compared, at rate 1 and 2); synthetic bags with known
timing check --start-offset, --topics, --loop, --clock, the QoS offered and the errors.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
import signal
import subprocess
import threading
import time
from typing import Any

import numpy as np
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
from sbj_ros2cli import play
from sbj_ros2cli.bagfile import BagWriter, Topic
from sbj_ros2cli.play import (
    ClockTicker,
    OverridesError,
    Timeline,
    parse_qos_overrides,
    playback_qos,
    select_topics,
    wait_until,
)

STORE = get_typestore(Stores.ROS2_JAZZY)
INFINITE = QosTime(9223372036, 854775807)
S = 1_000_000_000
MS = 1_000_000
T0 = 1_700_000_000_000_000_000
Ros2 = Callable[..., subprocess.CompletedProcess[str]]


def offer(reliability: QosReliability, durability: QosDurability = QosDurability.VOLATILE,
          deadline: QosTime = INFINITE) -> Qos:
    """Return a profile as the recorder stores a publisher's offer."""
    return Qos(QosHistory.UNKNOWN, 0, reliability, durability, deadline, INFINITE,
               QosLiveliness.AUTOMATIC, INFINITE, False)


RELIABLE = offer(QosReliability.RELIABLE)
BEST_EFFORT = offer(QosReliability.BEST_EFFORT)


# ---- pure: selection, QoS, schedule ---------------------------------------------------------

def test_select_topics_as_rosbag2_filters() -> None:
    bag = ['/a', '/b', '/clock']
    assert select_topics(bag).played == ('/a', '/b', '/clock')
    chosen = select_topics(bag, ['b', '/nope', '/a'], ['/clock'])
    assert (chosen.played, chosen.unknown) == (('/a', '/b'), ('/nope',))
    assert select_topics(bag, (), ['/clock', 'a']).played == ('/b',)


def test_playback_qos_follows_the_recorded_offers() -> None:
    qos, warning = playback_qos('/js', [BEST_EFFORT, BEST_EFFORT])
    assert warning is None
    assert (qos.history, qos.depth, qos.reliability, qos.durability) == (
        QosHistory.KEEP_LAST, 10, QosReliability.BEST_EFFORT, QosDurability.VOLATILE)
    latched, _ = playback_qos('/s', [offer(QosReliability.RELIABLE,
                                           QosDurability.TRANSIENT_LOCAL)])
    assert latched.durability == QosDurability.TRANSIENT_LOCAL
    # A topic recorded from a reliable and a best-effort publisher: rosbag2's default offer.
    mixed, warning = playback_qos('/m', [RELIABLE, BEST_EFFORT])
    assert mixed == play.DEFAULT_QOS and warning is not None and '/m' in warning
    assert playback_qos('/none', []) == (play.DEFAULT_QOS, None)
    # Foxy's Fast DDS "infinite" deadline is read as infinite, as rosbag2 does.
    foxy, _ = playback_qos('/f', [offer(QosReliability.RELIABLE,
                                        deadline=QosTime(0x7FFFFFFF, 0xFFFFFFFF))])
    assert foxy.deadline == INFINITE


def test_priority_is_asked_only_when_given_and_refused_with_the_reason() -> None:
    assert play.use_priority(0) is None
    assert '1 to 99' in str(play.use_priority(100))
    import os

    if os.geteuid() != 0:  # the warning when the system refuses; as root it is granted
        assert 'not permitted here' in str(play.use_priority(10))


def test_qos_overrides_file() -> None:
    overrides = parse_qos_overrides(
        '/b: {reliability: best_effort, depth: 3}\n'
        'c:\n  history: keep_all\n  durability: transient_local\n'
        '  deadline: {sec: 1, nsec: 500}\n')
    assert (overrides['/b'].reliability, overrides['/b'].depth) == (
        QosReliability.BEST_EFFORT, 3)
    # Policies not given take rclpy's defaults (reliable), as rosbag2's override does.
    assert overrides['/c'].reliability == QosReliability.RELIABLE
    assert (overrides['/c'].history, overrides['/c'].durability, overrides['/c'].deadline) == (
        QosHistory.KEEP_ALL, QosDurability.TRANSIENT_LOCAL, QosTime(1, 500))
    assert parse_qos_overrides('') == {}


@pytest.mark.parametrize(('text', 'message'), [
    ('/a: {reliability: sometimes, depth: 1}', "unknown reliability 'sometimes'; choose one of"),
    ('/a: {depth: 1, speed: 3}', 'unexpected key `speed` for QoS profile'),
    ('/a: {depth: -1}', 'depth must be an integer >= 0'),
    ('/a: {reliability: reliable}', 'history and/or depth settings are required'),
    ('/a: {history: keep_last}', 'history set to keep_last without a depth setting'),
    ('/a: {depth: 1, deadline: {sec: 1}}', 'must include both seconds (sec) and nanoseconds'),
    ('/a: {depth: 1, lifespan: {sec: -2, nsec: 0}}', 'may not be a negative value'),
    ('- /a', 'expected a mapping of topic names to QoS profiles'),
    ('/a: [1, 2', 'not valid YAML'),
])
def test_bad_qos_overrides_are_refused(text: str, message: str) -> None:
    with pytest.raises(OverridesError, match=None) as caught:
        parse_qos_overrides(text)
    assert message in str(caught.value)


def test_timeline_scales_and_offsets() -> None:
    start = play.start_time_ns(T0, 0.5)
    assert start == T0 + S // 2
    timeline = Timeline(start, origin_ns=1000 * S, rate=2.0)
    assert timeline.due_ns(start) == 1000 * S
    assert timeline.due_ns(start + 3 * S) == 1000 * S + 3 * S // 2
    assert timeline.bag_time_ns(1000 * S + S) == start + 2 * S
    assert timeline.bag_time_ns(999 * S) == start  # held at the start before the pass


def test_clock_ticks_at_the_rate_and_skip_when_late() -> None:
    ticker = ClockTicker(40.0, first_ns=0)
    assert ticker.period_ns == 25 * MS
    ticker.advance(now_ns=1 * MS)
    assert ticker.next_ns == 25 * MS
    ticker.advance(now_ns=101 * MS)  # fell behind by four ticks: no burst, the next after now
    assert ticker.next_ns == 125 * MS
    with pytest.raises(ValueError, match='positive'):
        ClockTicker(0.0, 0)


def test_wait_until_meets_the_deadline_and_stops_at_once() -> None:
    stop = threading.Event()
    lateness = []
    for _ in range(50):
        deadline = time.monotonic_ns() + 2 * MS
        assert wait_until(deadline, stop)
        lateness.append(time.monotonic_ns() - deadline)
    # Never early. How late is the scheduler's business (a loaded machine preempts a normal
    # thread for milliseconds): the player's timing is measured under --priority in
    # test_record_play_record_again, the spin at the end by the fake-clock test below.
    assert min(lateness) >= 0
    print(f'wait_until lateness: median {np.median(lateness) / 1e3:.0f} us, '
          f'max {max(lateness) / 1e3:.0f} us')
    threading.Timer(0.05, stop.set).start()
    started = time.monotonic()
    assert not wait_until(time.monotonic_ns() + 10 * S, stop)
    assert time.monotonic() - started < 1.0


def test_wait_until_with_a_fake_clock_spins_only_at_the_end() -> None:
    now = [0]
    slept: list[float] = []

    class FakeEvent(threading.Event):
        def wait(self, timeout: float | None = None) -> bool:
            assert timeout is not None
            slept.append(timeout)
            now[0] += round(timeout * S)
            return False

    def clock() -> int:
        now[0] += 100_000  # each look at the clock costs 0.1 ms
        return now[0]

    assert wait_until(50 * MS, FakeEvent(), clock)
    assert len(slept) == 1 and slept[0] == pytest.approx(0.049 - 0.0001)
    assert 50 * MS <= now[0] <= 50 * MS + 100_000


# ---- bags -----------------------------------------------------------------------------------

def _topic(name: str, msgtype: str, *offers: Qos) -> Topic:
    msgdef, _ = STORE.generate_msgdef(msgtype, ros_version=2)
    return Topic(name, msgtype, offers, STORE.hash_rihs01(msgtype), msgdef)


def string_cdr(text: str) -> bytes:
    return bytes(STORE.serialize_cdr(STORE.types['std_msgs/msg/String'](data=text),
                                     'std_msgs/msg/String'))


def write_synthetic(folder: Path, storage: str = 'mcap', mixed: bool = False) -> None:
    """Write /a at 100 Hz for 1 s (best effort) and /b at 10 Hz (reliable), known times."""
    writer = BagWriter(folder, storage)
    writer.open()
    a = writer.add_topic(_topic('/a', 'std_msgs/msg/String', BEST_EFFORT))
    b = writer.add_topic(_topic('/b', 'std_msgs/msg/String', RELIABLE))
    m = writer.add_topic(_topic('/m', 'std_msgs/msg/String', RELIABLE, BEST_EFFORT)) \
        if mixed else None
    for i in range(100):
        writer.write(a, T0 + i * 10 * MS, string_cdr(f'a{i}'))
        if i % 10 == 5:
            writer.write(b, T0 + i * 10 * MS, string_cdr(f'b{i // 10}'))
        if m is not None and i % 50 == 0:
            writer.write(m, T0 + i * 10 * MS, string_cdr(f'm{i}'))
    writer.close()


def read_bag(folder: Path) -> dict[str, list[tuple[int, bytes]]]:
    """Return each topic's (timestamp, CDR bytes) in order."""
    out: dict[str, list[tuple[int, bytes]]] = {}
    with AnyReader([folder], default_typestore=STORE) as reader:
        for connection, timestamp, data in reader.messages():
            out.setdefault(connection.topic, []).append((timestamp, bytes(data)))
    return out


@dataclass
class Received:
    """What a test subscriber received: (topic, receive time [ns], message)."""

    messages: list[tuple[str, int, Any]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on(self, topic: str) -> Callable[[Any], None]:
        def keep(msg: Any) -> None:
            with self.lock:
                self.messages.append((topic, time.monotonic_ns(), msg))
        return keep

    def of(self, topic: str) -> list[str]:
        """Return the texts received on a String topic, in order."""
        with self.lock:
            return [m.data for t, _, m in self.messages if t == topic]


@pytest.fixture
def listener(spinning_node: Any) -> Iterator[tuple[Any, Received]]:
    """A node subscribed to /a, /b, /m (best effort: matches any offer) and /clock.

    Typed, not raw: the middleware pads a payload to 4 bytes, which rosbags' serializer (the
    synthetic bags) does not, so the texts are compared here; the DDS-recorded bags below are
    compared byte for byte.
    """
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    node = spinning_node('play_listener')
    received = Received()
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
    for topic in ('/a', '/b', '/m'):
        node.node.create_subscription(String, topic, received.on(topic), qos)
    node.node.create_subscription(Clock, '/clock', received.on('/clock'), qos)
    node.start()
    yield node, received
    node.stop()


def wait_for(condition: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f'timed out after {timeout_s} s waiting for {what}'
        time.sleep(0.02)


def expected(bag: Path, topic: str, start_offset_s: float = 0.0) -> list[str]:
    """Return the texts of a topic in a synthetic bag from start_offset_s on."""
    first = min(t for msgs in read_bag(bag).values() for t, _ in msgs)
    return [STORE.deserialize_cdr(d, 'std_msgs/msg/String').data
            for t, d in read_bag(bag).get(topic, []) if t >= first + start_offset_s * S]


# The listener is up before the player starts; --delay gives discovery time to match the
# player's new publishers with it (usually well under 1 s; once, in about 30 runs, 4 s was not
# enough on this 2-core machine, so 6 s).
DELAY = '6'


def test_plays_every_message_in_order(tmp_path: Path, ros2: Ros2,
                                      listener: tuple[Any, Received]) -> None:
    bag = tmp_path / 'bag'
    write_synthetic(bag)
    result = ros2('bag', 'play', str(bag), '-d', DELAY, timeout=60)
    assert result.returncode == 0, result.stderr
    for line in ('[rosbag2_player]: Set rate to 1', 'Playback until timestamp: -1',
                 'Sleep 6000000000 ns'):
        assert line in result.stderr
    _, received = listener
    wait_for(lambda: len(received.of('/a')) >= 100, 5.0,
             f'all of /a (got {len(received.of("/a"))}; player log:\n{result.stderr})')
    assert received.of('/a') == expected(bag, '/a')
    assert received.of('/b') == expected(bag, '/b')


def test_start_offset_skips_the_first_seconds(tmp_path: Path, ros2: Ros2,
                                              listener: tuple[Any, Received]) -> None:
    bag = tmp_path / 'bag'
    write_synthetic(bag)
    result = ros2('bag', 'play', str(bag), '-d', DELAY, '--start-offset', '0.5', timeout=60)
    assert result.returncode == 0, result.stderr
    _, received = listener
    wait_for(lambda: len(received.of('/a')) >= 50, 5.0, 'the second half of /a')
    assert received.of('/a') == expected(bag, '/a', 0.5)
    assert [f'a{i}' for i in range(50, 100)] == received.of('/a')
    assert received.of('/b') == [f'b{i}' for i in range(5, 10)]


def test_topics_plays_only_those_and_warns_of_unknown_ones(
        tmp_path: Path, ros2: Ros2, listener: tuple[Any, Received]) -> None:
    bag = tmp_path / 'bag'
    write_synthetic(bag, storage='sqlite3')
    result = ros2('bag', 'play', str(bag), '-d', DELAY, '--topics', 'b', '/not/in/bag',
                  timeout=60)
    assert result.returncode == 0, result.stderr
    assert "Topic '/not/in/bag' is not in the bag; it is not played." in result.stderr
    _, received = listener
    wait_for(lambda: len(received.of('/b')) >= 10, 5.0,
             f'all of /b (got {received.of("/b")}; player log:\n{result.stderr})')
    assert received.of('/b') == expected(bag, '/b')
    assert received.of('/a') == []


def test_loop_repeats_until_sigint(tmp_path: Path, ros2_command: str,
                                   listener: tuple[Any, Received]) -> None:
    bag = tmp_path / 'bag'
    write_synthetic(bag)
    player = subprocess.Popen([ros2_command, 'bag', 'play', str(bag), '-d', DELAY, '--loop',
                               '-r', '4'], stderr=subprocess.PIPE, text=True)
    _, received = listener
    try:
        # 0.25 s a pass at rate 4 (plus the delay before each): wait for a third pass.
        wait_for(lambda: len(received.of('/a')) >= 250, 40.0, 'three passes of /a')
    finally:
        player.send_signal(signal.SIGINT)
        _, log = player.communicate(timeout=20)
    assert player.returncode == 0, log
    assert 'Stopping playback.' in log and 'Traceback' not in log
    one_pass = expected(bag, '/a')
    got = received.of('/a')
    assert got[:200] == one_pass + one_pass
    assert log.count('Sleep 6000000000 ns') >= 3  # the delay comes before each pass


def test_clock_publishes_bag_time(tmp_path: Path, ros2: Ros2,
                                  listener: tuple[Any, Received]) -> None:
    from rosgraph_msgs.msg import Clock

    bag = tmp_path / 'bag'
    write_synthetic(bag)
    result = ros2('bag', 'play', str(bag), '-d', DELAY, '--clock', '-r', '0.5', timeout=60)
    assert result.returncode == 0, result.stderr
    _, received = listener
    with received.lock:
        ticks = [(t, m) for topic, t, m in received.messages if topic == '/clock']
        first_a = next(t for topic, t, _ in received.messages if topic == '/a')
    assert all(isinstance(m, Clock) for _, m in ticks)
    clock = np.array([m.clock.sec * S + m.clock.nanosec for _, m in ticks], dtype=np.int64)
    wall = np.array([t for t, _ in ticks], dtype=np.int64)
    # During the delay the clock holds at the bag's start; it starts moving with the messages.
    assert np.all(clock[wall < first_a - 50 * MS] == T0)
    moving = (wall > first_a) & (clock > T0)
    assert moving.sum() >= 60  # 2 s of playback at 40 Hz
    assert np.all(np.diff(clock) >= 0)
    slope = np.polyfit((wall[moving] - wall[moving][0]) / S, (clock[moving] - T0) / S, 1)[0]
    assert slope == pytest.approx(0.5, abs=0.01)  # bag time runs at --rate
    assert clock.max() <= T0 + S
    periods = np.diff(wall[moving]) / MS
    assert np.median(periods) == pytest.approx(25.0, abs=2.0)  # 40 Hz, the default


def test_offers_the_recorded_qos_and_the_overrides(tmp_path: Path, ros2_command: str,
                                                   listener: tuple[Any, Received]) -> None:
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    bag = tmp_path / 'bag'
    write_synthetic(bag, mixed=True)
    overrides = tmp_path / 'qos.yaml'
    overrides.write_text('/b:\n  reliability: best_effort\n  durability: transient_local\n'
                         '  depth: 3\n')
    player = subprocess.Popen([ros2_command, 'bag', 'play', str(bag), '-d', '60',
                               '--qos-profile-overrides-path', str(overrides)],
                              stderr=subprocess.PIPE, text=True)
    node, _ = listener
    offered: dict[str, Any] = {}

    def all_offered() -> bool:
        for topic in ('/a', '/b', '/m'):
            infos = node.node.get_publishers_info_by_topic(topic)
            if infos:
                offered[topic] = infos[0].qos_profile
        return len(offered) == 3

    try:
        wait_for(all_offered, 20.0, 'the player to offer /a, /b and /m')
    finally:
        player.send_signal(signal.SIGINT)  # during the delay
        _, log = player.communicate(timeout=20)
    assert player.returncode == 0, log
    assert 'Traceback' not in log and 'Stopping playback.' in log
    assert offered['/a'].reliability == ReliabilityPolicy.BEST_EFFORT
    assert (offered['/b'].reliability, offered['/b'].durability) == (
        ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.TRANSIENT_LOCAL)
    assert 'Overriding QoS profile for topic /b' in log
    # Mixed offers: rosbag2's default offer (reliable, volatile), with its warning.
    assert (offered['/m'].reliability, offered['/m'].durability) == (
        ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
    assert 'Not all original publishers on topic /m offered the same QoS profiles' in log


def test_errors(tmp_path: Path, ros2: Ros2) -> None:
    missing = ros2('bag', 'play', str(tmp_path / 'nothing'))
    assert missing.returncode == 2
    assert f"Bag path '{tmp_path / 'nothing'}' does not exist!" in missing.stderr
    (tmp_path / 'junk').mkdir()
    (tmp_path / 'junk' / 'metadata.yaml').write_text('rosbag2_bagfile_information: [1]\n')
    junk = ros2('bag', 'play', str(tmp_path / 'junk'))
    assert junk.returncode == 1
    assert junk.stderr.startswith(f"[ERROR] [ros2bag]: Could not open bag '{tmp_path / 'junk'}'")
    (tmp_path / 'crashed').mkdir()
    (tmp_path / 'crashed' / 'crashed_0.mcap').write_bytes(b'\x89MCAP0\r\n')
    crashed = ros2('bag', 'play', str(tmp_path / 'crashed'))
    assert crashed.returncode == 1 and 'ros2 bag reindex' in crashed.stderr, crashed.stderr
    bag = tmp_path / 'bag'
    write_synthetic(bag)
    wrong_storage = ros2('bag', 'play', str(bag), '-s', 'sqlite3')
    assert (wrong_storage.returncode, wrong_storage.stderr) == (
        1, f"[ERROR] [ros2bag]: The bag '{bag}' is stored as 'mcap', not 'sqlite3' (leave out "
           '-s to detect it)\n')
    (tmp_path / 'qos.yaml').write_text('/a: {reliability: maybe, depth: 1}\n')
    bad = ros2('bag', 'play', str(bag), '--qos-profile-overrides-path',
               str(tmp_path / 'qos.yaml'))
    assert (bad.returncode, bad.stderr) == (
        1, f'[ERROR] [ros2bag]: QoS profile overrides file {tmp_path / "qos.yaml"}: /a: '
           "unknown reliability 'maybe'; choose one of system_default, reliable, best_effort, "
           'unknown, best_available\n')
    absent = ros2('bag', 'play', str(bag), '--qos-profile-overrides-path', str(tmp_path / 'x'))
    assert absent.returncode == 1 and 'No such file or directory' in absent.stderr
    rate = ros2('bag', 'play', str(bag), '-r', '0')
    assert rate.returncode == 2 and '0 is not in the valid range (> 0.0)' in rate.stderr


# ---- record -> play -> record again ---------------------------------------------------------

JS_HZ, STATUS_HZ, DURATION_S = 200, 20, 2.0


@dataclass
class Recorder:
    """A `ros2 bag record` process and the topics it has subscribed to so far."""

    proc: subprocess.Popen[str]
    log: list[str] = field(default_factory=list)

    @classmethod
    def start(cls, ros2_command: str, out: Path, *topics: str) -> Recorder:
        proc = subprocess.Popen([ros2_command, 'bag', 'record', '-o', str(out), *topics],
                                stderr=subprocess.PIPE, text=True)
        recorder = cls(proc)
        threading.Thread(target=recorder._read, daemon=True).start()
        return recorder

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.log.append(line)

    def subscribed(self, topic: str) -> bool:
        return any(f"Subscribed to topic '{topic}'" in line for line in list(self.log))

    def stop(self) -> str:
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(timeout=30)
        assert self.proc.returncode == 0, ''.join(self.log)
        return ''.join(self.log)


@pytest.fixture(scope='module')
def recorded(tmp_path_factory: pytest.TempPathFactory, ros2_command: str,
             spinning_node: Any) -> Path:
    """Record 2 s of 200 Hz JointState (best effort) and 20 Hz String (reliable) from DDS."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    out = tmp_path_factory.mktemp('play') / 'first'
    recorder = Recorder.start(ros2_command, out, '/js', '/status')
    node = spinning_node('play_source').start()
    js = node.node.create_publisher(JointState, '/js', qos_profile_sensor_data)
    status = node.node.create_publisher(
        String, '/status', QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    try:
        wait_for(lambda: recorder.subscribed('/js') and recorder.subscribed('/status')
                 and js.get_subscription_count() and status.get_subscription_count(),
                 20.0, 'the recorder to subscribe')
        start = time.monotonic_ns()
        for i in range(int(DURATION_S * JS_HZ)):
            due = start + i * S // JS_HZ
            wait_until(due, threading.Event())
            js.publish(JointState(name=['pendulum_joint'], position=[i * 1e-3]))
            if i % (JS_HZ // STATUS_HZ) == 3:
                status.publish(String(data=f'status {i}'))
        from rclpy.duration import Duration

        assert status.wait_for_all_acked(Duration(seconds=5))
    finally:
        node.stop()
        recorder.stop()
    return out


def publish_times(folder: Path) -> dict[str, list[tuple[int, bytes]]]:
    """Return each topic's (publish time, CDR bytes) of an MCAP bag, in order.

    The recorder stores the publisher's send time as the record's publish_time (as rosbag2
    does) and the receive time as its log time.
    """
    from mcap.reader import make_reader

    out: dict[str, list[tuple[int, bytes]]] = {}
    for path in sorted(folder.glob('*.mcap')):
        with path.open('rb') as stream:
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=True):
                out.setdefault(channel.topic, []).append((message.publish_time, message.data))
    return out


def replay(first: Path, ros2_command: str, out: Path, rate: float) -> dict[str, list[tuple[
        int, bytes]]]:
    """Play the first bag at rate while a fresh recorder records it; return the second bag.

    /js was recorded best effort; it is played reliable with a deep history (the overrides
    file), so that the second recorder, which then subscribes reliable, loses no message when
    its process is starved on a loaded machine (best effort would drop them by design). The
    player runs with SCHED_FIFO priority (the tests run as root in CI; elsewhere it warns):
    on 2 loaded cores a normal thread is preempted for milliseconds at a time.
    """
    overrides = out.parent / f'{out.name}_qos.yaml'
    overrides.write_text('/js: {reliability: reliable, history: keep_last, depth: 1000}\n')
    recorder = Recorder.start(ros2_command, out, '/js', '/status')
    try:
        player = subprocess.run(
            [ros2_command, 'bag', 'play', str(first), '-r', f'{rate:g}', '-d', '6',
             '--wait-for-all-acked', '5000', '--qos-profile-overrides-path', str(overrides),
             '--priority', '20'],
            capture_output=True, text=True, timeout=60)
        assert player.returncode == 0, player.stderr
        assert recorder.subscribed('/js') and recorder.subscribed('/status'), (
            'the recorder had not subscribed by the end of playback:\n' + ''.join(recorder.log))
    finally:
        recorder.stop()
    return read_bag(out)


def timing_errors_ms(first: dict[str, list[tuple[int, bytes]]],
                     second: dict[str, list[tuple[int, bytes]]], rate: float) -> np.ndarray:
    """Return |gap in the second bag - gap in the first / rate| between consecutive messages.

    The messages of all topics in the first bag's order; each paired with the same message
    (same topic, same index) of the second.
    """
    pairs = sorted((t1, second[topic][i][0])
                   for topic, msgs in first.items() for i, (t1, _) in enumerate(msgs))
    t1, t2 = (np.array(x, dtype=np.int64) for x in zip(*pairs, strict=True))
    return np.abs(np.diff(t2) - np.diff(t1) / rate) / MS


@pytest.mark.parametrize('rate', [1.0, 2.0])
def test_record_play_record_again(recorded: Path, ros2_command: str, tmp_path: Path,
                                  rate: float) -> None:
    first = read_bag(recorded)
    assert len(first['/js']) >= 0.99 * DURATION_S * JS_HZ
    assert len(first['/status']) == DURATION_S * STATUS_HZ
    second = replay(recorded, ros2_command, tmp_path / 'second', rate)
    assert set(second) == {'/js', '/status'}
    for topic in first:
        assert [d for _, d in second[topic]] == [d for _, d in first[topic]], topic
    # The player's timing: the second bag's publish times (when the player sent each message)
    # against the first bag's receive times. Also printed: the second bag's receive times,
    # which add the recording process's own scheduling (on a loaded 2-core machine its DDS
    # thread runs up to several ms late; that is the receiver's, not the player's).
    sent = publish_times(tmp_path / 'second')
    assert [d for _, d in sent['/js']] == [d for _, d in second['/js']]
    errors = timing_errors_ms(first, sent, rate)
    received_errors = timing_errors_ms(first, second, rate)
    p50, p99, worst = [*np.percentile(errors, [50, 99]).tolist(), errors.max()]
    # Rate scaling: the second bag's times against the first's, a straight line of slope 1/rate.
    t1, t2 = (np.array(sorted(t for m in bag.values() for t, _ in m), dtype=np.int64)
              for bag in (first, sent))
    slope = np.polyfit((t1 - t1[0]) / S, (t2 - t2[0]) / S, 1)[0]
    print(f'rate {rate:g}: {errors.size} gaps, |gap error| of the send times p50 {p50:.3f} ms, '
          f'p99 {p99:.3f} ms, max {worst:.3f} ms; of the receive times p50 '
          f'{np.percentile(received_errors, 50):.3f} ms, p99 '
          f'{np.percentile(received_errors, 99):.3f} ms, max {received_errors.max():.3f} ms; '
          f'slope {slope:.5f} (1/rate {1 / rate:.5f})')
    assert slope == pytest.approx(1 / rate, rel=1e-3)
    assert p99 <= 1.0
