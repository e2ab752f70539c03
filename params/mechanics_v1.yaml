# The one mechanics model's parameters (rads_model.mechanics), fitted by:
# rads fit-mechanics --captures data/optitrack/multiform --captures data/optitrack/march_2024 --strand data/lock_strand/markerxyz_public.csv --fit multiform/t1_45_45_40_40_35_30_30_40_45 multiform/t3_45_45_40_40_38_22_30_40_45 multiform/t4_48_45_40_40_38_22_30_40_45 multiform/t5_48_45_42_40_38_22_25_40_45 multiform/t6_48_45_42_40_38_22_25_38_45 march_2024/lock45_column4_20240319 markerxyz_public/AOM_L3_1_4_7_303030_1 markerxyz_public/AOM_L3_1_4_7_303030_2 markerxyz_public/AOM_L3_2_5_7_303030_1 markerxyz_public/AOM_L3_2_5_7_303030_2 markerxyz_public/AOM_L3_3_4_9_303030_1 markerxyz_public/AOM_L3_3_4_9_303030_2 markerxyz_public/AOM_L3_4_5_6_303030_1 markerxyz_public/AOM_L3_4_5_6_303030_2 markerxyz_public/AOM_L0_1 --hinges both --leave-out --out params/mechanics_v1.yaml
# Data: the RADs authors' public captures (TransformativeRoboticsLab/Auxetic-Backlash-Model), described by data/lock_strand/captures.yaml, data/optitrack/march_2024/captures.yaml, data/optitrack/multiform/captures.yaml.
# Grid {'tolerance_deg': (11.536959032815489,), 'marker_offset_mm': (0.0, 4.0, 6.0, 8.0, 10.0), 'dead_band_deg': (0.0, 4.0, 8.0, 12.0), 'log_gravity': (-5.5, -5.0, -4.5), 'clamp_start_deg': (22.0, 26.0, 30.0, 34.0, 38.0)}; cost (mean over benches of the fitting captures' mean height RMS) 3.28 mm.
# held out (fitted without it)                 rms mm  max mm | baselines (mean rms mm)
# bench multiform                                 2.77    9.77 | paper  15.07 | mean      - | fitted gain 0.239, band 8, offset 5.0, clamp 30.2
# bench march_2024                                2.28    5.57 | paper  11.84 | mean      - | fitted gain 0.230, band 8, offset 3.4, clamp 33.2
# bench markerxyz_public                          7.68   27.52 | paper  52.75 | mean      - | 3.8 states, top-ranked 12.50 | fitted gain 0.200, band 8, offset 8.6, clamp 29.8
# capture multiform/t1_45_45_40_40_35_30_30_40_45    1.00    1.94 | paper  15.81 | mean   2.09 | fitted gain 0.227, band 8, offset 5.2, clamp 30.8
# capture multiform/t3_45_45_40_40_38_22_30_40_45    2.06    4.15 | paper  15.99 | mean   1.05 | fitted gain 0.223, band 8, offset 6.0, clamp 30.7
# capture multiform/t4_48_45_40_40_38_22_30_40_45    2.84    6.11 | paper  14.53 | mean   1.30 | fitted gain 0.227, band 8, offset 5.6, clamp 30.9
# capture multiform/t5_48_45_42_40_38_22_25_40_45    3.90    7.45 | paper  15.18 | mean   2.01 | fitted gain 0.227, band 8, offset 5.5, clamp 30.8
# capture multiform/t6_48_45_42_40_38_22_25_38_45    1.94    4.16 | paper  15.72 | mean   1.84 | fitted gain 0.222, band 8, offset 6.5, clamp 30.7
# capture march_2024/lock45_column4_20240319      3.11    5.57 | paper  21.34 | mean      - | fitted gain 0.230, band 8, offset 3.4, clamp 33.2
# leave-one-capture-out over 6 row captures: mean RMS 2.47 mm, worst max 7.45 mm
# fit multiform (5 captures)                      2.36    7.48 | paper  15.45 | mean      -
# fit march_2024 (1 captures)                     1.42    2.26 | paper  21.34 | mean      -
# fit markerxyz_public (9 captures)               6.06   21.06 | paper  53.81 | mean      - | 3.8 states, top-ranked 11.89
# marker offset 6.59375 mm fitted (the other benches); measured on the marker spacings of captures with the same locks: markerxyz_public 10.36 mm (fitting captures; 9.82 mm on all)
pitch_gain_mm_per_deg: 0.22343434202440426
dead_band_deg: 8.0
gravity_per_mm: 1.0e-05
clamp_start_deg: 30.78125
flat_pitch_mm: 36.642963975676075
marker_offset_mm: 6.59375
tolerance_deg: 11.536959032815489
net_stretch: 10000.0
net_shear: 0.01
net_band_stiffness: 0.0001
net_cell_stiffness: 100.0
hinges: both
centre_share: 0.5
version: 1
fitted_on:
- multiform/t1_45_45_40_40_35_30_30_40_45
- multiform/t3_45_45_40_40_38_22_30_40_45
- multiform/t4_48_45_40_40_38_22_30_40_45
- multiform/t5_48_45_42_40_38_22_25_40_45
- multiform/t6_48_45_42_40_38_22_25_38_45
- march_2024/lock45_column4_20240319
- markerxyz_public/AOM_L3_1_4_7_303030_1
- markerxyz_public/AOM_L3_1_4_7_303030_2
- markerxyz_public/AOM_L3_2_5_7_303030_1
- markerxyz_public/AOM_L3_2_5_7_303030_2
- markerxyz_public/AOM_L3_3_4_9_303030_1
- markerxyz_public/AOM_L3_3_4_9_303030_2
- markerxyz_public/AOM_L3_4_5_6_303030_1
- markerxyz_public/AOM_L3_4_5_6_303030_2
- markerxyz_public/AOM_L0_1
note: '-'
