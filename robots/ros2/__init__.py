"""The ROS 2 driver: a robot on ROS 2 (rmw_zenoh) answering gazelab's commands (docs/ros2.md)."""
