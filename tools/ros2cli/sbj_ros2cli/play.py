"""ros2 bag play: the stored CDR bytes published again, with the recorded QoS and timing.

The first half is pure (no rclpy): which topics play, with which QoS, and when each message and
each /clock tick is due. The second half is the thin ROS side: a reading thread that keeps a
bounded queue of messages ahead (the bag is streamed, never loaded whole), raw publishers, and a
single loop that sleeps to absolute deadlines on the monotonic clock.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
import itertools
import math
import os
from pathlib import Path
import queue
import signal
import sys
import threading
import time
from types import FrameType
from typing import TYPE_CHECKING, Any

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
import yaml

from .errors import Ros2CliError, TypeNotFoundError
from .graph import absolute_name

if TYPE_CHECKING:
    from rclpy.node import Node
    from rclpy.publisher import Publisher
    from rclpy.qos import QoSProfile

#: rosbag2's publisher history: keep last 10 (history does not affect matching).
DEFAULT_DEPTH = 10
#: The wait before a message ends in a busy loop this long: a sleep wakes up to ~0.1-1 ms late
#: on a loaded machine, a spin on the monotonic clock does not.
BUSY_WAIT_NS = 1_000_000
DEFAULT_CLOCK_HZ = 40.0
NS = 1_000_000_000
#: rmw's infinite duration, as a bag stores it (seconds, nanoseconds).
INFINITE = QosTime(9223372036, 854775807)
#: The "infinite" durations of Foxy's middlewares, which bags recorded then carry; rosbag2 reads
#: them as infinite too (a middleware of today refuses them as invalid).
FOXY_INFINITE = {QosTime(0x7FFFFFFF, 0xFFFFFFFF), QosTime(0x7FFFFFFF, 0x7FFFFFFF),
                 QosTime(9223372036, 854775807)}
UNSPECIFIED = QosTime(0, 0)
#: rmw_qos_profile_default, which an override starts from (rclpy's QoSProfile defaults).
DEFAULT_QOS = Qos(QosHistory.KEEP_LAST, DEFAULT_DEPTH, QosReliability.RELIABLE,
                  QosDurability.VOLATILE, UNSPECIFIED, UNSPECIFIED, QosLiveliness.SYSTEM_DEFAULT,
                  UNSPECIFIED, False)


def error(text: str) -> str:
    """Format an error as ros2bag does."""
    return f'[ERROR] [ros2bag]: {text}'


# ---- which topics, with which QoS -----------------------------------------------------------

@dataclass(frozen=True)
class Selection:
    """The bag's topics that play, and the requested ones the bag does not have."""

    played: tuple[str, ...]
    unknown: tuple[str, ...]


def select_topics(bag_topics: Iterable[str], wanted: Sequence[str] = (),
                  excluded: Iterable[str] = ()) -> Selection:
    """Choose the topics to play as rosbag2 filters them: wanted (all if empty) minus excluded.

    Names without a leading slash are taken as absolute, as rosbag2 expands them.
    """
    names = list(dict.fromkeys(bag_topics))
    wanted_names = [absolute_name(t) for t in wanted]
    dropped = {absolute_name(t) for t in excluded}
    played = tuple(n for n in names if (not wanted_names or n in wanted_names)
                   and n not in dropped)
    unknown = tuple(n for n in dict.fromkeys(wanted_names) if n not in names)
    return Selection(played, unknown)


def _time(value: QosTime) -> QosTime:
    return INFINITE if value in FOXY_INFINITE else value


def _compatibility(qos: Qos) -> tuple[object, ...]:
    """Return the policies that decide matching (history, depth and lifespan do not)."""
    return (qos.reliability, qos.durability, _time(qos.deadline), qos.liveliness,
            _time(qos.liveliness_lease_duration))


