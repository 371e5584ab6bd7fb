"""Deviation of the pendulum at each nominal impact."""

from __future__ import annotations

from collections.abc import Sequence

from rclpy.node import Node
from sbj_ros.node_main import NAMESPACE, run_node
from sbj_ros.params import declare


class DeviationNode(Node):
    """Publishes /sbj/impact_deviation at each scheduled nominal impact."""

    def __init__(self) -> None:
        super().__init__('deviation', namespace=NAMESPACE)
        declare(self, 'max_sample_gap_s', 0.02,
                'Largest gap between the two samples around an impact that is still '
                'interpolated.', low=0.001, high=0.2)
        self.get_logger().info('deviation node up (detection not wired yet)')


def main(args: Sequence[str] | None = None) -> int:
    """Run the deviation node."""
    return run_node(DeviationNode, args)
