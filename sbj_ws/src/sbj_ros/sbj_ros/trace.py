"""The critical-path trace: each node on the path publishes one PathTrace record an impact.

The hops are marked where they happen (a clock read and a list append: a few microseconds) and
published once the node is done with the impact, after the message that matters has gone out,
so the trace itself adds nothing to the path. sbj_analysis.trace joins the records.
"""

from __future__ import annotations

from collections.abc import Hashable

from builtin_interfaces.msg import Time
from rclpy.node import Node
from sbj_interfaces.msg import PathTrace

from sbj_ros.qos import TRACE_QOS

#: Records kept open at once; an impact that never completes (a miss) is dropped, oldest first.
MAX_OPEN = 16


def time_of_ns(ns: int) -> Time:
    """Return integer nanoseconds as a Time message."""
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def ns_of_time(stamp: Time) -> int:
    """Return a Time message as integer nanoseconds (the trace's join key)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class PathTracer:
    """Collects one node's hops per impact and publishes them as one record.

    Hops are collected under any key the node has at hand (the commander and the deviation
    node use the impact index); the record is stamped with the impact's time when published.
    """

    def __init__(self, node: Node, name: str) -> None:
        self.name = name
        self.clock = node.get_clock()
        self.publisher = node.create_publisher(PathTrace, 'trace', TRACE_QOS)
        self.open: dict[Hashable, list[tuple[str, int]]] = {}

    def now_ns(self) -> int:
        """Return the node clock [ns]."""
        return self.clock.now().nanoseconds

    def mark(self, key: Hashable, hop: str, at_ns: int | None = None) -> None:
        """Note that `hop` of the impact `key` happened now (or at at_ns)."""
        hops = self.open.get(key)
        if hops is None:
            while len(self.open) >= MAX_OPEN:
                self.open.pop(next(iter(self.open)))
            hops = self.open[key] = []
        hops.append((hop, self.now_ns() if at_ns is None else at_ns))

    def publish(self, key: Hashable, impact: Time, plan_start: Time | None = None) -> None:
        """Publish the record of impact `key`, stamped `impact` (nothing if none was marked)."""
        hops = self.open.pop(key, None)
        if hops is not None:
            self.send(impact, plan_start, hops)

    def drop(self, key: Hashable) -> None:
        """Forget the hops of impact `key` (it left the path: no deviation, no plan)."""
        self.open.pop(key, None)

    def send(self, impact: Time | None, plan_start: Time | None,
             hops: list[tuple[str, int]]) -> None:
        """Publish one record at once (a zero impact stamp: the plant, which knows none)."""
        msg = PathTrace(node=self.name, hops=[h for h, _ in hops],
                        times=[time_of_ns(t) for _, t in hops])
        if impact is not None:
            msg.header.stamp = impact
        if plan_start is not None:
            msg.plan_start = plan_start
        self.publisher.publish(msg)
