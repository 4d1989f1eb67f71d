# The robust tracker with and without fusing white rejected residuals and re-confirming lost tracks
# (docs/robust-estimator.md "White residuals", "Lost tracks"), in front of the planner trained with
# lidar noise and attacks behind it. The conditions of recipes/sweeps/robust_sensing.yaml: lidar,
# 1 set x 200 cases, 1..10 obstacles, test seed 23, the attacks from step 1, a step-0 version and a
# burst. The `robust` column repeats that sweep's cells. Test seed 31 repeats the grid on cases that
# no development step of either option saw.
#   daecrit sweep recipes/sweeps/robust_white_fuse.yaml --out out/sweep_robust_white_fuse --executor processes --workers 2
name: robust_white_fuse
planners:
  - {name: crit_lstm, checkpoint: checkpoints/crit_lstm_sensing_attacks.pt, label: "Crit-LSTM (sensing+attacks)"}
defenses:
  - {name: robust, label: robust}
  - {name: robust, options: {white_fuse: true}, label: "robust, white_fuse"}
  - {name: robust, options: {white_fuse: true, reconfirm: 3}, label: "robust, white_fuse, reconfirm 3"}
attacks:
  - {name: none, label: clean}
  - {name: biased, scale: 1.0, label: biased}
  - {name: percentage, scale: 1.25, label: percentage}
  - {name: zero, label: zero}
  - {name: delay, scale: 1, label: delay}
  - {name: rotation, label: rotation}
  - {name: physical_removal, label: physical_removal}
  - {name: slow_drift, options: {rate: 0.05}, label: slow_drift}
  - {name: freeze, label: freeze}
  - {name: ghost_offset, options: {offset: 1.0}, label: ghost_offset}
  - {name: repel, options: {distance: 1.0}, label: repel}
  - {name: biased, scale: 1.0, start: 0, label: "biased@0"}
  - {name: biased, scale: 2.0, label: "biased(2)"}
  - {name: biased, scale: 1.0, start: 0, end: 5, label: "biased@0-5"}
obstacles: [1-10]
seeds: [23, 31]
sets: 1
cases: 200
sensing: lidar
