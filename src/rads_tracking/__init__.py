"""Optical ball tracking on a RADs surface (ROS-free core + rclpy node).

- ``detector``: the ball's outline in one image (colour range or background model), or no ball;
- ``fitting``: circle fit in pixels, cone-of-rays fit in 3D (the exact perspective centre);
- ``camera_model``: pinhole camera with OpenCV distortion, posed in the ``rads_lattice`` frame;
- ``calibration``: camera to lattice frame from ArUco markers (solvePnP or plane homography), YAML file;
- ``locator``: outline -> ball centre in the lattice frame with the parallax correction;
- ``surface_heights``: skin height under a point from cell centres;
- ``kalman``: constant-velocity filter with gating, coasting and track loss;
- ``tracker``: all of the above per frame;
- ``renderer``: the synthetic camera (ground truth for the tests and benchmarks);
- ``sources``, ``image_codec``: frames from files, videos, cameras and ROS image messages;
- ``live``: around the core in a running stack: ball truth for the synthetic camera, live capture,
  the simulated camera's calibration, sensor noise for a stream, the debug view;
- ``node``: the rclpy tracker node; ``camera_node``: the rclpy synthetic camera node.
"""