def playback_qos(topic: str, offered: Sequence[Qos]) -> tuple[Qos, str | None]:
    """Return the QoS to publish a topic with from the recorded offers, and a warning or None.

    As rosbag2: one offer, or offers that agree on every policy that decides matching, give that
    profile with history keep last 10; offers that differ (a topic recorded from a reliable and
    a best-effort publisher) give the default profile (reliable, volatile), with a warning; no
    offers recorded give the default.
    """
    if not offered:
        return DEFAULT_QOS, None
    first = offered[0]
    if all(_compatibility(q) == _compatibility(first) for q in offered[1:]):
        return Qos(QosHistory.KEEP_LAST, DEFAULT_DEPTH, first.reliability, first.durability,
                   _time(first.deadline), _time(first.lifespan), first.liveliness,
                   _time(first.liveliness_lease_duration),
                   first.avoid_ros_namespace_conventions), None
    return DEFAULT_QOS, (
        f'Not all original publishers on topic {topic} offered the same QoS profiles. '
        'Rosbag2 cannot yet choose an adapted profile to offer for this mixed case. '
        'Falling back to the rosbag2_storage default publisher offer.')


_POLICIES: dict[str, dict[str, Any]] = {
    'history': {m.name.lower(): m for m in QosHistory},
    'reliability': {m.name.lower(): m for m in QosReliability},
    'durability': {m.name.lower(): m for m in QosDurability},
    'liveliness': {m.name.lower(): m for m in QosLiveliness},
}
_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')


class OverridesError(Ros2CliError):
    """A QoS overrides file that cannot be used."""


def _override_duration(topic: str, key: str, value: object) -> QosTime:
    if not isinstance(value, Mapping) or 'sec' not in value or 'nsec' not in value:
        raise OverridesError(
            f'{topic}: {key}: time overrides must include both seconds (sec) and nanoseconds '
            f'(nsec), e.g. {{sec: 1, nsec: 0}}; got {value!r}')
    sec, nsec = value['sec'], value['nsec']
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in (sec, nsec)):
        raise OverridesError(f'{topic}: {key}: sec and nsec must be integers, got {value!r}')
    if sec * NS + nsec < 0:
        raise OverridesError(f'{topic}: {key}: time duration may not be a negative value')
    return QosTime(sec, nsec)


def _override_profile(topic: str, profile: object) -> Qos:
    """Build one topic's profile as rclpy's QoSProfile(**fields) would (rosbag2's way)."""
    if not isinstance(profile, Mapping):
        raise OverridesError(f'{topic}: expected a mapping of QoS policies, got {profile!r}')
    fields: dict[str, Any] = {}
    for key, value in profile.items():
        if key in _POLICIES:
            choices = _POLICIES[key]
            if not isinstance(value, str) or value.lower() not in choices:
                raise OverridesError(f'{topic}: unknown {key} {value!r}; choose one of '
                                     f'{", ".join(choices)}')
            fields[key] = choices[value.lower()]
        elif key in _DURATIONS:
            fields[key] = _override_duration(topic, key, value)
        elif key == 'depth':
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise OverridesError(f'{topic}: depth must be an integer >= 0, got {value!r}')
            fields[key] = value
        elif key == 'avoid_ros_namespace_conventions':
            if not isinstance(value, bool):
                raise OverridesError(f'{topic}: {key} must be true or false, got {value!r}')
            fields[key] = value
        else:
            raise OverridesError(f'{topic}: unexpected key `{key}` for QoS profile; known '
                                 f'keys: {", ".join([*_POLICIES, "depth", *_DURATIONS])}, '
                                 'avoid_ros_namespace_conventions')
    if 'history' not in fields and 'depth' not in fields:
        raise OverridesError(f'{topic}: history and/or depth settings are required')
    if fields.get('history', QosHistory.KEEP_LAST) == QosHistory.KEEP_LAST \
            and 'depth' not in fields:
        raise OverridesError(f'{topic}: history set to keep_last without a depth setting')
    base = DEFAULT_QOS
    return Qos(fields.get('history', QosHistory.KEEP_LAST), fields.get('depth', base.depth),
               fields.get('reliability', base.reliability),
               fields.get('durability', base.durability),
               fields.get('deadline', base.deadline), fields.get('lifespan', base.lifespan),
               fields.get('liveliness', base.liveliness),
               fields.get('liveliness_lease_duration', base.liveliness_lease_duration),
               fields.get('avoid_ros_namespace_conventions', False))


