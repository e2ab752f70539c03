# The authors' 3x3 servo bench (RADS_SERVO.ino on an Arduino + PCA9685):
# 9 linear stages (channels 0-8, mm) under a 3x3 lattice and 7 expanding cell
# servos (channels 9, 10, 11 / -, 12, - / 13, 14, 15; two cells of the middle
# row have no servo).  Servo ids are the firmware's PWM channels.
name: bench_3x3_firmware
description: 3x3 RADs bench with linear stages and expanding servos (authors' firmware)
lattice: {rows: 3, cols: 3}
cell:
  side_mm: 35.0
  thickness_mm: 6.0
  backlash_mm: 3.5
  angle_min_deg: 0.0
  angle_max_deg: 180.0
  initial_angle_deg: 90.0
actuators:
  - {name: linear_0_0, id: 0, cell: [0, 0], kind: linear, min_mm: 0.0, max_mm: 20.0, max_speed_mm_s: 4.0}
  - {name: linear_0_1, id: 1, cell: [0, 1], kind: linear, min_mm: 0.0, max_mm: 20.0, max_speed_mm_s: 4.0}
  - {name: linear_0_2, id: 2, cell: [0, 2], kind: linear, min_mm: 0.0, max_mm: 20.0, max_speed_mm_s: 4.0}
  - {name: linear_1_0, id: 3, cell: [1, 0], kind: linear, min_mm: 0.0, max_mm: 20.0, max_speed_mm_s: 4.0}
  - {name: linear_1_1, id: 4, cell: [1, 1], kind: linear, min_mm: 0.0, max_mm: 20.0, max_speed_mm_s: 4.0}
  - {name: linear_1_2, id: 5, cell: [1, 2], kind: linear, min_mm: 0.0, max_mm: 20.0, max_speed_mm_s: 4.0}
  - {name: linear_2_0, id: 6, cell: [2, 0], kind: linear, min_mm: 0.0, max_mm: 20.0, max_speed_mm_s: 4.0}
  - {name: linear_2_1, id: 7, cell: [2, 1], kind: linear, min_mm: 0.0, max_mm: 20.0, max_speed_mm_s: 4.0}
  - {name: linear_2_2, id: 8, cell: [2, 2], kind: linear, min_mm: 0.0, max_mm: 20.0, max_speed_mm_s: 4.0}
  - {name: expand_0_0, id: 9, cell: [0, 0]}
  - {name: expand_0_1, id: 10, cell: [0, 1]}
  - {name: expand_0_2, id: 11, cell: [0, 2]}
  - {name: expand_1_1, id: 12, cell: [1, 1]}
  - {name: expand_2_0, id: 13, cell: [2, 0]}
  - {name: expand_2_1, id: 14, cell: [2, 1]}
  - {name: expand_2_2, id: 15, cell: [2, 2]}
boundary: {x_min: clamped, x_max: clamped, y_min: free, y_max: free}
servo_bus: {protocol: firmware, port: /dev/ttyACM0, baud: 9600, timeout_s: 0.5, retries: 0}
sequence:
  # Slow on purpose: the board takes one line per two passes of its loop (a pass prints about 740 bytes,
  # 0.8 s at 9600 baud) and moves its stages one after another, waiting for each.  The stages swing low
  # (2-6 mm): every port open makes the board take wherever a stage stands for 0 mm, so a stage re-zeroed
  # at the top of the pattern climbs at most to 12 mm, within its 20 mm travel.
  rows:
    - [expand_0_0, expand_0_1, expand_0_2]
    - [expand_1_1]
    - [expand_2_0, expand_2_1, expand_2_2]
  pattern: travelling_forward
  frequency_hz: 0.025
  amplitude_deg: 30.0
  centre_deg: 90.0
  phase_step_deg: 120.0
  rate_hz: 10.0
  linear:
    stages: [linear_0_0, linear_0_1, linear_0_2, linear_1_0, linear_1_1, linear_1_2, linear_2_0, linear_2_1, linear_2_2]
    centre_mm: 4.0
    amplitude_mm: 2.0
    period_s: 60.0
    phase_step_deg: 40.0
