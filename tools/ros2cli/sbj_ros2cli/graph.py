"""The ROS side shared by the verbs: the graph through the daemon or a node of their own."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
import os
import time
from typing import TYPE_CHECKING, Any, Protocol

from .errors import Ros2CliError

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile

# A fresh process on ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST usually sees the graph within
# 0.5 s but now and then needs 2-3 s (the running participants re-announce every 3 s).
DISCOVERY_GRACE_S = 3.0
POLL_S = 0.05
# The graph counts as discovered once it has not changed for this long (with --spin-time).
STABLE_S = 0.3
SPIN_TIME_HELP = ('Spin time in seconds to wait for discovery (only applies when not using an '
                  'already running daemon; default: until the graph is complete, 3.5 s)')
#: rmw's RMW_DURATION_INFINITE [ns], which rclpy's Duration prints as 'Infinite'.
INFINITE_NS = 2**63 - 1

#: rmw's node name of an endpoint discovered before the node that owns it.
UNKNOWN_NODE_NAME = '_NODE_NAME_UNKNOWN_'

NamesAndTypes = list[tuple[str, list[str]]]


@dataclass(frozen=True)
class EndpointInfo:
    """One publisher or subscription of a topic as plain data (the daemon sends it as a dict).

    str() is the block rclpy's TopicEndpointInfo prints, which `ros2 topic info -v` shows.
    """

    node_name: str
    node_namespace: str
    topic_type: str
    topic_type_hash: str  # 'RIHS01_<64 hex digits>' or 'INVALID'
    endpoint_type: str  # 'PUBLISHER', 'SUBSCRIPTION' or 'INVALID'
    gid: tuple[int, ...]
    reliability: str  # the policies by their enum names, as rclpy prints them
    history: str
    depth: int
    durability: str
    lifespan_ns: int
    deadline_ns: int
    liveliness: str
    liveliness_lease_duration_ns: int

    @classmethod
    def from_rclpy(cls, info: Any) -> EndpointInfo:
        """Take the fields of an rclpy TopicEndpointInfo."""
        qos = info.qos_profile
        return cls(
            node_name=info.node_name, node_namespace=info.node_namespace,
            topic_type=info.topic_type, topic_type_hash=str(info.topic_type_hash),
            endpoint_type=info.endpoint_type.name, gid=tuple(info.endpoint_gid),
            reliability=qos.reliability.name, history=qos.history.name, depth=qos.depth,
            durability=qos.durability.name, lifespan_ns=qos.lifespan.nanoseconds,
            deadline_ns=qos.deadline.nanoseconds, liveliness=qos.liveliness.name,
            liveliness_lease_duration_ns=qos.liveliness_lease_duration.nanoseconds)

    def __str__(self) -> str:
        """Return the lines of rclpy's TopicEndpointInfo.__str__, joined by newlines."""
        history = (f'{self.history} ({self.depth})' if self.history == 'KEEP_LAST'
                   else self.history)
        return '\n'.join([
            f'Node name: {self.node_name}',
            f'Node namespace: {self.node_namespace}',
            f'Topic type: {self.topic_type}',
            f'Topic type hash: {self.topic_type_hash}',
            f'Endpoint type: {self.endpoint_type}',
            f"GID: {'.'.join(format(x, '02x') for x in self.gid)}",
            'QoS profile:',
            f'  Reliability: {self.reliability}',
            f'  History (Depth): {history}',
            f'  Durability: {self.durability}',
            f'  Lifespan: {duration_text(self.lifespan_ns)}',
            f'  Deadline: {duration_text(self.deadline_ns)}',
            f'  Liveliness: {self.liveliness}',
            f'  Liveliness lease duration: {duration_text(self.liveliness_lease_duration_ns)}',
        ])


def duration_text(nanoseconds: int) -> str:
    """Print a duration as rclpy's Duration does: 'Infinite' or 'N nanoseconds'."""
    return 'Infinite' if nanoseconds == INFINITE_NS else f'{nanoseconds} nanoseconds'


