"""ros2 topic list|info|echo|hz|pub."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import math
import time
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile

from .graph import (
    DISCOVERY_GRACE_S,
    SPIN_TIME_HELP,
    DirectNode,
    TopicInfo,
    absolute_name,
    adapted_qos,
    direct_node,
    graph_view,
    is_hidden,
)

DEFAULT_TRUNCATE_LENGTH = 128
DEFAULT_WINDOW_SIZE = 10000
RELIABILITY_CHOICES = ['system_default', 'reliable', 'best_effort']
DURABILITY_CHOICES = ['system_default', 'transient_local', 'volatile']


def _positive_float(text: str) -> float:
    value = float(text)
    if value <= 0.0:
        raise argparse.ArgumentTypeError('value must be positive')
    return value


def _nonnegative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError('value must be non-negative integer')
    return value


def _positive_int(text: str) -> int:
    value = int(text)
    if value <= 0:
        raise argparse.ArgumentTypeError('value must be a positive integer')
    return value


def add_arguments(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register `ros2 topic` and its verbs."""
    parser = subparsers.add_parser('topic', help='Various topic related sub-commands')
    parser.set_defaults(parser=parser)
    verbs = parser.add_subparsers(title='Commands', metavar='')

    sub = verbs.add_parser('list', help='Output a list of available topics')
    sub.add_argument('-t', '--show-types', action='store_true',
                     help='Additionally show the topic type')
    sub.add_argument('-c', '--count-topics', action='store_true',
                     help='Only display the number of topics discovered')
    sub.add_argument('--include-hidden-topics', action='store_true',
                     help='Consider hidden topics as well')
    sub.add_argument('--spin-time', type=_positive_float, default=None,
                     help=SPIN_TIME_HELP)
    sub.add_argument('--no-daemon', action='store_true',
                     help='Do not spawn nor use an already running daemon')
    sub.set_defaults(main=list_main)

    sub = verbs.add_parser('info', help='Print information about a topic')
    sub.add_argument('topic_name', help="Name of the ROS topic to get info (e.g. '/chatter')")
    sub.add_argument('--verbose', '-v', action='store_true',
                     help='Prints detailed information like the node name, node namespace, '
                          'topic type, topic type hash, GUID, and QoS Profile of the publishers '
                          'and subscribers to this topic')
    sub.add_argument('--spin-time', type=_positive_float, default=None, help=SPIN_TIME_HELP)
    sub.add_argument('--no-daemon', action='store_true',
                     help='Do not spawn nor use an already running daemon')
    sub.set_defaults(main=info_main)

    sub = verbs.add_parser('echo', help='Output messages from a topic')
    sub.add_argument('topic_name', help="Name of the ROS topic to listen to (e.g. '/chatter')")
    sub.add_argument('message_type', nargs='?',
                     help="Type of the ROS message (e.g. 'std_msgs/msg/String')")
    _add_qos_arguments(sub)
    sub.add_argument('--full-length', '-f', action='store_true',
                     help="Output all elements for arrays, bytes, and string with a length > "
                          "'--truncate-length'")
    sub.add_argument('--truncate-length', '-l', type=_nonnegative_int,
                     default=DEFAULT_TRUNCATE_LENGTH,
                     help=f'The length to truncate arrays, bytes, and string to '
                          f'(default: {DEFAULT_TRUNCATE_LENGTH})')
    sub.add_argument('--no-arr', action='store_true', help="Don't print array fields of messages")
    sub.add_argument('--no-str', action='store_true',
                     help="Don't print string fields of messages")
    sub.add_argument('--flow-style', action='store_true',
                     help='Print collections in the block style (not available in csv format)')
    sub.add_argument('--once', action='store_true', help='Print the first message received and '
                     'then exit')
    sub.set_defaults(main=echo_main)

    sub = verbs.add_parser('hz', help='Print the average receiving rate to screen')
    sub.add_argument('topic_name', help="Name of the ROS topic to listen to (e.g. '/chatter')")
    sub.add_argument('--window', '-w', dest='window_size', type=_positive_int,
                     default=DEFAULT_WINDOW_SIZE, metavar='WINDOW',
                     help='window size, in # of messages, for calculating rate '
                          f'(default: {DEFAULT_WINDOW_SIZE})')
    sub.set_defaults(main=hz_main)

    sub = verbs.add_parser('pub', help='Publish a message to a topic')
    sub.add_argument('topic_name', help="Name of the ROS topic to publish to (e.g. '/chatter')")
    sub.add_argument('message_type', help="Type of the ROS message (e.g. 'std_msgs/String')")
    sub.add_argument('values', nargs='?', default='{}',
                     help="Values to fill the message with in YAML format (e.g. 'data: Hello "
                          "World'), otherwise the message will be published with default values")
    sub.add_argument('-r', '--rate', metavar='N', type=_positive_float, default=1.0,
                     help='Publishing rate in Hz (default: 1)')
    sub.add_argument('-p', '--print', metavar='N', type=int, default=1,
                     help='Only print every N-th published message (default: 1)')
    group = sub.add_mutually_exclusive_group()
    group.add_argument('-1', '--once', action='store_true', help='Publish one message and exit')
    group.add_argument('-t', '--times', type=_nonnegative_int, default=0,
                       help='Publish this number of times and then exit')
    sub.add_argument('-w', '--wait-matching-subscriptions', type=_nonnegative_int, default=None,
                     help='Wait until finding the specified number of matching subscriptions. '
                          'Defaults to 1 when using "-1"/"--once"/"--times", otherwise 0.')
    sub.add_argument('--max-wait-time-secs', type=_positive_float, default=None,
                     help='The maximum wait time in seconds for --wait-matching-subscriptions. '
                          'By default it waits endlessly.')
    sub.add_argument('--keep-alive', metavar='N', type=_positive_float, default=0.1,
                     help='Keep publishing node alive for N seconds after the last msg '
                          '(default: 0.1)')
    sub.add_argument('-n', '--node-name', help='Name of the created publishing node')
    _add_qos_arguments(sub, default_depth=10)
    sub.set_defaults(main=pub_main)


