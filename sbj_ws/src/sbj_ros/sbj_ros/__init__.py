"""ROS 2 glue shared by the SBJ nodes; the physics and control live in the pure packages."""