def parse_qos_overrides(text: str) -> dict[str, Qos]:
    """Parse a --qos-profile-overrides-path file: topic -> profile (rosbag2's YAML format).

    The file maps topic names to policies, e.g. `/chatter: {reliability: best_effort, depth:
    5}`; an override replaces the recorded profile whole (unset policies take rclpy's
    defaults, as in rosbag2).
    """
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise OverridesError(f'not valid YAML: {err}') from err
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise OverridesError('expected a mapping of topic names to QoS profiles, e.g. '
                             "'/chatter: {reliability: reliable, depth: 10}'")
    return {absolute_name(str(topic)): _override_profile(str(topic), profile)
            for topic, profile in data.items()}


# ---- when: bag time to wall time, clock ticks, waiting -------------------------------------

def start_time_ns(bag_start_ns: int, start_offset_s: float) -> int:
    """Return the bag time playback starts at: the first message plus --start-offset."""
    return bag_start_ns + round(start_offset_s * NS)


@dataclass(frozen=True)
class Timeline:
    """One pass of playback: bag time start_ns is played at monotonic origin_ns, scaled by rate.

    Every message's deadline is computed from the pass's origin, never from the previous
    message, so late wake-ups do not add up.
    """

    start_ns: int
    origin_ns: int
    rate: float

    def due_ns(self, bag_ns: int) -> int:
        """Return the monotonic time [ns] a message stamped bag_ns is published at."""
        return self.origin_ns + round((bag_ns - self.start_ns) / self.rate)

    def bag_time_ns(self, monotonic_ns: int) -> int:
        """Return the bag time [ns] at a monotonic time (the start before the pass begins)."""
        return self.start_ns + round(max(0, monotonic_ns - self.origin_ns) * self.rate)


