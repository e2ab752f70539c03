# The paper's airfoil bench: an 8x11 lattice on a table, ends held, mechanical
# locks in 9 of its 11 columns (multiform capture t1: 45 45 40 40 35 30 30 40 45
# deg).  Which lock sits in which column is not documented; here column 1..9.
name: lattice_8x11_airfoil
description: 8x11 RADs lattice with 9 lock crowns conforming to an airfoil (paper, Fig. 4)
lattice: {rows: 8, cols: 11}
cell:
  side_mm: 35.0
  thickness_mm: 6.0
  backlash_mm: 3.5
  angle_min_deg: 0.0
  angle_max_deg: 60.0
  initial_angle_deg: 30.0
locks:
  - {cell: [3, 1], angle_deg: 45.0}
  - {cell: [3, 2], angle_deg: 45.0}
  - {cell: [3, 3], angle_deg: 40.0}
  - {cell: [3, 4], angle_deg: 40.0}
  - {cell: [3, 5], angle_deg: 35.0}
  - {cell: [3, 6], angle_deg: 30.0}
  - {cell: [3, 7], angle_deg: 30.0}
  - {cell: [3, 8], angle_deg: 40.0}
  - {cell: [3, 9], angle_deg: 45.0}
boundary: {x_min: pinned, x_max: pinned, y_min: free, y_max: free, end_to_end_mm: 384.0, table: true}
