"""Servo bus drivers for RADs benches (ROS-free protocol layer + rclpy node)."""