@dataclass(frozen=True)
class TopicInfo:
    """What `ros2 topic info` prints of a topic."""

    types: list[str]
    publisher_count: int
    subscription_count: int
    publishers: list[EndpointInfo] = field(default_factory=list)
    subscriptions: list[EndpointInfo] = field(default_factory=list)

    def to_plain(self) -> dict[str, Any]:
        """Return the info as dicts, lists and numbers (what crosses the daemon's socket)."""
        return asdict(self)

    @classmethod
    def from_plain(cls, plain: dict[str, Any]) -> TopicInfo:
        """Rebuild the info from to_plain()."""
        def endpoints(key: str) -> list[EndpointInfo]:
            return [EndpointInfo(**{**e, 'gid': tuple(e['gid'])}) for e in plain[key]]

        return cls(list(plain['types']), plain['publisher_count'], plain['subscription_count'],
                   endpoints('publishers'), endpoints('subscriptions'))


@dataclass(frozen=True)
class NodeInfo:
    """What `ros2 node info` prints of a node: names and types of its endpoints, all of them."""

    count: int  # nodes on the graph with exactly this full name (stock warns when > 1)
    subscribers: NamesAndTypes
    publishers: NamesAndTypes
    service_servers: NamesAndTypes
    service_clients: NamesAndTypes
    action_servers: NamesAndTypes
    action_clients: NamesAndTypes

    def to_plain(self) -> dict[str, Any]:
        """Return the info as dicts, lists and numbers (what crosses the daemon's socket)."""
        return asdict(self)

    @classmethod
    def from_plain(cls, plain: dict[str, Any]) -> NodeInfo:
        """Rebuild the info from to_plain()."""
        def sections(key: str) -> NamesAndTypes:
            return [(name, list(types)) for name, types in plain[key]]

        return cls(plain['count'], *(sections(key) for key in NODE_INFO_SECTIONS))


#: The sections of NodeInfo in the order `ros2 node info` prints them.
NODE_INFO_SECTIONS = ('subscribers', 'publishers', 'service_servers', 'service_clients',
                      'action_servers', 'action_clients')


def collect_topic_info(node: Node, topic: str) -> TopicInfo | None:
    """Ask rclpy's graph about a topic (hidden ones too, as stock); None when it is unknown."""
    types = next((list(t) for n, t in node.get_topic_names_and_types() if n == topic), None)
    if types is None:
        return None
    return TopicInfo(
        types, node.count_publishers(topic), node.count_subscribers(topic),
        [EndpointInfo.from_rclpy(i) for i in node.get_publishers_info_by_topic(topic)],
        [EndpointInfo.from_rclpy(i) for i in node.get_subscriptions_info_by_topic(topic)])


def collect_node_info(node: Node, name: str) -> NodeInfo | None:
    """Ask rclpy's graph about the node with full name `name`; None when there is none.

    The names come sorted, as rcl's graph cache keeps them.
    """
    from rclpy.action.graph import (
        get_action_client_names_and_types_by_node,
        get_action_server_names_and_types_by_node,
    )
    from rclpy.node import NodeNameNonExistentError

    count = [full_name(n, ns) for n, ns in node.get_node_names_and_namespaces()].count(name)
    if count == 0:
        return None
    namespace, _, base = name.rpartition('/')
    namespace = namespace or '/'
    try:
        found = [
            node.get_subscriber_names_and_types_by_node(base, namespace),
            node.get_publisher_names_and_types_by_node(base, namespace),
            node.get_service_names_and_types_by_node(base, namespace),
            node.get_client_names_and_types_by_node(base, namespace),
            get_action_server_names_and_types_by_node(node, base, namespace),
            get_action_client_names_and_types_by_node(node, base, namespace)]
    except NodeNameNonExistentError:  # it left the graph between the two questions
        return None
    return NodeInfo(count, *([(n, list(t)) for n, t in sorted(section)] for section in found))


