"""The Foxglove bridge as the Foxglove app uses it: a WebSocket client of foxglove.sdk.v1.

The graph (sim, tables, deviation, commander) and the bridge run as `ros2 run` processes; the
test speaks the protocol itself (JSON control messages, binary data frames), decodes the
payloads with rosbags from the schemas the bridge advertised, and compares them with what a
ROS subscriber of its own received from the sim.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
import json
from pathlib import Path
import re
import struct
import threading
import time
from typing import Any

from graph_harness import Graph, Observer, build_tables, observed_graph, start_planner
import pytest

pytestmark = [pytest.mark.ros]

websockets_sync = pytest.importorskip('websockets.sync.client',
                                      reason='pip install websockets (requirements/python.in)')

SUBPROTOCOL = 'foxglove.sdk.v1'
#: Binary opcodes of the protocol: server -> client.
MESSAGE_DATA = 0x01
SERVICE_CALL_RESPONSE = 0x03
#: Client -> server.
SERVICE_CALL_REQUEST = 0x02


@dataclass
class AppClient:
    """A minimal Foxglove app: keeps what the server sends, sorted by kind."""

    ws: Any
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)
    services: dict[str, dict[str, Any]] = field(default_factory=dict)
    json_messages: list[dict[str, Any]] = field(default_factory=list)
    data: dict[int, list[bytes]] = field(default_factory=dict)
    responses: dict[int, bytes] = field(default_factory=dict)

    def pump(self, until: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Receive until the condition holds; fail naming what did not come."""
        deadline = time.monotonic() + timeout_s
        while not until():
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f'timed out after {timeout_s} s waiting for {what}; '
                                     f'last JSON: {self.json_messages[-5:]}')
            try:
                message = self.ws.recv(timeout=min(left, 0.5))
            except TimeoutError:
                continue
            self._keep(message)

    def _keep(self, message: str | bytes) -> None:
        if isinstance(message, str):
            parsed = json.loads(message)
            self.json_messages.append(parsed)
            if parsed['op'] == 'advertise':
                self.channels.update({c['topic']: c for c in parsed['channels']})
            elif parsed['op'] == 'advertiseServices':
                self.services.update({s['name']: s for s in parsed['services']})
            return
        opcode = message[0]
        if opcode == MESSAGE_DATA:
            subscription, = struct.unpack_from('<I', message, 1)
            self.data.setdefault(subscription, []).append(message[13:])
        elif opcode == SERVICE_CALL_RESPONSE:
            _, call_id, encoding_length = struct.unpack_from('<III', message, 1)
            self.responses[call_id] = message[13 + encoding_length:]

    def send(self, op: str, **fields: Any) -> None:
        """Send one JSON control message."""
        self.ws.send(json.dumps({'op': op, **fields}))

    def answer(self, request_id: str, timeout_s: float = 15.0) -> dict[str, Any]:
        """Wait for the parameterValues answering a request id."""
        found: list[dict[str, Any]] = []

        def arrived() -> bool:
            found[:] = [m for m in self.json_messages
                        if m['op'] == 'parameterValues' and m.get('id') == request_id]
            return bool(found)
        self.pump(arrived, timeout_s, f'the parameterValues of request {request_id}')
        return {p['name']: p.get('value') for p in found[0]['parameters']}

    def statuses_since(self, index: int) -> list[str]:
        """Return the error status messages received after the index-th JSON message."""
        return [m['message'] for m in self.json_messages[index:]
                if m['op'] == 'status' and m['level'] == 2]

    def call(self, service: str, call_id: int, payload: bytes) -> None:
        """Call an advertised service with a CDR payload."""
        encoding = b'cdr'
        self.ws.send(struct.pack('<BIII', SERVICE_CALL_REQUEST, self.services[service]['id'],
                                 call_id, len(encoding)) + encoding + payload)


