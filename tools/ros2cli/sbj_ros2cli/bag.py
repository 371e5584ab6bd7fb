"""ros2 bag record|info|reindex: raw CDR from rclpy straight into rosbags' storage files."""

from __future__ import annotations

import argparse
from collections.abc import Iterable
import datetime
from pathlib import Path
import signal
import time
from types import FrameType
from typing import Any, cast

import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from . import bagfile, msgdefs, msgyaml
from .errors import Ros2CliError, TypeNotFoundError
from .graph import absolute_name, adapted_qos, is_hidden

# Subscriptions keep up to this many messages while the loop pauses (1 s at 1 kHz).
RECORD_DEPTH = 1000
# The loop sleeps this long after each wake-up, so that one wake-up takes a batch of messages
# instead of one: rclpy's executor costs far more per wake-up than per message taken.
BATCH_PAUSE_S = 0.005
FLUSH_TIMER_S = 0.1


def error(text: str) -> str:
    """Format an error as ros2bag does."""
    return f'[ERROR] [ros2bag]: {text}'


def add_arguments(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register `ros2 bag` and its verbs."""
    parser = subparsers.add_parser('bag', help='Various rosbag related sub-commands')
    parser.set_defaults(parser=parser)
    verbs = parser.add_subparsers(title='Commands', metavar='')

    sub = verbs.add_parser('record', help='Record ROS data to a bag')
    sub.add_argument('topics', nargs='*', default=[], help='List of topics to record.')
    sub.add_argument('--topics', dest='topics_option', nargs='+', default=[],
                     help='List of topics to record.')
    sub.add_argument('-a', '--all', action='store_true', help='Record all topics.')
    sub.add_argument('--include-hidden-topics', action='store_true',
                     help='Record also hidden topics.')
    sub.add_argument('-o', '--output', help="Destination of the bagfile to create, defaults to "
                     "a timestamped folder 'rosbag2_%%Y_%%m_%%d-%%H_%%M_%%S' in the current "
                     'directory.')
    sub.add_argument('-s', '--storage', default='mcap', choices=sorted(bagfile.EXTENSIONS),
                     help="Storage identifier to be used, defaults to 'mcap'.")
    sub.add_argument('-b', '--max-bag-size', type=int, default=0,
                     help='Maximum size in bytes before the bagfile will be split. Default: 0, '
                          'recording written in single bagfile and splitting is disabled.')
    sub.add_argument('-d', '--max-bag-duration', type=int, default=0,
                     help='Maximum duration in seconds before the bagfile will be split. '
                          'Default: 0, recording written in single bagfile and splitting is '
                          'disabled.')
    sub.add_argument('-p', '--polling-interval', type=int, default=100,
                     help='Time in ms to wait between querying available topics for recording.')
    sub.set_defaults(main=record_main)

    sub = verbs.add_parser('info', help='Print information about a bag to the screen')
    sub.add_argument('bag_path', help='Bag to open')
    sub.add_argument('-s', '--storage', default='', help='Storage implementation of bag.')
    sub.set_defaults(main=info_main)

    sub = verbs.add_parser('reindex', help='Reconstruct metadata file for a bag')
    sub.add_argument('bag_path', help='Bag to open')
    sub.add_argument('-s', '--storage', dest='storage_id', default=None,
                     choices=sorted(bagfile.EXTENSIONS),
                     help='Storage implementation of bag. By default attempts to detect '
                          'automatically - use this argument to override.')
    sub.set_defaults(main=reindex_main)

    from .play import add_play_arguments  # ros2 bag play lives in its own module

    add_play_arguments(verbs)


def _qos_time(duration: Duration) -> QosTime:
    return QosTime(duration.nanoseconds // 1_000_000_000, duration.nanoseconds % 1_000_000_000)


def bag_qos(profile: QoSProfile) -> Qos:
    """Convert a publisher's QoS (from the graph) to the profile stored in the bag."""
    return Qos(QosHistory(int(profile.history)), profile.depth,
               QosReliability(int(profile.reliability)), QosDurability(int(profile.durability)),
               _qos_time(profile.deadline), _qos_time(profile.lifespan),
               QosLiveliness(int(profile.liveliness)),
               _qos_time(profile.liveliness_lease_duration),
               profile.avoid_ros_namespace_conventions)


class _Drain:
    """Callback of one raw subscription: write the message and everything queued behind it."""

    def __init__(self, writer: bagfile.BagWriter, connection_id: int, msg_type: Any) -> None:
        self.writer = writer
        self.connection_id = connection_id
        self.msg_type = msg_type
        self.subscription: Subscription | None = None

    def __call__(self, data: bytes, info: dict[str, Any]) -> None:
        write, cid = self.writer.write, self.connection_id
        write(cid, info['received_timestamp'] or time.time_ns(), data,
              info['source_timestamp'] or None)
        assert self.subscription is not None
        handle = self.subscription.handle
        with handle:
            while (taken := handle.take_message(self.msg_type, True)) is not None:
                data, info = taken
                write(cid, info['received_timestamp'] or time.time_ns(), data,
                      info['source_timestamp'] or None)


class Recorder:
    """Find the wanted topics in the graph as they appear and record them raw."""

    def __init__(self, node: Node, writer: bagfile.BagWriter, topics: Iterable[str],
                 include_hidden: bool, polling_interval_s: float) -> None:
        self.node = node
        self.writer = writer
        self.wanted = {absolute_name(t) for t in topics}
        self.include_hidden = include_hidden
        self.subscriptions: dict[str, Subscription] = {}
        self.skipped: set[str] = set()
        self.logger = node.get_logger()
        self.discovery = node.create_timer(polling_interval_s, self.discover)
        node.create_timer(FLUSH_TIMER_S, writer.flush_if_due)

    def wants(self, name: str) -> bool:
        """Tell whether a topic of the graph is to be recorded."""
        if self.wanted:
            return name in self.wanted
        return self.include_hidden or not is_hidden(name)

    def discover(self) -> None:
        """Subscribe to wanted topics that have publishers now."""
        for name, types in self.node.get_topic_names_and_types():
            if name in self.subscriptions or name in self.skipped or not self.wants(name):
                continue
            publishers = self.node.get_publishers_info_by_topic(name)
            if publishers:
                self.subscribe(name, types[0], publishers)
        if self.wanted and self.wanted <= self.subscriptions.keys() | self.skipped:
            self.logger.info('All requested topics are subscribed. Stopping discovery...')
            self.discovery.cancel()

    def subscribe(self, name: str, msgtype: str, publishers: list[Any]) -> None:
        """Register the topic with the writer and subscribe raw with the publishers' QoS."""
        try:
            msg_class = msgyaml.import_type(msgtype)
            msgdef, rihs01 = msgdefs.definition(msgtype)
        except TypeNotFoundError as err:
            self.logger.warning(f"Topic '{name}' of type '{msgtype}' is not recorded: {err}")
            self.skipped.add(name)
            return
        graph_hash = str(publishers[0].topic_type_hash)
        topic = bagfile.Topic(
            name, msgtype, tuple(bag_qos(p.qos_profile) for p in publishers),
            graph_hash if graph_hash.startswith('RIHS') else rihs01, msgdef)
        drain = _Drain(self.writer, self.writer.add_topic(topic), msg_class)
        qos = adapted_qos((p.qos_profile for p in publishers), RECORD_DEPTH)
        # rclpy types callbacks as message-only; _Drain takes (data, info), which rclpy detects
        drain.subscription = self.node.create_subscription(
            msg_class, name, cast(Any, drain), qos, raw=True)
        self.subscriptions[name] = drain.subscription
        self.logger.info(f"Subscribed to topic '{name}'")


def record_main(args: argparse.Namespace) -> int | str:
    """Record until SIGINT or SIGTERM, then close the files and write metadata.yaml."""
    topics = [*args.topics, *args.topics_option]
    if not topics and not args.all:
        return error('Need to specify at least one option out of --all, --topics or topics')
    if topics and args.all:
        return error('Must specify only one option out of topics or --all')
    output = args.output or datetime.datetime.now().strftime('rosbag2_%Y_%m_%d-%H_%M_%S')
    folder = Path(output)
    if folder.exists():
        return error(f"Output folder '{output}' already exists.")
    writer = bagfile.BagWriter(folder, args.storage, max(args.max_bag_size, 0),
                               max(args.max_bag_duration, 0) * 1_000_000_000)

    try:
        writer.open()
    except OSError as err:
        return error(f"Could not create the output folder '{output}': {err.strerror}.")
    stopping: list[int] = []

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stopping.append(signum)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    context = Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = Node('rosbag2_recorder', context=context, start_parameter_services=False)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        Recorder(node, writer, topics, args.include_hidden_topics, args.polling_interval / 1e3)
        node.get_logger().info('Listening for topics...')
        node.get_logger().info('Recording...')
        while not stopping:
            executor.spin_once(timeout_sec=0.1)
            time.sleep(BATCH_PAUSE_S)
        node.get_logger().info('Recording stopped')
    except Ros2CliError as err:
        return error(str(err))
    finally:
        writer.close()
        executor.shutdown(timeout_sec=0.1)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    return 0


def info_main(args: argparse.Namespace) -> int | str:
    """Print the bag's metadata in the layout of rosbag2."""
    folder = Path(args.bag_path)
    metadata = bagfile.read_metadata(folder)
    print(bagfile.info_text(metadata, bagfile.bag_size(folder, metadata)))
    return 0


def reindex_main(args: argparse.Namespace) -> int | str:
    """Rebuild metadata.yaml from the storage files (after a crash)."""
    folder = Path(args.bag_path)
    if not folder.is_dir():
        return error('Must specify a bag directory')
    bagfile.reindex(folder, args.storage_id)
    return 0