class GraphView(Protocol):
    """What the verbs ask of the graph: DirectNode (their own node) or DaemonView."""

    @property
    def own_name(self) -> str:
        """Return the full name of the command's own node ('' if it has none on the graph)."""

    def node_names(self, include_hidden: bool = False) -> list[str]:
        """Return the full names of the nodes, sorted."""

    def topic_names_and_types(self) -> list[tuple[str, list[str]]]:
        """Return the topics with their types."""

    def service_names_and_types(self) -> list[tuple[str, list[str]]]:
        """Return the services with their types."""

    def topic_info(self, topic: str) -> TopicInfo | None:
        """Return the types and endpoints of a topic; None when the graph has no such topic."""

    def node_info(self, name: str) -> NodeInfo | None:
        """Return the endpoints of the node with this full name; None when there is none."""

    def settle_graph(self, spin_time_s: float | None) -> None:
        """Wait until the graph is complete (None) or as --spin-time says."""

    def wait_for_node(self, name: str, timeout_s: float, include_hidden: bool = True
                      ) -> bool:
        """Wait up to timeout_s for the node; return whether it is on the graph."""

    def call(self, srv_type: Any, name: str, request: Any, timeout_s: float | None = None,
             *, resend_after_s: float | None = None) -> Any:
        """Call a service; return its response (raise Ros2CliError on a timeout)."""


@dataclass
class DirectNode:
    """A node in its own context with an executor, for one command."""

    context: Context
    node: Node
    executor: SingleThreadedExecutor
    started: float  # time.monotonic() at the node's creation

    def spin_until(self, condition: Callable[[], bool], timeout_s: float | None) -> bool:
        """Spin until condition() holds; False when timeout_s ran out first."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not condition():
            if deadline is not None and time.monotonic() >= deadline:
                return False
            self.executor.spin_once(timeout_sec=POLL_S)
        return True

    @property
    def own_name(self) -> str:
        """Return the full name of this command's own node."""
        return self.node.get_fully_qualified_name()

    def node_names(self, include_hidden: bool = False) -> list[str]:
        """Return the full names of the nodes in the graph, sorted."""
        return _node_names(self.node.get_node_names_and_namespaces(), include_hidden)

    def topic_names_and_types(self) -> list[tuple[str, list[str]]]:
        """Return the topics of the graph with their types."""
        return self.node.get_topic_names_and_types()

    def service_names_and_types(self) -> list[tuple[str, list[str]]]:
        """Return the services of the graph with their types."""
        return self.node.get_service_names_and_types()

    def topic_info(self, topic: str) -> TopicInfo | None:
        """Return the types and endpoints of a topic; None when it is unknown."""
        return collect_topic_info(self.node, topic)

    def node_info(self, name: str) -> NodeInfo | None:
        """Return the endpoints of the node with this full name; None when there is none."""
        return collect_node_info(self.node, name)

    def wait_for_node(self, name: str, timeout_s: float, include_hidden: bool = True) -> bool:
        """Poll the graph for the node, allowing for slow discovery."""
        return self.spin_until(
            lambda: name in self.node_names(include_hidden), timeout_s + DISCOVERY_GRACE_S)

    def settle_graph(self, spin_time_s: float | None) -> None:
        """Spin for discovery until the graph is complete (spin_time_s None), or the old way.

        None: COMPLETE_AFTER_S from the node's start, one announcement period of every
        running participant and the endpoints' exchange; a shorter wait can miss whole
        nodes (measured: 1.6-3.8 s for some of four). Given: at least spin_time_s, then until
        the graph stops changing, giving up after DISCOVERY_GRACE_S more.
        """
        from .daemon import COMPLETE_AFTER_S

        if spin_time_s is None:
            left = COMPLETE_AFTER_S - (time.monotonic() - self.started)
            if left > 0:
                self.spin_until(lambda: False, left)
            return
        own = self.node.get_fully_qualified_name()
        started = time.monotonic()
        last: tuple[object, ...] = ()
        changed = started

        def settled() -> bool:
            nonlocal last, changed
            now = time.monotonic()
            snapshot = (tuple(self.node_names(include_hidden=True)),
                        tuple(sorted(n for n, _ in self.node.get_topic_names_and_types())),
                        tuple(sorted(n for n, _ in self.node.get_service_names_and_types())))
            if snapshot != last:
                last, changed = snapshot, now
            others = [n for n in snapshot[0] if n != own]
            if now - started >= spin_time_s + DISCOVERY_GRACE_S:
                return True
            return now - started >= spin_time_s and bool(others) and now - changed >= STABLE_S

        self.spin_until(settled, None)

    def topic_types(self, topic: str) -> list[str]:
        """Return the types the graph knows for a topic (empty when unknown)."""
        return next((t for n, t in self.node.get_topic_names_and_types() if n == topic), [])

    def wait_for_topic_type(self, topic: str, timeout_s: float | None) -> list[str]:
        """Poll the graph until the topic has a type; [] on timeout."""
        found: list[str] = []

        def known() -> bool:
            found[:] = self.topic_types(topic)
            return bool(found)

        self.spin_until(known, timeout_s)
        return found

    def call(self, srv_type: Any, name: str, request: Any,
             timeout_s: float | None = None, *, resend_after_s: float | None = None) -> Any:
        """Call a service once its server is up; raise Ros2CliError on timeout or failure.

        resend_after_s (idempotent requests only: the parameter services) sends the request
        again when no answer came that long: a fresh process's request or answer can be lost
        while discovery is still matching the service's two topics, and then the call would
        wait for ever (seen on a loaded machine: `param set` hung for 60 s, the node never saw
        the request).
        """
        client = self.node.create_client(srv_type, name)
        try:
            if not self.spin_until(client.service_is_ready, 5.0 + DISCOVERY_GRACE_S):
                raise Ros2CliError('Wait for service timed out')
            deadline = None if timeout_s is None else time.monotonic() + timeout_s
            future = client.call_async(request)
            while True:
                wait = resend_after_s
                if deadline is not None:
                    left = max(0.0, deadline - time.monotonic())
                    wait = left if wait is None else min(wait, left)
                if self.spin_until(future.done, wait):
                    break
                if resend_after_s is None or (deadline is not None
                                              and time.monotonic() >= deadline):
                    raise Ros2CliError(f"Timed out waiting for the response of '{name}'")
                client.remove_pending_request(future)
                future = client.call_async(request)
            if future.exception() is not None:
                raise Ros2CliError(
                    f"Exception while calling service of node '{name}': {future.exception()}")
            return future.result()
        finally:
            self.node.destroy_client(client)


