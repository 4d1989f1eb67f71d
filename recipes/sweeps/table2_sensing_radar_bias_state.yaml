# Table II's protocol under `radar` (recipes/sweeps/table2_sensing_tracker_options.yaml: 1..15 obstacles,
# every obstacle attacked from step 1 with Table II's parameters, test seed 0, 15 sets x 200 cases, the
# planner trained behind the tracker) with the velocity bias carried in the tracker's state
# (checkpoints/robust_vbias.pt, docs/robust-estimator.md design item 13) and the tracker's three options.
#   daecrit sweep recipes/sweeps/table2_sensing_radar_bias_state.yaml --out out/table2_sensing_radar_bias_state --executor processes --workers 2
name: table2_sensing_radar_bias_state
planners:
  - {name: crit_lstm, checkpoint: checkpoints/crit_lstm_sensing_attacks.pt, label: "Crit-LSTM (sensing+attacks)"}
defenses:
  - {name: robust, checkpoint: checkpoints/robust_vbias.pt, options: {white_fuse: true, reconfirm: 3, rollback: 12},
     label: "robust, bias state, white_fuse, reconfirm 3, rollback 12"}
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
sensing: radar
