"""Backlash-coupled lattice model of a RADs surface (ROS-free core + rclpy node)."""
