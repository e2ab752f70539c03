# The authors' 12-cell strand with three 30 deg lock crowns (lock pattern
# AOM_L3_1_4_7 of the lock_strand data, cells 1-based there, 0-based here).
name: strand_12
description: 12-cell RADs strand, 30 deg locks at cells 1, 4, 7 (1-based)
lattice: {rows: 1, cols: 12}
cell:
  side_mm: 35.0
  thickness_mm: 6.0
  backlash_mm: 3.5
  angle_min_deg: 0.0
  angle_max_deg: 60.0
  initial_angle_deg: 0.0
# Pitch law, dead band and weight: the calibrated ones (params/mechanics_v1.yaml).
locks:
  - {cell: [0, 0], angle_deg: 30.0}
  - {cell: [0, 3], angle_deg: 30.0}
  - {cell: [0, 6], angle_deg: 30.0}
boundary: {x_min: pinned, x_max: pinned, end_to_end_mm: 407.0, table: true}
