"""Row actuation sequencing for RADs surfaces (ROS-free core + rclpy node)."""
