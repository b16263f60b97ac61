"""The ROS 2 nodes (the only modules that import rclpy, with :mod:`cglp_ros.bringup`).

Each node holds topics, parameters, lifecycle and diagnostics; the algorithms
are in :mod:`cglp_core`.
"""
