"""The graph's nodes for launch files on a full ROS install (launch_ros)."""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch_ros.actions import Node


def config(name: str) -> str:
    """Return the path of a parameter file of sbj_bringup."""
    return str(Path(get_package_share_directory('sbj_bringup')) / 'config' / name)


def planner_nodes() -> list[Node]:
    """Return the table server, the deviation node and the commander."""
    graph = config('graph.yaml')
    return [
        Node(package='sbj_planner', executable='table_server', namespace='sbj', name='tables',
             parameters=[graph], output='screen'),
        Node(package='sbj_planner', executable='deviation_node', namespace='sbj',
             name='deviation', parameters=[graph], output='screen'),
        Node(package='sbj_planner', executable='commander_node', namespace='sbj',
             name='commander', parameters=[graph], output='screen'),
    ]
