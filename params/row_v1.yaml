# Row model parameters, fitted by: rads fit-row --captures data/optitrack/multiform --flat flat_20240414 --fit t1_45_45_40_40_35_30_30_40_45 t4_48_45_40_40_38_22_30_40_45
# fit RMS per capture (mm): t1_45_45_40_40_35_30_30_40_45 2.46, t4_48_45_40_40_38_22_30_40_45 2.00
flat_pitch_mm: 36.963203685728466
pitch_gain_mm_per_deg: 0.10108054876674355
clamp_start_deg: 31.401409972138353
gravity_per_mm: 1.8978687625766657e-05
clamp_end_deg: 0.0
dead_band_deg: 0.0
cells: 11
lock_columns:
- 1
- 2
- 3
- 4
- 5
- 6
- 7
- 8
- 9
version: 1
fitted_on:
- t1_45_45_40_40_35_30_30_40_45
- t4_48_45_40_40_38_22_30_40_45
note: '-'
