"""Named QoS profiles, one per kind of stream."""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

#: High-rate measured state (/sbj/joint_states): a late sample is worth nothing.
STATE_QOS: QoSProfile = qos_profile_sensor_data

#: Commands and events that must arrive (trajectories, deviations, schedules).
COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: Latched metadata and status: a late joiner gets the last value.
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

#: Visualisation: best effort, a few deep.
MARKER_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=5,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)

#: The critical-path trace (/sbj/trace): reliable so that the analysis sees every record; deep
#: enough for a burst of impacts, volatile (nobody needs old records at start).
TRACE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=50,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: Role claims (/sbj/claims, sbj_ros.claims): a late joiner gets every running node's claim
#: (each writer keeps its one claim; the reader is deep enough for a graph's worth at once).
CLAIM_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=20,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