@contextmanager
def direct_node(name: str | None = None) -> Iterator[DirectNode]:
    """Yield a hidden node in a fresh context; shut it down afterwards.

    No rclpy signal handlers: Ctrl-C raises KeyboardInterrupt, which the entry point turns into
    exit code 2 as ros2cli does.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    started = time.monotonic()
    context = Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = Node(name or f'_ros2cli_{os.getpid()}', context=context,
                start_parameter_services=False)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield DirectNode(context, node, executor, started)
    finally:
        executor.shutdown(timeout_sec=0.1)
        node.destroy_node()
        rclpy.try_shutdown(context=context)


class DaemonView:
    """The graph as the daemon knows it (sbj_ros2cli.daemon): complete, and at once."""

    def __init__(self, client: Any) -> None:
        self._client = client
        self._graph: dict[str, Any] | None = None

    def _request(self, kind: str, *args: Any) -> Any:
        try:
            return self._client.request(kind, *args)
        except Ros2CliError as err:
            if str(err).startswith('unknown daemon request'):
                raise Ros2CliError(f'{err}: the running ros2 daemon is older than this ros2 '
                                   'command; run `ros2 daemon stop` and try again') from err
            raise

    def _snapshot(self, fresh: bool = False) -> dict[str, Any]:
        if self._graph is None or fresh:
            self._graph = self._request('graph')
        return self._graph

    #: No node of this command's own on the graph (the daemon's is listed, hidden, as stock).
    own_name = ''

    def node_names(self, include_hidden: bool = False) -> list[str]:
        """Return the full names of the nodes in the graph, sorted."""
        return _node_names(self._snapshot()['nodes'], include_hidden)

    def topic_names_and_types(self) -> list[tuple[str, list[str]]]:
        """Return the topics of the graph with their types."""
        return [(n, list(t)) for n, t in self._snapshot()['topics']]

    def service_names_and_types(self) -> list[tuple[str, list[str]]]:
        """Return the services of the graph with their types."""
        return [(n, list(t)) for n, t in self._snapshot()['services']]

    def topic_info(self, topic: str) -> TopicInfo | None:
        """Ask the daemon about a topic; None when it is unknown."""
        plain = self._request('topic_info', topic)
        return None if plain is None else TopicInfo.from_plain(plain)

    def node_info(self, name: str) -> NodeInfo | None:
        """Ask the daemon about a node; None when there is none of that name."""
        plain = self._request('node_info', name)
        return None if plain is None else NodeInfo.from_plain(plain)

    def settle_graph(self, spin_time_s: float | None) -> None:
        """Nothing to wait for: the daemon answers only once its graph is complete.

        The next question fetches a fresh graph (the info verbs ask for no graph at all).
        """
        self._graph = None

    def wait_for_node(self, name: str, timeout_s: float, include_hidden: bool = True) -> bool:
        """Ask the daemon until it knows the node, for timeout_s and one announcement period.

        A node that started a moment ago can take up to the period to be discovered.
        """
        from .daemon import COMPLETE_AFTER_S

        deadline = time.monotonic() + timeout_s + COMPLETE_AFTER_S
        while name not in _node_names(self._snapshot(fresh=True)['nodes'], include_hidden):
            if time.monotonic() >= deadline:
                return False
            time.sleep(POLL_S)
        return True

    def call(self, srv_type: Any, name: str, request: Any, timeout_s: float | None = None,
             *, resend_after_s: float | None = None) -> Any:
        """Have the daemon call the service; return the response (as DirectNode.call)."""
        from rclpy.serialization import deserialize_message, serialize_message

        module = srv_type.__module__.split('.')
        type_name = f'{module[0]}/{module[1]}/{srv_type.__name__}'
        answer = self._client.request('call', type_name, name, serialize_message(request),
                                      5.0 + DISCOVERY_GRACE_S, timeout_s, resend_after_s)
        return deserialize_message(answer, srv_type.Response)


@contextmanager
def graph_view(no_daemon: bool = False) -> Iterator[GraphView]:
    """Yield the graph through the daemon (started if need be), or a node of this command's.

    no_daemon, or a daemon that cannot start (the reason goes to stderr), gives the node of
    its own, which waits COMPLETE_AFTER_S for a complete graph.
    """
    if not no_daemon:
        from . import daemon

        try:
            client = daemon.connect_or_start()
        except Ros2CliError as err:
            import sys

            print(f'WARNING: {err}; going on without the daemon', file=sys.stderr)
        else:
            try:
                yield DaemonView(client)
            finally:
                client.close()
            return
    with direct_node() as dn:
        yield dn


def _node_names(names_and_namespaces: Iterable[tuple[str, str]],
                include_hidden: bool) -> list[str]:
    names = {full_name(name, namespace) for name, namespace in names_and_namespaces}
    return sorted(n for n in names if include_hidden or not is_hidden_node(n))


def full_name(name: str, namespace: str) -> str:
    """Join a node's namespace and name into its full name."""
    return f"{namespace.rstrip('/')}/{name}"


