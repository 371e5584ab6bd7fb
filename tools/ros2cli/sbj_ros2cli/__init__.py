"""A small `ros2` command for ROS 2 installs without ros2cli (the PyPI wheels)."""