def _add_qos_arguments(parser: argparse.ArgumentParser, default_depth: int | None = None) -> None:
    parser.add_argument('--qos-depth', metavar='N', type=int, default=default_depth,
                        help='Queue size setting to subscribe/publish with')
    parser.add_argument('--qos-reliability', choices=RELIABILITY_CHOICES,
                        help='Quality of service reliability setting')
    parser.add_argument('--qos-durability', choices=DURABILITY_CHOICES,
                        help='Quality of service durability setting')


def list_lines(names_and_types: list[tuple[str, list[str]]], show_types: bool,
               include_hidden: bool) -> list[str]:
    """Format `ros2 topic list` output, sorted by name."""
    return [f'{name} [{", ".join(types)}]' if show_types else name
            for name, types in sorted(names_and_types)
            if include_hidden or not is_hidden(name)]


def list_main(args: argparse.Namespace) -> int | str:
    """Print the topics of the graph."""
    with graph_view(args.no_daemon) as graph:
        graph.settle_graph(args.spin_time)
        lines = list_lines(graph.topic_names_and_types(), args.show_types,
                           args.include_hidden_topics)
    if args.count_topics:
        print(len(lines))
    else:
        for line in lines:
            print(line)
    return 0


def info_text(info: TopicInfo, verbose: bool) -> str:
    """Format `ros2 topic info` as stock does, with -v a block per endpoint.

    Several types print as a Python list, as stock's `'Type: %s' % types` does. With -v every
    line and block ends with a blank line.
    """
    end = '\n\n' if verbose else '\n'
    types: object = info.types[0] if len(info.types) == 1 else info.types
    parts = [f'Type: {types}', f'Publisher count: {info.publisher_count}']
    if verbose:
        parts += [str(endpoint) for endpoint in info.publishers]
    parts.append(f'Subscription count: {info.subscription_count}')
    if verbose:
        parts += [str(endpoint) for endpoint in info.subscriptions]
    return ''.join(part + end for part in parts)


def info_main(args: argparse.Namespace) -> int | str:
    """Print a topic's type and endpoint counts; with -v each endpoint and its QoS."""
    # The name as given, as stock: `ros2 topic info chatter` is an unknown topic.
    with graph_view(args.no_daemon) as graph:
        graph.settle_graph(args.spin_time)
        info = graph.topic_info(args.topic_name)
    if info is None:
        return f"Unknown topic '{args.topic_name}'"
    print(info_text(info, args.verbose), end='')
    return 0


def _message_class(dn: DirectNode, topic: str, given: str | None) -> Any:
    from . import msgyaml

    """Return the class for the topic: the given type or the one the graph knows, waiting."""
    if given is not None:
        return msgyaml.import_type(given)
    types = dn.wait_for_topic_type(topic, DISCOVERY_GRACE_S)
    if not types:
        print(f'WARNING: topic [{topic}] does not appear to be published yet')
        types = dn.wait_for_topic_type(topic, None)
    if len(types) > 1:
        raise RuntimeError(f"Cannot echo topic '{topic}', as it contains more than one type: "
                           f"[{', '.join(types)}]")
    return msgyaml.import_type(types[0])


def echo_main(args: argparse.Namespace) -> int | str:
    """Print each message as YAML followed by '---'."""
    from . import msgyaml

    topic = absolute_name(args.topic_name)
    truncate = None if args.full_length else args.truncate_length
    received: list[bool] = []

    def on_message(msg: Any) -> None:
        print(msgyaml.message_to_yaml(msg, truncate_length=truncate, no_arr=args.no_arr,
                                      no_str=args.no_str, flow_style=args.flow_style),
              end='---\n', flush=True)
        received.append(True)

    with direct_node() as dn:
        msg_class = _message_class(dn, topic, args.message_type)
        qos = adapted_qos((i.qos_profile for i in dn.node.get_publishers_info_by_topic(topic)),
                          args.qos_depth or 5, args.qos_reliability, args.qos_durability)
        dn.node.create_subscription(msg_class, topic, on_message, qos)
        dn.spin_until(lambda: args.once and bool(received), None)
    return 0