def absolute_name(name: str) -> str:
    """Give a node or topic name a leading slash, as ros2cli does."""
    return name if name.startswith('/') else f'/{name}'


def is_hidden(name: str) -> bool:
    """Tell whether any token of a topic or service name starts with an underscore."""
    return any(token.startswith('_') for token in name.split('/'))


def is_hidden_node(name: str) -> bool:
    """Tell whether a node is hidden: its own name (not its namespace) starts with '_'.

    Stock's rule for nodes; topics and services are hidden by any token (is_hidden).
    """
    return name.rpartition('/')[2].startswith('_')


def adapted_qos(offered: Iterable[QoSProfile], depth: int,
                reliability: str | None = None, durability: str | None = None) -> QoSProfile:
    """Choose a subscription QoS that matches every publisher, as ros2 topic echo does.

    Start from the sensor-data preset (best effort, volatile); ask for RELIABLE or TRANSIENT_LOCAL
    only when every publisher offers it. Explicit choices override.
    """
    from rclpy.qos import (
        DurabilityPolicy,
        QoSProfile,
        ReliabilityPolicy,
        qos_profile_sensor_data,
    )

    profiles = list(offered)
    qos = QoSProfile(depth=depth, reliability=qos_profile_sensor_data.reliability,
                     durability=qos_profile_sensor_data.durability)
    if profiles and all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles):
        qos.reliability = ReliabilityPolicy.RELIABLE
    if profiles and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles):
        qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    if reliability is not None:
        qos.reliability = ReliabilityPolicy[reliability.upper()]
    if durability is not None:
        qos.durability = DurabilityPolicy[durability.upper()]
    return qos
