# The one mechanics model's parameters (rads_model.mechanics), fitted by:
# rads fit-mechanics --captures data/optitrack/multiform --captures data/optitrack/march_2024 --strand data/lock_strand/markerxyz_public.csv --fit multiform/t1_45_45_40_40_35_30_30_40_45 multiform/t3_45_45_40_40_38_22_30_40_45 multiform/t4_48_45_40_40_38_22_30_40_45 multiform/t5_48_45_42_40_38_22_25_40_45 multiform/t6_48_45_42_40_38_22_25_38_45 march_2024/lock45_column4_20240319 markerxyz_public/AOM_L3_1_4_7_303030_1 markerxyz_public/AOM_L3_1_4_7_303030_2 markerxyz_public/AOM_L3_2_5_7_303030_1 markerxyz_public/AOM_L3_2_5_7_303030_2 markerxyz_public/AOM_L3_3_4_9_303030_1 markerxyz_public/AOM_L3_3_4_9_303030_2 markerxyz_public/AOM_L3_4_5_6_303030_1 markerxyz_public/AOM_L3_4_5_6_303030_2 markerxyz_public/AOM_L0_1 --leave-out --out params/mechanics_v1.yaml
# Data: the RADs authors' public captures (TransformativeRoboticsLab/Auxetic-Backlash-Model), described by data/lock_strand/captures.yaml, data/optitrack/march_2024/captures.yaml, data/optitrack/multiform/captures.yaml.
# Grid {'tolerance_deg': (11.536959032815489,), 'dead_band_deg': (0.0, 4.0, 8.0, 12.0), 'log_gravity': (-5.5, -5.0, -4.5), 'clamp_start_deg': (26.0, 30.0, 34.0, 38.0)}; cost (mean over benches of the fitting captures' mean height RMS) 4.72 mm.
# held out (fitted without it)                 rms mm  max mm | baselines (mean rms mm)
# bench multiform (gain 0.278, band 4)            4.14   11.25 | paper  15.07 | mean      -
# bench march_2024 (gain 0.256, band 8)           1.53    4.20 | paper  11.84 | mean      -
# bench markerxyz_public (gain 0.238, band 4)    15.20   49.86 | paper  52.75 | mean      - | 1.2 states, top-ranked 15.48
# capture multiform/t1_45_45_40_40_35_30_30_40_45    3.26    4.97 | paper  15.81 | mean   2.09
# capture multiform/t3_45_45_40_40_38_22_30_40_45    2.77    4.65 | paper  15.99 | mean   1.05
# capture multiform/t4_48_45_40_40_38_22_30_40_45    4.11    7.35 | paper  14.53 | mean   1.30
# capture multiform/t5_48_45_42_40_38_22_25_40_45    4.26    7.03 | paper  15.18 | mean   2.01
# capture multiform/t6_48_45_42_40_38_22_25_38_45    2.49    5.18 | paper  15.72 | mean   1.84
# capture march_2024/lock45_column4_20240319      1.75    4.20 | paper  21.34 | mean      -
# leave-one-capture-out over 6 row captures: mean RMS 3.11 mm, worst max 7.35 mm
# fit multiform (5 captures)                      3.23    6.77 | paper  15.45 | mean      -
# fit march_2024 (1 captures)                     1.73    4.10 | paper  21.34 | mean      -
# fit markerxyz_public (9 captures)               9.34   33.78 | paper  53.81 | mean      - | 2.8 states, top-ranked 17.52
pitch_gain_mm_per_deg: 0.2568398752665223
dead_band_deg: 8.0
gravity_per_mm: 1.0e-05
clamp_start_deg: 30.0
flat_pitch_mm: 36.81405043669025
tolerance_deg: 11.536959032815489
net_stretch: 10000.0
net_shear: 0.01
net_band_stiffness: 0.0001
net_cell_stiffness: 100.0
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
