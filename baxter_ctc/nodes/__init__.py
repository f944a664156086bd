"""Thin ROS 2 adapters around the plain-Python core; only this subpackage imports rclpy."""