class ClockTicker:
    """The wall-clock schedule of /clock messages: every period_ns, missed ticks skipped."""

    def __init__(self, hz: float, first_ns: int) -> None:
        if not hz > 0.0 or not math.isfinite(hz):
            raise ValueError(f'clock rate must be a positive number of Hz, got {hz}')
        self.period_ns = max(1, round(NS / hz))
        self.next_ns = first_ns

    def advance(self, now_ns: int) -> None:
        """Step to the next tick after now_ns (a timer that fell behind skips, never bursts)."""
        self.next_ns += self.period_ns
        if self.next_ns <= now_ns:
            self.next_ns += ((now_ns - self.next_ns) // self.period_ns + 1) * self.period_ns


def wait_until(deadline_ns: int, stop: threading.Event,
               now_ns: Callable[[], int] = time.monotonic_ns,
               busy_ns: int = BUSY_WAIT_NS) -> bool:
    """Wait until the monotonic deadline; False as soon as stop is set.

    Sleeps (on the event, so a stop wakes it) until busy_ns before the deadline, then spins.
    """
    while True:
        left = deadline_ns - now_ns()
        if stop.is_set():
            return False
        if left <= 0:
            return True
        if left > busy_ns:
            stop.wait((left - busy_ns) / NS)


# ---- the ROS side ---------------------------------------------------------------------------

@dataclass(frozen=True)
class BagTopic:
    """One topic of the bag as the player needs it."""

    name: str
    msgtype: str
    offered: tuple[Qos, ...]
    count: int


def detect_storage(path: Path) -> str:
    """Return a bag's storage id: from metadata.yaml, or a single file's extension ('' if none)."""
    from .bagfile import EXTENSIONS

    if path.is_file():
        return next((sid for sid, ext in EXTENSIONS.items() if path.suffix == ext), '')
    try:
        metadata = yaml.safe_load((path / 'metadata.yaml').read_text())
        return str(metadata['rosbag2_bagfile_information']['storage_identifier'])
    except (OSError, yaml.YAMLError, TypeError, KeyError):
        return ''


class BagSource:
    """A bag (folder or single storage file) opened with rosbags' Reader, streamed in order."""

    def __init__(self, path: Path, storage_id: str = '') -> None:
        from rosbags.rosbag2 import Reader
        from rosbags.rosbag2.errors import ReaderError

        found = detect_storage(path)
        if storage_id and found and storage_id != found:
            raise Ros2CliError(f"The bag '{path}' is stored as '{found}', not '{storage_id}' "
                               '(leave out -s to detect it)')
        try:
            self.reader = Reader(path)
            self.reader.open()
        except (ReaderError, OSError, KeyError, ValueError, TypeError) as err:
            hint = (f" If the recording crashed, run 'ros2 bag reindex {path}'."
                    if path.is_dir() and not (path / 'metadata.yaml').exists() else '')
            raise Ros2CliError(f"Could not open bag '{path}': {err}{hint}") from err
        self.path = path

    @property
    def start_ns(self) -> int:
        """Return the time of the bag's first message [ns]."""
        return int(self.reader.start_time)

    def topics(self) -> list[BagTopic]:
        """Return the bag's topics (connections of one name merged)."""
        merged: dict[str, BagTopic] = {}
        for connection in self.reader.connections:
            offered = tuple(getattr(connection.ext, 'offered_qos_profiles', ()) or ())
            known = merged.get(connection.topic)
            merged[connection.topic] = BagTopic(
                connection.topic, connection.msgtype,
                (known.offered if known else ()) + offered,
                (known.count if known else 0) + connection.msgcount)
        return list(merged.values())

    def messages(self, topics: Iterable[str], start_ns: int) -> Iterator[tuple[str, int, bytes]]:
        """Yield (topic, timestamp, CDR bytes) from start_ns on, in timestamp order."""
        wanted = set(topics)
        connections = [c for c in self.reader.connections if c.topic in wanted]
        if not connections:
            return
        for connection, timestamp, data in self.reader.messages(connections, start=start_ns):
            yield connection.topic, timestamp, data if isinstance(data, bytes) else bytes(data)

    def close(self) -> None:
        """Close the reader."""
        self.reader.close()


_END = object()


class ReadAhead:
    """Read messages in a thread into a bounded queue (--read-ahead-queue-size).

    Opening an MCAP chunk parses it whole, a few ms of work that must not delay a message that
    is due; the thread does it while the player sleeps.
    """

    def __init__(self, messages: Iterator[tuple[str, int, bytes]], size: int,
                 stop: threading.Event) -> None:
        self._messages = messages
        self._queue: queue.Queue[object] = queue.Queue(maxsize=max(1, size))
        self._stop = stop
        self._closed = threading.Event()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name='bag_reader', daemon=True)
        self._thread.start()

    def _put(self, item: object) -> bool:
        while not (self._stop.is_set() or self._closed.is_set()):
            try:
                self._queue.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _run(self) -> None:
        try:
            for item in self._messages:
                if not self._put(item):
                    return
        except Exception as err:  # a damaged chunk: reported by the player, which stops
            self.error = err
        self._put(_END)

    def __iter__(self) -> Iterator[tuple[str, int, bytes]]:
        while not self._stop.is_set():
            try:
                item = self._queue.get(timeout=0.1)
            except queue.Empty:
                continue
            if item is _END:
                if self.error is not None:
                    raise Ros2CliError(f'Failed to play: {self.error}') from self.error
                return
            yield item  # type: ignore[misc]

    def close(self) -> None:
        """Stop the thread and wait for it."""
        self._closed.set()
        self._thread.join(timeout=2.0)


def rclpy_qos(qos: Qos) -> QoSProfile:
    """Convert a bag or override profile to rclpy's."""
    from rclpy.duration import Duration
    from rclpy.qos import (
        DurabilityPolicy,
        HistoryPolicy,
        LivelinessPolicy,
        QoSProfile,
        ReliabilityPolicy,
    )

    def duration(value: QosTime) -> Duration:
        return Duration(seconds=value.sec, nanoseconds=value.nsec)

    return QoSProfile(
        history=HistoryPolicy(qos.history.value), depth=qos.depth,
        reliability=ReliabilityPolicy(qos.reliability.value),
        durability=DurabilityPolicy(qos.durability.value), deadline=duration(qos.deadline),
        lifespan=duration(qos.lifespan), liveliness=LivelinessPolicy(qos.liveliness.value),
        liveliness_lease_duration=duration(qos.liveliness_lease_duration),
        avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions)


