# The simulated bench's program (rads bench): three settings of the regime map, one after another,
# so that one 20 s run shows what the paper's bench shows with the ball on the lattice throughout.
# Each setting is ORDER:AMPLITUDE_DEG:FREQUENCY_HZ:DURATION_S; map_regime is its regime in
# docs/regime_map/regimes.csv (rads sweep; all three robust there).  A segment starts where the last left the ball, and the
# first from rest, so the run's own regime is classified again and printed beside the map's.
scene: lattice_11x15_ball
segments:
  - {setting: "012:10:1:6",    map_regime: static}          # regimes.csv: 012, 10 deg, 1 Hz
  - {setting: "012:15:1.1:7",  map_regime: back_and_forth}  # regimes.csv: 012, 15 deg, 1.1 Hz
  - {setting: "102:15:0.4:7",  map_regime: back_and_forth}  # regimes.csv: 102, 15 deg, 0.4 Hz (from rest at the start)
