"""`ros2 run sbj_bringup foxglove_bridge`: the running graph, live in the Foxglove app.

A Foxglove WebSocket server (the `foxglove-sdk` package) on 127.0.0.1:8765 that
- advertises every topic the `topic_whitelist` admits (/sbj/... and /diagnostics) with its
  ros2msg schema, and forwards each message's CDR bytes from a raw subscription: nothing is
  deserialised or re-serialised, and a topic is subscribed in ROS only while some app
  subscribes to it. The subscriptions belong to a hidden tap node that no executor waits
  on; a timer drains them every `drain_period_s`, because rclpy's executor costs far more
  per wake-up than per message taken (one callback a message cost 29 % of a core at the
  demo's 460 messages/s);
- serves the parameters of the nodes (`/sbj/commander.amplitude_deg`): the app reads and sets
  them through the nodes' own parameter services, so a node's range checks refuse a bad value
  as they refuse `ros2 param set`, and the refusal comes back to the app as an error status;
- offers the /sbj services (the simulator's push among them): the app's CDR request is passed
  to the ROS service and its response returned.

The app's callbacks run on the SDK's threads; whatever creates or destroys ROS entities runs on
the executor's thread (woken through a guard condition), and the callbacks only wait for the
futures of service calls.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
import functools
import importlib
import threading
import time
from typing import Any

import foxglove
from foxglove import Channel, MessageSchema, Schema, Service, ServiceRequest, ServiceSchema
from foxglove.websocket import Capability, ChannelView, Client, ServerListener
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from rclpy.client import Client as RosClient
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_parameter_events,
)
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.subscription import Subscription
from rclpy.task import Future
from sbj_ros.node_main import NAMESPACE, StartupError, released_on_failure, run_node
from sbj_ros.params import declare

from sbj_bringup.bridge_params import (
    ParameterConversionError,
    from_app,
    qualified_name,
    split_qualified_name,
    to_app,
)
from sbj_bringup.bridge_selection import (
    EndpointQos,
    PatternError,
    bridged_service,
    compile_patterns,
    selected,
    subscription_qos,
)
from sbj_bringup.message_schemas import SchemaError, message_schema, service_schemas

DEFAULT_PORT = 8765
DEFAULT_TOPICS = ['^/sbj/.*', '^/diagnostics$']
DEFAULT_PARAMETERS = ['^/sbj/.*']
DEFAULT_SERVICES = ['^/sbj/.*']
#: How long a parameter call to a node may take before the app is told it did not answer.
PARAMETER_TIMEOUT_S = 2.0
#: How long a service call may take; the push service answers at once.
SERVICE_TIMEOUT_S = 5.0


#: Messages taken from one topic in one drain at most (the rest wait for the next).
MAX_DRAINED = 1000


def _never_called(_: bytes) -> None:
    """Do nothing: the tap node's subscriptions are drained, never spun."""


class BridgeCallError(RuntimeError):
    """A call from the app could not be carried out; the message goes back to the app."""


def interface_class(interface_type: str) -> Any:
    """Return the Python class of 'pkg/msg/Name' or 'pkg/srv/Name'."""
    package, kind, name = interface_type.split('/')
    try:
        return getattr(importlib.import_module(f'{package}.{kind}'), name)
    except (ImportError, AttributeError) as err:
        raise SchemaError(f'{interface_type} has no Python module here ({err}); build and '
                          'source the workspace that defines it') from err


def wait_for(future: Future, timeout_s: float, what: str) -> Any:
    """Wait, on a thread other than the executor's, for a future; return its result."""
    done = threading.Event()
    future.add_done_callback(lambda _: done.set())
    if not done.wait(timeout_s):
        future.cancel()
        raise BridgeCallError(f'{what} did not answer within {timeout_s:g} s')
    return future.result()


def endpoint_qos(profile: QoSProfile) -> EndpointQos:
    """Return what the bridge needs of a publisher's offered QoS."""
    return EndpointQos(reliable=profile.reliability == ReliabilityPolicy.RELIABLE,
                       transient_local=profile.durability == DurabilityPolicy.TRANSIENT_LOCAL,
                       depth=int(profile.depth))