@dataclass(frozen=True)
class PlayOptions:
    """What the command line asks for."""

    rate: float = 1.0
    topics: tuple[str, ...] = ()
    exclude_topics: tuple[str, ...] = ()
    overrides: Mapping[str, Qos] | None = None
    loop: bool = False
    clock_hz: float = 0.0
    delay_s: float = 0.0
    start_offset_s: float = 0.0
    read_ahead: int = 1000
    wait_acked_ms: int = -1


class Player:
    """Publish a bag's messages raw at their recorded times, and /clock if asked."""

    def __init__(self, node: Node, bag: BagSource, options: PlayOptions,
                 stop: threading.Event) -> None:
        self.node = node
        self.bag = bag
        self.options = options
        self.stop = stop
        self.logger = node.get_logger()
        self.publishers: dict[str, Publisher] = {}
        self.reliable: set[str] = set()
        self.clock_publisher: Publisher | None = None
        self.ticker: ClockTicker | None = None
        self.start_ns = start_time_ns(bag.start_ns, options.start_offset_s)
        self.timeline = Timeline(self.start_ns, time.monotonic_ns(), options.rate)
        self.played = 0

    def prepare(self) -> None:
        """Create a publisher per played topic and the /clock publisher."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        from . import msgyaml

        options = self.options
        excluded = [*options.exclude_topics, *(['/clock'] if options.clock_hz > 0 else [])]
        topics = {t.name: t for t in self.bag.topics()}
        selection = select_topics(topics, options.topics, excluded)
        for name in selection.unknown:
            self.logger.warning(f"Topic '{name}' is not in the bag; it is not played.")
        overrides = options.overrides or {}
        for name in selection.played:
            topic = topics[name]
            if name in overrides:
                self.logger.info(f'Overriding QoS profile for topic {name}')
                qos = overrides[name]
            else:
                qos, warning = playback_qos(name, topic.offered)
                if warning:
                    self.logger.warning(warning)
            try:
                msg_class = msgyaml.import_type(topic.msgtype)
            except TypeNotFoundError as err:
                self.logger.warning(f"Ignoring a topic '{name}', reason: {err}.")
                continue
            self.publishers[name] = self.node.create_publisher(msg_class, name, rclpy_qos(qos))
            if qos.reliability != QosReliability.BEST_EFFORT:
                self.reliable.add(name)
        if options.wait_acked_ms >= 0 and set(self.publishers) - self.reliable:
            self.logger.warning(
                '--wait-for-all-acked is invalid for the below topics since reliability of QOS '
                'is BestEffort.\n' + ', '.join(sorted(set(self.publishers) - self.reliable)))
        if options.clock_hz > 0:
            # rclcpp's ClockQoS: best effort, keep last 1.
            self.clock_publisher = self.node.create_publisher(
                Clock, '/clock', QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
            self.ticker = ClockTicker(options.clock_hz, time.monotonic_ns())

    def publish_clock(self, bag_ns: int) -> None:
        """Publish one /clock message with the bag time."""
        from builtin_interfaces.msg import Time
        from rosgraph_msgs.msg import Clock

        assert self.clock_publisher is not None
        self.clock_publisher.publish(Clock(clock=Time(sec=bag_ns // NS, nanosec=bag_ns % NS)))

    def wait(self, deadline_ns: int) -> bool:
        """Wait for a deadline, publishing the /clock ticks due before it; False if stopped."""
        ticker = self.ticker
        while ticker is not None and ticker.next_ns < deadline_ns:
            if not wait_until(ticker.next_ns, self.stop):
                return False
            self.publish_clock(self.timeline.bag_time_ns(ticker.next_ns))
            ticker.advance(time.monotonic_ns())
        return wait_until(deadline_ns, self.stop)

    def play_pass(self) -> bool:
        """Play the bag once from the start offset; False when stopped."""
        if self.options.delay_s > 0:
            self.logger.info(f'Sleep {round(self.options.delay_s * NS)} ns')
            delay_end = time.monotonic_ns() + round(self.options.delay_s * NS)
            # The clock holds at the start time until the pass begins.
            self.timeline = Timeline(self.start_ns, delay_end, self.options.rate)
            if not self.wait(delay_end):
                return False
        reader = ReadAhead(self.bag.messages(self.publishers, self.start_ns),
                           self.options.read_ahead, self.stop)
        try:
            messages = iter(reader)
            first = next(messages, None)
            # The pass starts once its first message is at hand, so reading the first chunk
            # does not shift the schedule.
            self.timeline = Timeline(self.start_ns, time.monotonic_ns(), self.options.rate)
            if first is None:
                return not self.stop.is_set()
            for topic, bag_ns, data in itertools.chain([first], messages):
                if not self.wait(self.timeline.due_ns(bag_ns)):
                    return False
                self.publishers[topic].publish(data)
                self.played += 1
        finally:
            reader.close()
        return not self.stop.is_set()

    def play(self) -> None:
        """Play once, or until stopped with --loop; then wait for acknowledgements if asked."""
        while self.play_pass() and self.options.loop:
            pass
        if self.options.wait_acked_ms >= 0 and not self.stop.is_set():
            self.wait_for_acks()

    def wait_for_acks(self) -> None:
        """Wait until every reliable subscriber acknowledged every message (or the timeout)."""
        from rclpy.duration import Duration

        timeout_ns = self.options.wait_acked_ms * 1_000_000 or None
        for name in sorted(self.reliable & set(self.publishers)):
            publisher = self.publishers[name]
            deadline = None if timeout_ns is None else time.monotonic_ns() + timeout_ns
            # Waits in slices so that SIGINT is not held up by a blocking call.
            while not publisher.wait_for_all_acked(Duration(nanoseconds=100_000_000)):
                if self.stop.is_set():
                    return
                if deadline is not None and time.monotonic_ns() >= deadline:
                    self.logger.error('Timed out while waiting for all published messages to '
                                      f'be acknowledged for topic {name}')
                    break


# ---- the verb -------------------------------------------------------------------------------

def _number(text: str, kind: type[float] | type[int]) -> float:
    """Parse an argument as rosbag2's argparse types do, with their messages."""
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f'{text} is not the valid type ({kind.__name__})') from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f'{text} is not a finite number')
    return value


