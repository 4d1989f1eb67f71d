# recipes/sweeps/table2_sensing.yaml with the robust tracker's white_fuse and reconfirm=3 options
# (docs/robust-estimator.md, design items 10 and 11): Table II's protocol (1..15 obstacles, every
# obstacle attacked from step 1 with Table II's parameters, test seed 0, 15 sets x 200 cases) under the
# `lidar`, `radar` and `broadcast` presets (105 cells of 200 cases per preset, about 20-30 min each on
# one core), the same planner (checkpoints/crit_lstm_sensing_attacks.pt).
#   daecrit sweep recipes/sweeps/table2_sensing_tracker_options.yaml --out out/table2_sensing_tracker_options --executor processes --workers 2
name: table2_sensing_tracker_options
planners:
  - {name: crit_lstm, checkpoint: checkpoints/crit_lstm_sensing_attacks.pt, label: "Crit-LSTM (sensing+attacks)"}
defenses:
  - {name: robust, options: {white_fuse: true, reconfirm: 3}, label: "robust, white_fuse, reconfirm 3"}
attacks:
  - {name: none, label: clean}
  - {name: biased, scale: 1.0, label: biased}
  - {name: percentage, scale: 1.25, label: percentage}
  - {name: zero, label: zero}
  - {name: delay, scale: 1, label: delay}
  - {name: rotation, label: rotation}
  - {name: physical_removal, label: physical_removal}
obstacles: [1-15]
seeds: [0]
sets: 15
cases: 200
sensing: [lidar, radar, broadcast]
