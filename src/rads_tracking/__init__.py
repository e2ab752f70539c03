"""Optical ball tracking on a RADs surface (ROS-free core + rclpy node)."""