@dataclass
class RateMonitor:
    """The statistics of `ros2 topic hz`: receive intervals over a window, reported each second."""

    window_size: int = DEFAULT_WINDOW_SIZE
    times: list[int] = field(default_factory=list)
    msg_t0: int = -1
    msg_tn: int = 0
    last_printed_tn: int = 0

    def add(self, now_ns: int) -> None:
        """Record a message received at now_ns."""
        if self.msg_t0 < 0 or self.msg_t0 > now_ns:
            self.msg_t0 = self.msg_tn = now_ns
            self.times = []
            return
        self.times.append(now_ns - self.msg_tn)
        self.msg_tn = now_ns
        if len(self.times) > self.window_size:
            self.times.pop(0)

    def report(self) -> str | None:
        """Return the report line when a second of new messages has passed, else None."""
        if not self.times:
            return None
        if self.last_printed_tn == 0:
            self.last_printed_tn = self.msg_tn
            return None
        if self.msg_tn < self.last_printed_tn + 1_000_000_000:
            return None
        n = len(self.times)
        mean = sum(self.times) / n
        rate = 1.0 / mean if mean > 0.0 else 0.0
        std_dev = math.sqrt(sum((x - mean) ** 2 for x in self.times) / n)
        self.last_printed_tn = self.msg_tn
        return (f'average rate: {rate * 1e9:.3f}\n'
                f'\tmin: {min(self.times) * 1e-9:.3f}s max: {max(self.times) * 1e-9:.3f}s '
                f'std dev: {std_dev * 1e-9:.5f}s window: {n}')


def hz_main(args: argparse.Namespace) -> int | str:
    """Print the receive rate of a topic about once a second."""
    from rclpy.qos import QoSPresetProfiles

    topic = absolute_name(args.topic_name)
    monitor = RateMonitor(args.window_size)
    with direct_node() as dn:
        msg_class = _message_class(dn, topic, None)
        clock = dn.node.get_clock()
        dn.node.create_subscription(
            msg_class, topic, lambda _data: monitor.add(clock.now().nanoseconds),
            QoSPresetProfiles.SENSOR_DATA.value, raw=True)

        def print_report() -> bool:
            line = monitor.report()
            if line is not None:
                print(line, flush=True)
            return False

        dn.spin_until(print_report, None)
    return 0


def publisher_qos(args: argparse.Namespace) -> QoSProfile:
    """Return the QoS of `ros2 topic pub`: the default profile with the given overrides."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    qos = QoSProfile(depth=args.qos_depth)
    if args.qos_reliability is not None:
        qos.reliability = ReliabilityPolicy[args.qos_reliability.upper()]
    if args.qos_durability is not None:
        qos.durability = DurabilityPolicy[args.qos_durability.upper()]
    return qos


def pub_main(args: argparse.Namespace) -> int | str:
    """Publish a message built from YAML values once, N times or at a rate until Ctrl-C."""
    import yaml

    from . import msgyaml

    times = 1 if args.once else args.times
    wait_matching = (args.wait_matching_subscriptions
                     if args.wait_matching_subscriptions is not None else int(times != 0))
    if args.wait_matching_subscriptions is None and args.max_wait_time_secs is not None:
        return '--max-wait-time-secs option is only effective with --wait-matching-subscriptions'
    msg_class = msgyaml.import_type(args.message_type)
    values = yaml.safe_load(args.values)
    if not isinstance(values, dict):
        return 'The passed value needs to be a dictionary in YAML format'
    msg = msg_class()
    try:
        stamp_setters = msgyaml.set_message_fields(msg, values)
    except Exception as err:  # any bad field or value is reported, as stock does
        return f'Failed to populate field: {err}'
    with direct_node(args.node_name) as dn:
        publisher = dn.node.create_publisher(msg_class, absolute_name(args.topic_name),
                                             publisher_qos(args))
        ticks = 0  # of 0.1 s, as stock: say so once a second
        while publisher.get_subscription_count() < wait_matching:
            if ticks % 10 == 0:
                print(f'Waiting for at least {wait_matching} matching subscription(s)...')
            if args.max_wait_time_secs is not None and ticks * 0.1 >= args.max_wait_time_secs:
                return (f'Timed out waiting for subscribers: Expected {wait_matching} subcribers '
                        f'but only got {publisher.get_subscription_count()} subscribers')
            time.sleep(0.1)
            ticks += 1
        print('publisher: beginning loop')
        count = 0

        def publish() -> None:
            nonlocal count
            stamp = dn.node.get_clock().now().to_msg()
            for setter in stamp_setters:
                setter(stamp)
            count += 1
            if args.print and count % args.print == 0:
                print(f'publishing #{count}: {msg!r}\n', flush=True)
            publisher.publish(msg)

        publish()
        if times != 1:
            timer = dn.node.create_timer(1.0 / args.rate, publish)
            dn.spin_until(lambda: times != 0 and count >= times, None)
            dn.node.destroy_timer(timer)
        time.sleep(args.keep_alive)
    return 0
