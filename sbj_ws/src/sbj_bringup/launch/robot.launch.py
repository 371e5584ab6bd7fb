"""The juggling graph on the real robot over CANopen (full ROS installs: ros2 launch)."""

from pathlib import Path
import sys

from launch import LaunchDescription
from launch_ros.actions import Node

sys.path.insert(0, str(Path(__file__).parent))
from common import config, planner_nodes


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        Node(package='sbj_driver', executable='driver_node', namespace='sbj', name='driver',
             parameters=[config('robot.yaml')], output='screen'),
        *planner_nodes(),
    ])