def schema_typestore(channel_or_schema: str, name: str) -> Any:
    """Return a rosbags type store made from an advertised ros2msg schema only."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(channel_or_schema, name))
    return store


def as_plain(message: Any) -> Any:
    """Return a rosbags message as nested builtins (numpy arrays as lists) for comparison."""
    import numpy as np

    if hasattr(message, '__dataclass_fields__'):
        return {k: as_plain(getattr(message, k)) for k in message.__dataclass_fields__}
    if isinstance(message, np.ndarray):
        return message.tolist()
    if isinstance(message, list):
        return [as_plain(m) for m in message]
    return message


class RawTap:
    """Raw subscriptions of the test's own node: the bytes the graph really published."""

    def __init__(self, observer: Observer) -> None:
        from sbj_ros.qos import MARKER_QOS, STATE_QOS
        from sensor_msgs.msg import JointState
        from visualization_msgs.msg import MarkerArray

        self.lock = threading.Lock()
        self.seen: dict[str, set[bytes]] = {'/sbj/joint_states': set(), '/sbj/markers': set()}
        for topic, kind, qos in (('/sbj/joint_states', JointState, STATE_QOS),
                                 ('/sbj/markers', MarkerArray, MARKER_QOS)):
            observer.node.create_subscription(kind, topic, self._keep(topic), qos, raw=True)

    def _keep(self, topic: str) -> Callable[[bytes], None]:
        def keep(data: bytes) -> None:
            with self.lock:
                self.seen[topic].add(bytes(data))
        return keep

    def has(self, topic: str, payload: bytes) -> bool:
        with self.lock:
            return payload in self.seen[topic]


def bridge_port(graph: Graph) -> int:
    """Wait for the bridge's start-up line and return the port it names."""
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        found = re.search(r'WebSocket server at ws://127\.0\.0\.1:(\d+)', graph.log('bridge'))
        if found:
            return int(found.group(1))
        assert graph.procs['bridge'].poll() is None, graph.log('bridge')
        time.sleep(0.05)
    raise AssertionError(f'the bridge did not come up:\n{graph.log("bridge")}')


@pytest.fixture
def bridged_graph(tmp_path: Path) -> Iterator[tuple[Graph, Observer, AppClient, RawTap]]:
    """The juggling graph with the bridge on a free port, and an app client connected."""
    build_tables([20.0, 21.0])
    with observed_graph(tmp_path) as (graph, observer):
        tap = RawTap(observer)
        graph.start('sim', 'sbj_sim', 'sim_node')
        start_planner(graph, [20.0, 21.0])
        graph.start('bridge', 'sbj_bringup', 'foxglove_bridge', '-p', 'port:=0')
        port = bridge_port(graph)
        with websockets_sync.connect(f'ws://127.0.0.1:{port}', subprotocols=[SUBPROTOCOL],
                                     max_size=None, open_timeout=20) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            yield graph, observer, AppClient(ws), tap


def test_the_app_receives_the_sims_messages_byte_for_byte(
        bridged_graph: tuple[Graph, Observer, AppClient, RawTap]) -> None:
    from rosbags.typesys import Stores, get_typestore

    _, observer, app, tap = bridged_graph
    wanted = {'/sbj/joint_states': 'sensor_msgs/msg/JointState',
              '/sbj/markers': 'visualization_msgs/msg/MarkerArray'}
    app.pump(lambda: set(wanted) <= set(app.channels), 30.0,
             'the advertisements of /sbj/joint_states and /sbj/markers')
    subscriptions = {}
    for number, (topic, msgtype) in enumerate(wanted.items(), start=1):
        channel = app.channels[topic]
        assert (channel['encoding'], channel['schemaEncoding'], channel['schemaName']) == \
            ('cdr', 'ros2msg', msgtype)
        subscriptions[topic] = number
    app.send('subscribe', subscriptions=[{'id': n, 'channelId': app.channels[t]['id']}
                                         for t, n in subscriptions.items()])
    app.pump(lambda: len(app.data.get(1, [])) >= 50 and len(app.data.get(2, [])) >= 3, 30.0,
             '50 joint states and 3 marker arrays through the bridge')
    # Every payload is bytes the sim published (seen by the test's own raw subscriber), and
    # decodes, with nothing but the advertised schema, into the message the sim published.
    for topic, msgtype in wanted.items():
        store = schema_typestore(app.channels[topic]['schema'], msgtype)
        payloads = app.data[subscriptions[topic]]
        observer.wait_for(lambda t=topic, p=payloads: all(tap.has(t, b) for b in p[:-2]), 10.0,
                          f'the test subscriber to have seen every {topic} payload')
        reference_store = get_typestore(Stores.ROS2_JAZZY)
        for payload in payloads[:-2]:
            assert as_plain(store.deserialize_cdr(payload, msgtype)) == \
                as_plain(reference_store.deserialize_cdr(payload, msgtype))
    markers = schema_typestore(app.channels['/sbj/markers']['schema'], wanted['/sbj/markers'])
    assert markers.deserialize_cdr(app.data[2][0], wanted['/sbj/markers']).markers
    app.send('unsubscribe', subscriptionIds=list(subscriptions.values()))


