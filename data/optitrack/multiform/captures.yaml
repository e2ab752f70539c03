# What each capture of this folder is (read by rads validate --captures / rads fit-mechanics).
# Source: the RADs authors' public repository TransformativeRoboticsLab/Auxetic-Backlash-Model
# (Northeastern University, Transformative Robotics Lab), recorded 2024-04-14; see ../../README.md.
# An 8x11 lattice on a table, its ends held; the chord markers sit on the cell centres of one middle
# row (11 columns).  locks: column (counted from 1 along the chord) -> lock crown angle, deg.  The file
# names give the 9 angles in order; which column each sits at is not documented: they are placed on
# columns 2-10 in name order (reversing the list changes simple models' errors by less than 0.4 mm).
lattice: {cells: 11, side_mm: 35.0}
up_axis: y
flat: flat_20240414.csv
captures:
  - file: t1_45_45_40_40_35_30_30_40_45.csv
    locks: {2: 45, 3: 45, 4: 40, 5: 40, 6: 35, 7: 30, 8: 30, 9: 40, 10: 45}
  - file: t3_45_45_40_40_38_22_30_40_45.csv
    locks: {2: 45, 3: 45, 4: 40, 5: 40, 6: 38, 7: 22, 8: 30, 9: 40, 10: 45}
  - file: t4_48_45_40_40_38_22_30_40_45.csv
    locks: {2: 48, 3: 45, 4: 40, 5: 40, 6: 38, 7: 22, 8: 30, 9: 40, 10: 45}
  - file: t5_48_45_42_40_38_22_25_40_45.csv
    locks: {2: 48, 3: 45, 4: 42, 5: 40, 6: 38, 7: 22, 8: 25, 9: 40, 10: 45}
  - file: t6_48_45_42_40_38_22_25_38_45.csv
    locks: {2: 48, 3: 45, 4: 42, 5: 40, 6: 38, 7: 22, 8: 25, 9: 38, 10: 45}
