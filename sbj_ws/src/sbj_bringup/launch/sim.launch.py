"""The juggling graph with the simulated robot (full ROS installs: ros2 launch)."""

from pathlib import Path
import sys

from launch import LaunchDescription
from launch_ros.actions import Node

sys.path.insert(0, str(Path(__file__).parent))
from common import config, planner_nodes


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        Node(package='sbj_sim', executable='sim_node', namespace='sbj', name='sim',
             parameters=[config('sim.yaml')], output='screen'),
        *planner_nodes(),
    ])
