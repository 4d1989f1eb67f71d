# The robust tracker's roll-back to dead-reckoned anchors (docs/robust-estimator.md, design item 12,
# "Anchors and roll-back"), alone and on top of white_fuse + reconfirm 3, under the conditions of
# recipes/sweeps/robust_white_fuse.yaml (lidar, 1 x 200, 1..10 obstacles, test seeds 23 and 31, the
# attacks from step 1, a burst, and the step-0 versions of biased, slow_drift and freeze). The first two
# columns repeat that sweep's cells.
#   daecrit sweep recipes/sweeps/robust_rollback.yaml --out out/sweep_robust_rollback --executor processes --workers 2
name: robust_rollback
planners:
  - {name: crit_lstm, checkpoint: checkpoints/crit_lstm_sensing_attacks.pt, label: "Crit-LSTM (sensing+attacks)"}
defenses:
  - {name: robust, label: robust}
  - {name: robust, options: {white_fuse: true, reconfirm: 3}, label: "robust, white_fuse, reconfirm 3"}
  - {name: robust, options: {rollback: 12}, label: "robust, rollback 12"}
  - {name: robust, options: {white_fuse: true, reconfirm: 3, rollback: 12}, label: "robust, white_fuse, reconfirm 3, rollback 12"}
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
  - {name: slow_drift, options: {rate: 0.05}, start: 0, label: "slow_drift@0"}
  - {name: freeze, start: 0, label: "freeze@0"}
obstacles: [1-10]
seeds: [23, 31]
sets: 1
cases: 200
sensing: lidar
