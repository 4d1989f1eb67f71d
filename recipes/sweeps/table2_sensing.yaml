# Table II's protocol (1..15 obstacles, every obstacle attacked from step 1 with Table II's parameters,
# test seed 0, 15 sets x 200 cases) under the realistic sensing presets, for the deployable
# pipeline: the robust tracker in front of the Crit-LSTM trained behind it with sensing noise and the
# training attacks (checkpoints/crit_lstm_sensing_attacks.pt). The undefended clean reference of each
# preset: daecrit evaluate --planner crit_lstm --checkpoint checkpoints/crit_lstm_sensing_attacks.pt
#   --sensing P --obstacles 1-15 --sets 15 --cases 200 --seed 0.
#   daecrit sweep recipes/sweeps/table2_sensing.yaml --out out/table2_sensing --executor processes --workers 2
name: table2_sensing
planners:
  - {name: crit_lstm, checkpoint: checkpoints/crit_lstm_sensing_attacks.pt, label: "Crit-LSTM (sensing+attacks)"}
defenses: [robust]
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