def test_amplitude_deg_set_from_the_app_changes_the_commanders_target(
        bridged_graph: tuple[Graph, Observer, AppClient, RawTap]) -> None:
    graph, observer, app, _ = bridged_graph
    name = '/sbj/commander.amplitude_deg'
    observer.wait_for(lambda: observer.status() is not None, 30.0, 'a commander status', graph)
    # The commander is on the graph once the bridge has listed it (its discovery period).
    for attempt in range(60):
        app.send('getParameters', parameterNames=[name], id=f'get{attempt}')
        if app.answer(f'get{attempt}').get(name) == 20.0:
            break
        time.sleep(0.5)
    else:
        raise AssertionError(f'the bridge never served {name}')
    app.send('getParameters', parameterNames=[], id='all')
    everything = app.answer('all')
    assert everything[name] == 20.0 and '/sbj/sim.ball' in everything, sorted(everything)

    app.send('setParameters', parameters=[{'name': name, 'value': 21}], id='set21')
    assert app.answer('set21') == {name: 21.0}
    observer.wait_for(lambda: observer.status().target_amplitude_deg == 21.0, 15.0,
                      "the commander's target to become 21 deg", graph)

    # Refused by the commander (outside its tables), and refused by type: nothing changes.
    for request, value in (('set99', 99.0), ('setabc', 'abc')):
        before = len(app.json_messages)
        app.send('setParameters', parameters=[{'name': name, 'value': value}], id=request)
        assert app.answer(request) == {name: 21.0}
        errors = app.statuses_since(before)
        assert any(e.startswith(f'{name} not set:') for e in errors), errors
    assert all(s.target_amplitude_deg in (20.0, 21.0) for _, s in observer.statuses)
    assert observer.status().target_amplitude_deg == 21.0


def test_the_push_service_is_offered_and_answers(
        bridged_graph: tuple[Graph, Observer, AppClient, RawTap]) -> None:
    from rclpy.serialization import deserialize_message, serialize_message
    from sbj_interfaces.srv import ApplyPush

    _, _, app, _ = bridged_graph
    service = '/sbj/sim/apply_push'
    app.pump(lambda: service in app.services, 30.0, f'the advertisement of {service}')
    assert app.services[service]['type'] == 'sbj_interfaces/srv/ApplyPush'
    request = ApplyPush.Request(delta_phi=1e-5, delta_phi_dot=0.0)
    app.call(service, 7, bytes(serialize_message(request)))
    app.pump(lambda: 7 in app.responses, 15.0, 'the push response')
    answer = deserialize_message(app.responses[7], ApplyPush.Response)
    assert answer.success, answer.message
    # A payload that is no ApplyPush request comes back as a failure that says so.
    app.call(service, 8, b'\x00\x01')
    app.pump(lambda: any(m['op'] == 'serviceCallFailure' and m['callId'] == 8
                         for m in app.json_messages), 15.0, 'the failure of a bad request')
    failure = next(m for m in app.json_messages
                   if m['op'] == 'serviceCallFailure' and m['callId'] == 8)
    assert 'is not a CDR sbj_interfaces/srv/ApplyPush request' in failure['message']
    assert 8 not in app.responses


def test_a_taken_port_or_a_bad_whitelist_stops_the_bridge_with_the_reason(tmp_path: Path
                                                                          ) -> None:
    graph = Graph(tmp_path)
    graph.start('bridge', 'sbj_bringup', 'foxglove_bridge', '-p', 'port:=0')
    try:
        port = bridge_port(graph)
        for name, args, expected in (
                ('second', ('-p', f'port:={port}'),
                 f'cannot listen on 127.0.0.1:{port} '),
                ('regex', ('-p', 'port:=0', '-p', 'topic_whitelist:=["("]'),
                 "topic_whitelist: '(' is not a regular expression")):
            graph.start(name, 'sbj_bringup', 'foxglove_bridge', *args)
            code = graph.procs.pop(name).wait(timeout=60)
            assert code == 1, graph.log(name)
            assert expected in graph.log(name), graph.log(name)
            assert 'Traceback' not in graph.log(name), graph.log(name)
        assert graph.procs['bridge'].poll() is None, 'the first bridge must run on'
    finally:
        assert graph.stop_all() == {'bridge': 0}
