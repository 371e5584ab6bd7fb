"""Serves lookup-table paddle trajectories."""

from __future__ import annotations

from collections.abc import Sequence

from rclpy.node import Node
from sbj_ros.node_main import NAMESPACE, run_node
from sbj_ros.params import declare


class TableServer(Node):
    """Serves /sbj/get_paddle_trajectory from the lookup tables."""

    def __init__(self) -> None:
        super().__init__('tables', namespace=NAMESPACE)
        declare(self, 'model_params_file', '',
                'Model parameter file; empty: the nominal file of sbj_model.', read_only=True)
        declare(self, 'table_dir', '',
                'Folder of the lookup tables; empty: the user cache folder.', read_only=True)
        declare(self, 'build_missing', True, 'Build missing tables on start.', read_only=True)
        self.get_logger().info('table server up (tables not wired yet)')


def main(args: Sequence[str] | None = None) -> int:
    """Run the table server."""
    return run_node(TableServer, args)
