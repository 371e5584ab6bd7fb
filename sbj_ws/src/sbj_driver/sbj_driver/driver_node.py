"""The real robot: CiA 402 linear motor and pendulum encoder over CANopen."""

from __future__ import annotations

from collections.abc import Sequence

from rclpy.node import Node
from sbj_ros.node_main import NAMESPACE, run_node
from sbj_ros.params import declare


class DriverNode(Node):
    """Hardware driver in place of the simulator."""

    def __init__(self) -> None:
        super().__init__('driver', namespace=NAMESPACE)
        declare(self, 'model_params_file', '',
                'Model parameter file; empty: the nominal file of sbj_model.')
        declare(self, 'can_interface', 'socketcan', 'python-can interface.', read_only=True)
        declare(self, 'can_channel', 'can0', 'python-can channel.', read_only=True)
        declare(self, 'emulate', False, 'Run against the built-in drive emulator.',
                read_only=True)
        declare(self, 'cycle_rate_hz', 1000, 'SYNC rate of the CAN cycle.',
                low=100, high=2000, read_only=True)
        self.get_logger().info('driver node up (CAN cycle not wired yet)')


def main(args: Sequence[str] | None = None) -> int:
    """Run the driver node."""
    return run_node(DriverNode, args)
