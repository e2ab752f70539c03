# What each state of markerxyz_public.csv is (read by rads validate --strand / rads fit-mechanics).
# Source: the RADs authors' public repository TransformativeRoboticsLab/Auxetic-Backlash-Model
# (Northeastern University, Transformative Robotics Lab); see ../README.md.
# locks: the crowns that held, cell (counted from 1 along the strand) -> crown angle, deg.
# The state names AOM_L3_a_b_c_303030_k place 30 deg crowns at cells a, b, c; k indexes a distinct
# stable state.  Hardware facts from the data description: the middle crown of three consecutive
# locks falls out (2 in 1_2_3, 5 in 4_5_6), and in 10_11_12 only 12 held.  fallen_out: the crowns
# placed that did not hold, cell -> deg (the model leaves their cells where the crown put them).
strand: markerxyz_public.csv
lattice: {cells: 12, side_mm: 35.0}
states:
  - {name: AOM_L0_1, locks: {}}
  - {name: AOM_L0_2, locks: {}}
  - {name: AOM_L0_3, locks: {}}
  - {name: AOM_L3_10_11_12_303030_1, locks: {12: 30}, fallen_out: {10: 30, 11: 30}}
  - {name: AOM_L3_10_11_12_303030_2, locks: {12: 30}, fallen_out: {10: 30, 11: 30}}
  - {name: AOM_L3_1_2_3_303030_1, locks: {1: 30, 3: 30}, fallen_out: {2: 30}}
  - {name: AOM_L3_1_2_3_303030_2, locks: {1: 30, 3: 30}, fallen_out: {2: 30}}
  - {name: AOM_L3_1_2_4_303030_1, locks: {1: 30, 2: 30, 4: 30}}
  - {name: AOM_L3_1_2_4_303030_2, locks: {1: 30, 2: 30, 4: 30}}
  - {name: AOM_L3_1_4_7_303030_1, locks: {1: 30, 4: 30, 7: 30}}
  - {name: AOM_L3_1_4_7_303030_2, locks: {1: 30, 4: 30, 7: 30}}
  - {name: AOM_L3_1_6_9_303030_1, locks: {1: 30, 6: 30, 9: 30}}
  - {name: AOM_L3_1_6_9_303030_2, locks: {1: 30, 6: 30, 9: 30}}
  - {name: AOM_L3_2_4_8_303030_1, locks: {2: 30, 4: 30, 8: 30}}
  - {name: AOM_L3_2_4_8_303030_2, locks: {2: 30, 4: 30, 8: 30}}
  - {name: AOM_L3_2_5_7_303030_1, locks: {2: 30, 5: 30, 7: 30}}
  - {name: AOM_L3_2_5_7_303030_2, locks: {2: 30, 5: 30, 7: 30}}
  - {name: AOM_L3_2_9_11_303030_1, locks: {2: 30, 9: 30, 11: 30}}
  - {name: AOM_L3_3_4_9_303030_1, locks: {3: 30, 4: 30, 9: 30}}
  - {name: AOM_L3_3_4_9_303030_2, locks: {3: 30, 4: 30, 9: 30}}
  - {name: AOM_L3_3_6_7_303030_1, locks: {3: 30, 6: 30, 7: 30}}
  - {name: AOM_L3_3_6_7_303030_2, locks: {3: 30, 6: 30, 7: 30}}
  - {name: AOM_L3_3_8_11_303030_1, locks: {3: 30, 8: 30, 11: 30}}
  - {name: AOM_L3_4_5_6_303030_1, locks: {4: 30, 6: 30}, fallen_out: {5: 30}}
  - {name: AOM_L3_4_5_6_303030_2, locks: {4: 30, 6: 30}, fallen_out: {5: 30}}
  - {name: AOM_L3_5_9_12_303030_1, locks: {5: 30, 9: 30, 12: 30}}
  - {name: AOM_L3_5_9_12_303030_2, locks: {5: 30, 9: 30, 12: 30}}
