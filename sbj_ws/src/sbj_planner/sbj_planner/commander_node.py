"""Owns the juggling cycle: schedules impacts and commands the paddle."""

from __future__ import annotations

from collections.abc import Sequence

from rclpy.node import Node
from sbj_ros.node_main import NAMESPACE, run_node
from sbj_ros.params import declare


class CommanderNode(Node):
    """Composes and publishes /sbj/paddle_trajectory and /sbj/impact_schedule."""

    def __init__(self) -> None:
        super().__init__('commander', namespace=NAMESPACE)
        declare(self, 'amplitude_deg', 20.0,
                'Target juggling amplitude; must be one the tables cover.', low=20.0, high=30.0)
        declare(self, 'amplitude_step_interval', 10,
                'Impacts between two amplitude steps.', low=1, high=1000)
        declare(self, 'feedback', 'nearest', 'Feedback mode: nearest or interpolated.',
                additional_constraints='one of: nearest, interpolated')
        declare(self, 'service_timeout_s', 0.03,
                'Deadline for the table answer before falling back to nominal.',
                low=0.001, high=0.5)
        self.get_logger().info('commander node up (juggling cycle not wired yet)')


def main(args: Sequence[str] | None = None) -> int:
    """Run the commander node."""
    return run_node(CommanderNode, args)
