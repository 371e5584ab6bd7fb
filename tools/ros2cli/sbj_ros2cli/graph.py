"""The ROS side shared by the verbs: a short-lived node, graph waits, QoS choice, service calls."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
import os
import time
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions

from .errors import Ros2CliError

# A fresh process on ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST usually sees the graph within
# 0.5 s but now and then needs 2-3 s; stock ros2cli has a daemon that already knows the graph.
DISCOVERY_GRACE_S = 3.0
POLL_S = 0.05
# The graph counts as discovered once it has not changed for this long.
STABLE_S = 0.3


@dataclass
class DirectNode:
    """A node in its own context with an executor, for one command."""

    context: Context
    node: Node
    executor: SingleThreadedExecutor

    def spin_until(self, condition: Callable[[], bool], timeout_s: float | None) -> bool:
        """Spin until condition() holds; False when timeout_s ran out first."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not condition():
            if deadline is not None and time.monotonic() >= deadline:
                return False
            self.executor.spin_once(timeout_sec=POLL_S)
        return True

    def node_names(self, include_hidden: bool = False) -> list[str]:
        """Return the full names of the nodes in the graph, sorted."""
        names = {
            full_name(name, namespace)
            for name, namespace in self.node.get_node_names_and_namespaces()
        }
        return sorted(n for n in names if include_hidden or not is_hidden(n))

    def wait_for_node(self, name: str, timeout_s: float, include_hidden: bool = True) -> bool:
        """Poll the graph for the node, allowing for slow discovery."""
        return self.spin_until(
            lambda: name in self.node_names(include_hidden), timeout_s + DISCOVERY_GRACE_S)

    def settle_graph(self, spin_time_s: float) -> None:
        """Spin for discovery: at least spin_time_s, then until the graph stops changing.

        Gives up changing after DISCOVERY_GRACE_S more, and waits that long when no other node
        shows up at all.
        """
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
    context = Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = Node(name or f'_ros2cli_{os.getpid()}', context=context,
                start_parameter_services=False)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield DirectNode(context, node, executor)
    finally:
        executor.shutdown(timeout_sec=0.1)
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def full_name(name: str, namespace: str) -> str:
    """Join a node's namespace and name into its full name."""
    return f"{namespace.rstrip('/')}/{name}"


def absolute_name(name: str) -> str:
    """Give a node or topic name a leading slash, as ros2cli does."""
    return name if name.startswith('/') else f'/{name}'


def is_hidden(name: str) -> bool:
    """Tell whether any token of a graph name starts with an underscore."""
    return any(token.startswith('_') for token in name.split('/'))


def adapted_qos(offered: Iterable[QoSProfile], depth: int,
                reliability: str | None = None, durability: str | None = None) -> QoSProfile:
    """Choose a subscription QoS that matches every publisher, as ros2 topic echo does.

    Start from the sensor-data preset (best effort, volatile); ask for RELIABLE or TRANSIENT_LOCAL
    only when every publisher offers it. Explicit choices override.
    """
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
