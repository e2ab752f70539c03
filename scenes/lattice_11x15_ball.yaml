# The paper's ball-rolling bench: an 11x15 lattice of 35 mm RADs cells
# (b/L = 0.1) suspended from a frame, 9 expanding servos in three rows of
# three, a foam ball on the rubber skin, a camera above.
name: lattice_11x15_ball
description: 11x15 RADs lattice, 9 servos in three rows, foam ball (paper, Fig. 6)
lattice: {rows: 11, cols: 15}
cell:
  side_mm: 35.0
  thickness_mm: 6.0        # not given in the paper; sets only the bend limit
  backlash_mm: 3.5         # b/L = 0.1
  angle_min_deg: 0.0
  angle_max_deg: 60.0
  initial_angle_deg: 30.0
angle_law: {slope_deg: 70.0, offset_deg: -60.0}
# The frame, the markers and the camera below are laid out with the paper's pitch law (37.86 mm
# cells at 30 deg); with the calibrated law of params/mechanics_v1.yaml (44.5 mm at 30 deg) the
# lattice would cover the markers.  Dead band and weight: the calibrated ones.
pitch_law: {at_unit_dilation_mm: 35.0, gain_mm: 10.0}
actuators:
  - {name: row0_left,   id: 1, cell: [2, 3]}
  - {name: row0_centre, id: 2, cell: [2, 7]}
  - {name: row0_right,  id: 3, cell: [2, 11]}
  - {name: row1_left,   id: 4, cell: [5, 3]}
  - {name: row1_centre, id: 5, cell: [5, 7]}
  - {name: row1_right,  id: 6, cell: [5, 11]}
  - {name: row2_left,   id: 7, cell: [8, 3]}
  - {name: row2_centre, id: 8, cell: [8, 7]}
  - {name: row2_right,  id: 9, cell: [8, 11]}
boundary: {x_min: suspended, x_max: suspended, y_min: suspended, y_max: suspended}
ball:
  radius_mm: 30.0
  mass_g: 8.0
  initial_xy_mm: [262.5, 192.5]
  static_friction: 0.3
  rolling_resistance: 0.02
  color_hsv: {low: [4, 110, 25], high: [24, 255, 255]}   # orange foam (OpenCV HSV: h 0-179)
# Camera above the lattice centre.  The frame is the lattice at its initial
# 30 deg cells: 15 x 37.86 mm by 11 x 37.86 mm (568 x 416 mm); four ArUco
# markers lie flat on the frame 40 mm outside its corners.  No intrinsics
# given: the tracker calibrates with a plane homography and fov_deg.
camera:
  width_px: 640
  height_px: 480
  fps: 30.0
  height_mm: 700.0
  fov_deg: 60.0
  markers:
    dictionary: DICT_4X4_50
    size_mm: 40.0
    centres_mm: {0: [-40.0, -40.0], 1: [608.0, -40.0], 2: [608.0, 456.0], 3: [-40.0, 456.0]}
servo_bus: {protocol: dynamixel, port: /dev/ttyUSB0, baud: 1000000, timeout_s: 0.02, retries: 3}
sequence:
  rows:
    - [row0_left, row0_centre, row0_right]
    - [row1_left, row1_centre, row1_right]
    - [row2_left, row2_centre, row2_right]
  pattern: travelling_forward
  frequency_hz: 0.5
  amplitude_deg: 15.0
  centre_deg: 30.0
  phase_step_deg: 120.0
  rate_hz: 100.0
launch: {restart_on_crash: false, max_restarts: 3}