def ros_qos(choice: EndpointQos) -> QoSProfile:
    """Return the rclpy profile of the bridge's subscription."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=choice.depth,
        reliability=(ReliabilityPolicy.RELIABLE if choice.reliable
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if choice.transient_local
                    else DurabilityPolicy.VOLATILE))


@dataclass
class BridgedTopic:
    """One topic offered to the app."""

    msgtype: str
    message_class: Any
    channel: Channel
    #: The app clients subscribed to it; the ROS subscription exists while there are any.
    clients: set[int] = field(default_factory=set)
    subscription: Subscription | None = None


@dataclass
class BridgedService:
    """One ROS service offered to the app."""

    srvtype: str
    service_class: Any
    client: RosClient


@dataclass
class ParameterClients:
    """The parameter services of one node, as the bridge calls them."""

    list_client: RosClient
    get_client: RosClient
    set_client: RosClient

    def destroy(self, node: Node) -> None:
        """Remove the clients from the bridge node."""
        for client in (self.list_client, self.get_client, self.set_client):
            node.destroy_client(client)


class _Listener(ServerListener):
    """The app's side of the bridge: the SDK calls these on its own threads."""

    def __init__(self, bridge: FoxgloveBridge) -> None:
        self.bridge = bridge

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self.bridge.app_subscribed(client.id, channel.topic, True)

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        self.bridge.app_subscribed(client.id, channel.topic, False)

    def on_get_parameters(self, client: Client, param_names: list[str],
                          request_id: str | None = None) -> list[foxglove.Parameter]:
        return self.bridge.app_get_parameters(param_names)

    def on_set_parameters(self, client: Client, parameters: list[foxglove.Parameter],
                          request_id: str | None = None) -> list[foxglove.Parameter]:
        return self.bridge.app_set_parameters(parameters)

    def on_parameters_subscribe(self, param_names: list[str]) -> None:
        self.bridge.watch_parameters(param_names, True)

    def on_parameters_unsubscribe(self, param_names: list[str]) -> None:
        self.bridge.watch_parameters(param_names, False)


