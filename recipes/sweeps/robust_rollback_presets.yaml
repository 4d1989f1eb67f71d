# The robust tracker's rollback option (docs/robust-estimator.md, design item 12) under the coarser
# presets: radar (0.15 m, a per-episode velocity bias of 0.05 m/s) and broadcast (0.5 m, one step of
# latency), whose anchors drift more. The planner and cases of recipes/sweeps/robust_rollback.yaml
# (1 x 200, 1..10 obstacles, test seed 23, every obstacle attacked from step 1).
#   daecrit sweep recipes/sweeps/robust_rollback_presets.yaml --out out/sweep_robust_rollback_presets --executor processes --workers 2
name: robust_rollback_presets
planners:
  - {name: crit_lstm, checkpoint: checkpoints/crit_lstm_sensing_attacks.pt, label: "Crit-LSTM (sensing+attacks)"}
defenses:
  - {name: robust, options: {white_fuse: true, reconfirm: 3}, label: "robust, white_fuse, reconfirm 3"}
  - {name: robust, options: {white_fuse: true, reconfirm: 3, rollback: 12}, label: "robust, white_fuse, reconfirm 3, rollback 12"}
attacks:
  - {name: none, label: clean}
  - {name: biased, scale: 1.0, label: biased}
  - {name: percentage, scale: 1.25, label: percentage}
  - {name: delay, scale: 1, label: delay}
  - {name: slow_drift, options: {rate: 0.05}, label: slow_drift}
  - {name: freeze, label: freeze}
obstacles: [1-10]
seeds: [23]
sets: 1
cases: 200
sensing: [radar, broadcast]
