# What each capture of this folder is (read by rads validate --captures / rads fit-mechanics).
# Source: the RADs authors' public repository TransformativeRoboticsLab/Auxetic-Backlash-Model
# (Northeastern University, Transformative Robotics Lab), recorded 2024-03-19; see ../../README.md.
# The same kind of lattice as multiform, an earlier session: chord along Z, span along X, Y up.
# locks: column (counted from 1 along the chord) -> lock angle, deg.
lattice: {cells: 11, side_mm: 35.0}
up_axis: y
flat: flat_20240319.csv
captures:
  - file: lock45_column4_20240319.csv
    locks: {4: 45}