class FoxgloveBridge(Node):
    """The Foxglove WebSocket server and the ROS side it forwards."""

    @released_on_failure
    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__('foxglove_bridge', namespace=NAMESPACE, **node_kwargs)
        address = declare(self, 'address', '127.0.0.1',
                          'address the WebSocket server listens on (127.0.0.1: this machine '
                          'only; 0.0.0.0 exposes the graph to the network)',
                          read_only=True).value
        port = declare(self, 'port', DEFAULT_PORT,
                       'port of the WebSocket server (0: any free port, the log says which)',
                       low=0, high=65535, read_only=True).value
        drain_period_s = declare(self, 'drain_period_s', 0.02,
                                 'how often the received messages are sent to the app [s] '
                                 '(their log time is when they arrived)', low=0.001, high=0.5,
                                 read_only=True).value
        period_s = declare(self, 'discovery_period_s', 1.0,
                           'how often the graph is looked at for new topics, services and '
                           'nodes [s]', low=0.1, high=60.0, read_only=True).value
        try:
            self._topic_patterns = compile_patterns('topic_whitelist', declare(
                self, 'topic_whitelist', DEFAULT_TOPICS,
                'regular expressions of the topics forwarded', read_only=True).value)
            self._parameter_patterns = compile_patterns('param_whitelist', declare(
                self, 'param_whitelist', DEFAULT_PARAMETERS,
                'regular expressions of the parameters served, as /node.parameter',
                read_only=True).value)
            self._service_patterns = compile_patterns('service_whitelist', declare(
                self, 'service_whitelist', DEFAULT_SERVICES,
                'regular expressions of the services offered', read_only=True).value)
        except PatternError as err:
            raise StartupError(str(err)) from err
        self._lock = threading.Lock()
        self._forwarded_topics: dict[str, BridgedTopic] = {}
        self._offered_services: dict[str, BridgedService] = {}
        self._parameter_nodes: dict[str, ParameterClients] = {}
        self._watched_parameters: set[str] = set()
        #: Names warned about once (a type without a definition, several types on one topic).
        self._warned: set[str] = set()
        self._wake = self.create_guard_condition(self._apply_app_subscriptions)
        self._foxglove = foxglove.Context()
        try:
            self.server = foxglove.start_server(
                name='sbj', host=address, port=port, context=self._foxglove,
                capabilities=[Capability.Parameters, Capability.Services],
                server_listener=_Listener(self), supported_encodings=['cdr'])
        except Exception as err:  # the SDK raises its own error types for a bind failure
            raise StartupError(
                f'cannot listen on {address}:{port} ({err}): is another bridge running? '
                'stop it, or choose a free port with -p port:=N (0: any)') from err
        # Its own arguments only: a remapping of the bridge's name must not rename it too.
        self._taps = Node(f'_{self.get_name()}_taps', namespace=self.get_namespace(),
                          context=self.context, use_global_arguments=False,
                          start_parameter_services=False, enable_rosout=False)
        self.create_subscription(ParameterEvent, '/parameter_events', self._on_parameter_event,
                                 qos_profile_parameter_events)
        self.create_timer(drain_period_s, self._drain)
        self.create_timer(period_s, self._discover)
        self._discover()
        self.get_logger().info(
            f'up: Foxglove WebSocket server at ws://{address}:{self.server.port} (in the '
            f'Foxglove app: Open connection -> Foxglove WebSocket -> ws://{address}:'
            f'{self.server.port}; layout: share/sbj_bringup/config/foxglove_layout.json)')

    @property
    def port(self) -> int:
        """Return the port the server listens on."""
        return int(self.server.port)

    def destroy_node(self) -> None:
        """Stop the server, then the nodes."""
        server = getattr(self, 'server', None)
        if server is not None:
            server.stop()
        taps = getattr(self, '_taps', None)
        if taps is not None:
            taps.destroy_node()
        super().destroy_node()

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    # --- The graph, looked at every discovery period (executor thread) -------------------

    def _discover(self) -> None:
        self._discover_topics()
        self._discover_services()
        self._discover_parameter_nodes()
        self._apply_app_subscriptions()

    def _discover_topics(self) -> None:
        live: dict[str, str] = {}
        for name, types in self.get_topic_names_and_types():
            if not selected(name, self._topic_patterns) or self.count_publishers(name) == 0:
                continue
            if len(types) != 1:
                self._warn_once(name, f'{name} carries {len(types)} types ({", ".join(types)}): '
                                'not forwarded')
                continue
            live[name] = types[0]
        with self._lock:
            for name in [n for n, t in self._forwarded_topics.items() if live.get(n) != t.msgtype]:
                self._drop_topic(name)
            for name, msgtype in live.items():
                if name not in self._forwarded_topics:
                    self._add_topic(name, msgtype)

    def _add_topic(self, name: str, msgtype: str) -> None:
        try:
            schema = message_schema(msgtype)
            message_class = interface_class(f'{msgtype}')
        except SchemaError as err:
            self._warn_once(f'{name} {msgtype}', f'{name} not forwarded: {err}')
            return
        channel = Channel(name, message_encoding='cdr', context=self._foxglove, schema=Schema(
            name=msgtype, encoding='ros2msg', data=schema.encode()))
        self._forwarded_topics[name] = BridgedTopic(msgtype, message_class, channel)

    def _drop_topic(self, name: str) -> None:
        topic = self._forwarded_topics.pop(name)
        if topic.subscription is not None:
            self._taps.destroy_subscription(topic.subscription)
        topic.channel.close()

    def _discover_services(self) -> None:
        live = {name: types[0] for name, types in self.get_service_names_and_types()
                if bridged_service(name, types, self._service_patterns)}
        with self._lock:
            gone = [n for n, s in self._offered_services.items() if live.get(n) != s.srvtype]
            for name in gone:
                self.destroy_client(self._offered_services.pop(name).client)
            if gone:
                self.server.remove_services(gone)
            added = [self._add_service(n, t) for n, t in live.items()
                     if n not in self._offered_services]
        services = [s for s in added if s is not None]
        if services:
            self.server.add_services(services)

    def _add_service(self, name: str, srvtype: str) -> Service | None:
        try:
            request_schema, response_schema = service_schemas(srvtype)
            service_class = interface_class(srvtype)
        except SchemaError as err:
            self._warn_once(f'{name} {srvtype}', f'{name} not offered: {err}')
            return None
        self._offered_services[name] = BridgedService(srvtype, service_class,
                                              self.create_client(service_class, name))
        return Service(name, schema=ServiceSchema(
            srvtype,
            request=MessageSchema(encoding='cdr', schema=Schema(
                name=f'{srvtype}_Request', encoding='ros2msg', data=request_schema.encode())),
            response=MessageSchema(encoding='cdr', schema=Schema(
                name=f'{srvtype}_Response', encoding='ros2msg', data=response_schema.encode()))),
            handler=functools.partial(self.call_service, name))

    def _discover_parameter_nodes(self) -> None:
        own = self.get_fully_qualified_name()
        live = {f'{ns.rstrip("/")}/{n}' for n, ns in self.get_node_names_and_namespaces()
                if not n.startswith('_')} - {own}
        with self._lock:
            for node in set(self._parameter_nodes) - live:
                self._parameter_nodes.pop(node).destroy(self)
            for node in live - set(self._parameter_nodes):
                self._parameter_nodes[node] = ParameterClients(
                    self.create_client(ListParameters, f'{node}/list_parameters'),
                    self.create_client(GetParameters, f'{node}/get_parameters'),
                    self.create_client(SetParameters, f'{node}/set_parameters'))

    # --- Topics: subscribed in ROS while the app subscribes -------------------------------

    def app_subscribed(self, client_id: int, topic: str, subscribed: bool) -> None:
        """Note an app client's (un)subscription; the executor applies it (SDK thread)."""
        with self._lock:
            bridged = self._forwarded_topics.get(topic)
            if bridged is None:
                return
            if subscribed:
                bridged.clients.add(client_id)
            else:
                bridged.clients.discard(client_id)
        self._wake.trigger()

    def _apply_app_subscriptions(self) -> None:
        with self._lock:
            for name, topic in self._forwarded_topics.items():
                if topic.clients and topic.subscription is None:
                    offered = [endpoint_qos(info.qos_profile)
                               for info in self.get_publishers_info_by_topic(name)]
                    topic.subscription = self._taps.create_subscription(
                        topic.message_class, name, _never_called,
                        ros_qos(subscription_qos(offered)), raw=True)
                elif not topic.clients and topic.subscription is not None:
                    self._taps.destroy_subscription(topic.subscription)
                    topic.subscription = None

    def _drain(self) -> None:
        """Send every message received since the last drain to the app, in arrival order."""
        with self._lock:
            tapped = [(t.subscription, t.channel) for t in self._forwarded_topics.values()
                      if t.subscription is not None]
        for subscription, channel in tapped:
            for _ in range(MAX_DRAINED):
                with subscription.handle:
                    taken = subscription.handle.take_message(subscription.msg_type, True)
                if taken is None:
                    break
                cdr, info = taken
                channel.log(cdr, log_time=info.get('received_timestamp') or time.time_ns())

    # --- Services (SDK threads) -----------------------------------------------------------

    def call_service(self, name: str, request: ServiceRequest) -> bytes:
        """Pass an app's CDR request to the ROS service; return the CDR response."""
        with self._lock:
            bridged = self._offered_services.get(name)
        if bridged is None:
            raise BridgeCallError(f'{name} is no longer on the graph')
        if request.encoding != 'cdr':
            raise BridgeCallError(f'{name} takes cdr requests, not {request.encoding}')
        try:
            ros_request = deserialize_message(request.payload, bridged.service_class.Request)
        except Exception as err:  # rclpy raises a bare RuntimeError for bad CDR
            raise BridgeCallError(f'the request is not a CDR {bridged.srvtype} request: '
                                  f'{err}') from err
        if not bridged.client.service_is_ready():
            raise BridgeCallError(f'{name} has no server: is its node running?')
        response = wait_for(bridged.client.call_async(ros_request), SERVICE_TIMEOUT_S, name)
        return bytes(serialize_message(response))

    # --- Parameters (SDK threads) ---------------------------------------------------------

    def _clients_of(self, node: str) -> ParameterClients:
        with self._lock:
            clients = self._parameter_nodes.get(node)
        if clients is None:
            raise BridgeCallError(f'{node} is not on the graph')
        return clients

    def _get(self, node: str, names: Sequence[str]) -> list[ParameterMsg]:
        """Return the node's parameters of these names (all of them if names is empty)."""
        clients = self._clients_of(node)
        if not (clients.list_client.service_is_ready() and clients.get_client.service_is_ready()):
            # A node without parameter services (a player, a recorder) would cost a timeout.
            raise BridgeCallError(f'{node} offers no parameter services')
        if not names:
            listed = wait_for(clients.list_client.call_async(ListParameters.Request()),
                              PARAMETER_TIMEOUT_S, f'{node}/list_parameters')
            names = [n for n in listed.result.names
                     if selected(qualified_name(node, n), self._parameter_patterns)]
        answer = wait_for(clients.get_client.call_async(GetParameters.Request(names=names)),
                          PARAMETER_TIMEOUT_S, f'{node}/get_parameters')
        return [ParameterMsg(name=n, value=v) for n, v in zip(names, answer.values, strict=True)]

    def app_get_parameters(self, names: Sequence[str]) -> list[foxglove.Parameter]:
        """Return the parameters the app asks for (all served ones for an empty list)."""
        wanted = self._by_node(names)
        if not names:
            with self._lock:
                wanted = {node: [] for node in self._parameter_nodes}
        found = []
        for node, node_names in wanted.items():
            try:
                found += [to_app(qualified_name(node, p.name), p.value)
                          for p in self._get(node, node_names)]
            except BridgeCallError as err:
                if names:  # asked by name: say why it is missing; a full listing skips quietly
                    self._status_error(f'cannot read parameters of {node}: {err}')
        return found

    def app_set_parameters(self, parameters: Sequence[foxglove.Parameter]
                       ) -> list[foxglove.Parameter]:
        """Set what the app sends through each node's set_parameters; return the values now.

        A value the node (or the conversion) refuses leaves the parameter as it was and
        comes back to the app as an error status naming the parameter and the reason.
        """
        requested = {p.name: p for p in parameters}
        for node, node_names in self._by_node(list(requested)).items():
            try:
                current = {p.name: p.value for p in self._get(node, node_names)}
            except BridgeCallError as err:
                self._status_error(f'cannot set parameters of {node}: {err}')
                continue
            changes = []
            for name in node_names:
                qualified = qualified_name(node, name)
                try:
                    changes.append(ParameterMsg(name=name, value=from_app(
                        requested[qualified].get_value(), current[name].type)))
                except ParameterConversionError as err:
                    self._status_error(f'{qualified} not set: {err}')
            if changes:
                self._set(node, changes)
        return self.app_get_parameters(list(requested))

    def _set(self, node: str, changes: list[ParameterMsg]) -> None:
        clients = self._clients_of(node)
        try:
            answer = wait_for(clients.set_client.call_async(
                SetParameters.Request(parameters=changes)), PARAMETER_TIMEOUT_S,
                f'{node}/set_parameters')
        except BridgeCallError as err:
            self._status_error(f'cannot set parameters of {node}: {err}')
            return
        for change, result in zip(changes, answer.results, strict=True):
            if not result.successful:
                self._status_error(f'{qualified_name(node, change.name)} not set: '
                                   f'{result.reason or "refused by the node"}')

    def _by_node(self, names: Sequence[str]) -> dict[str, list[str]]:
        """Group app parameter names by node, dropping (with an error) what is not served."""
        grouped: dict[str, list[str]] = {}
        for name in names:
            try:
                node, parameter = split_qualified_name(name)
            except ValueError as err:
                self._status_error(str(err))
                continue
            if not selected(name, self._parameter_patterns):
                self._status_error(f'{name} is not served (param_whitelist)')
                continue
            grouped.setdefault(node, []).append(parameter)
        return grouped

    def _status_error(self, text: str) -> None:
        self.get_logger().warning(text)
        self.server.publish_status(text, foxglove.StatusLevel.Error)

    def watch_parameters(self, names: Sequence[str], watched: bool) -> None:
        """Note the parameters the app wants updates of (SDK thread)."""
        with self._lock:
            if watched:
                self._watched_parameters.update(names)
            else:
                self._watched_parameters.difference_update(names)

    def _on_parameter_event(self, event: ParameterEvent) -> None:
        with self._lock:
            watched = set(self._watched_parameters)
        if not watched:
            return
        changed = [to_app(qualified_name(event.node, p.name), p.value)
                   for p in (*event.new_parameters, *event.changed_parameters)
                   if qualified_name(event.node, p.name) in watched]
        if changed:
            self.server.publish_parameter_values(changed)


def main(args: Sequence[str] | None = None) -> int:
    """Run the bridge until SIGINT."""
    return run_node(FoxgloveBridge, args)
