"""The simulated robot: publishes the pendulum state, follows the paddle trajectory."""

from __future__ import annotations

from collections.abc import Sequence

from rclpy.node import Node
from sbj_ros.node_main import NAMESPACE, run_node
from sbj_ros.params import declare


class SimNode(Node):
    """Simulated SBJ in place of the driver."""

    def __init__(self) -> None:
        super().__init__('sim', namespace=NAMESPACE)
        declare(self, 'model_params_file', '',
                'Planning model parameter file; empty: the nominal file of sbj_model.')
        declare(self, 'true_params_file', '',
                'Parameter file of the simulated "true" robot; empty: the planning model.')
        declare(self, 'scale', '',
                'Per-parameter scale factors of the true robot, e.g. m1=1.05,c_d=0.95.')
        declare(self, 'physics_rate_hz', 1000, 'Fixed integrator step rate.',
                low=1000, high=20000, read_only=True)
        declare(self, 'publish_rate_hz', 200.0, 'Rate of /sbj/joint_states.',
                low=10.0, high=1000.0)
        declare(self, 'ball', True, 'Simulate the ball.')
        declare(self, 'start_amplitude_deg', 20.0, 'Pendulum amplitude at start.',
                low=0.0, high=35.0)
        self.get_logger().info('sim node up (physics not wired yet)')


def main(args: Sequence[str] | None = None) -> int:
    """Run the simulator node."""
    return run_node(SimNode, args)