def _positive_float(text: str) -> float:
    value = _number(text, float)
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f'{text} is not in the valid range (> 0.0)')
    return value


def _not_negative_float(text: str) -> float:
    value = _number(text, float)
    if value < 0.0:
        raise argparse.ArgumentTypeError(f'Value {text} is less than zero.')
    return value


def _not_negative_int(text: str) -> int:
    value = int(_number(text, int))
    if value < 0:
        raise argparse.ArgumentTypeError(f'Value {value} is less than zero.')
    return value


def _existing_path(text: str) -> str:
    if not Path(text).exists():
        raise argparse.ArgumentTypeError(f"Bag path '{text}' does not exist!")
    return text


def add_play_arguments(verbs: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register `ros2 bag play` with rosbag2's flags (the subset this player has)."""
    from .bagfile import EXTENSIONS

    sub = verbs.add_parser('play', help='Play back ROS data from a bag')
    sub.add_argument('bag_path', type=_existing_path, help='Bag to open')
    sub.add_argument('-s', '--storage', default='', choices=sorted(EXTENSIONS),
                     help='Storage implementation of bag. By default attempts to detect '
                          'automatically - use this argument to override.')
    sub.add_argument('--read-ahead-queue-size', type=int, default=1000,
                     help='size of message queue rosbag tries to hold in memory to help '
                          'deterministic playback.')
    sub.add_argument('-r', '--rate', type=_positive_float, default=1.0,
                     help='rate at which to play back messages. Valid range > 0.0.')
    sub.add_argument('--topics', type=str, default=[], metavar='topic', nargs='+',
                     help='Space-delimited list of topics to play.')
    sub.add_argument('--exclude-topics', type=str, default=[], metavar='topic', nargs='+',
                     help='Space-delimited list of topics not to play.')
    sub.add_argument('--qos-profile-overrides-path', metavar='PATH',
                     help='Path to a yaml file defining overrides of the QoS profile for '
                          'specific topics.')
    sub.add_argument('-l', '--loop', action='store_true',
                     help='enables loop playback when playing a bagfile: it starts back at the '
                          'beginning on reaching the end and plays indefinitely.')
    sub.add_argument('--clock', type=_positive_float, nargs='?', const=DEFAULT_CLOCK_HZ,
                     default=0.0,
                     help='Publish to /clock at a specific frequency in Hz, to act as a ROS '
                          'Time Source. Value must be positive. Defaults to not publishing. If '
                          'specified, /clock topic in the bag file is excluded to publish.')
    sub.add_argument('-d', '--delay', type=_positive_float, default=0.0,
                     help='Sleep duration before play (each loop), in seconds. Negative '
                          'durations invalid.')
    sub.add_argument('--start-offset', type=_not_negative_float, default=0.0,
                     help='Start the playback player this many seconds into the bag file.')
    sub.add_argument('--wait-for-all-acked', type=_not_negative_int, default=-1,
                     metavar='TIMEOUT',
                     help='Wait until all published messages are acknowledged by all '
                          'subscribers or until the timeout elapses in millisecond before play '
                          'is terminated. 0 means wait forever. Valid only for RELIABLE '
                          'publishers.')
    sub.add_argument('--priority', type=_not_negative_int, default=0, metavar='P',
                     help='(sbj_ros2cli) SCHED_FIFO priority 1-99 of the playing thread, so that '
                          'messages leave on time on a loaded machine; 0: the normal scheduler. '
                          'Where not permitted the player warns and plays normally.')
    sub.set_defaults(main=play_main)


def use_priority(priority: int) -> str | None:
    """Give the calling thread SCHED_FIFO priority; return a warning if it cannot be had."""
    if priority == 0:
        return None
    if priority > 99:
        return f'--priority {priority}: SCHED_FIFO priorities are 1 to 99; playing normally'
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as err:
        return (f'--priority {priority}: not permitted here ({err}); playing at normal '
                'priority (grant CAP_SYS_NICE or an rtprio limit to use it)')
    return None


def _read_overrides(path: str | None) -> dict[str, Qos]:
    if path is None:
        return {}
    try:
        text = Path(path).read_text()
    except OSError as err:
        raise OverridesError(f"could not read '{path}': {err.strerror}") from err
    except UnicodeDecodeError as err:
        raise OverridesError(f"'{path}' is not a text file") from err
    return parse_qos_overrides(text)


def play_main(args: argparse.Namespace) -> int | str:
    """Play the bag until its end (or, with --loop, SIGINT/SIGTERM); exit 0 as rosbag2 does."""
    try:
        overrides = _read_overrides(args.qos_profile_overrides_path)
    except OverridesError as err:
        return error(f'QoS profile overrides file {args.qos_profile_overrides_path}: {err}')
    options = PlayOptions(
        rate=args.rate, topics=tuple(args.topics), exclude_topics=tuple(args.exclude_topics),
        overrides=overrides, loop=args.loop, clock_hz=args.clock, delay_s=args.delay,
        start_offset_s=args.start_offset, read_ahead=args.read_ahead_queue_size,
        wait_acked_ms=args.wait_for_all_acked)
    try:
        bag = BagSource(Path(args.bag_path), args.storage)
    except Ros2CliError as err:
        return error(str(err))

    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    stop = threading.Event()

    def on_signal(_signum: int, _frame: FrameType | None) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    # A busy-waiting main thread and the reading thread share the GIL: hand it over often, so
    # the reader's chunk parsing cannot hold a due message back for the default 5 ms.
    switch_interval = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)
    context = Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = Node('rosbag2_player', context=context, start_parameter_services=False)
    try:
        player = Player(node, bag, options, stop)
        # After rclpy.init: the middleware's own threads keep the normal scheduler.
        warning = use_priority(args.priority)
        if warning is not None:
            node.get_logger().warning(warning)
        node.get_logger().info(f'Set rate to {options.rate:g}')
        player.prepare()
        node.get_logger().info('Playback until timestamp: -1')
        player.play()
        if stop.is_set():
            node.get_logger().info('Stopping playback.')
    except Ros2CliError as err:
        return error(str(err))
    finally:
        bag.close()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        sys.setswitchinterval(switch_interval)
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    return 0
