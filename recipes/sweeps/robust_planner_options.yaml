# A planner trained behind the robust tracker WITH its four options (recipes/crit_lstm_sensing_attacks_options.yaml)
# against the one trained behind the plain tracker (recipes/crit_lstm_sensing_attacks.yaml), both evaluated
# behind the tracker with the four options (white_fuse, reconfirm 3, rollback 12, mix_first_fix;
# docs/robust-estimator.md): lidar, 1 x 200 cases, 1..10 obstacles, test seeds 23 and 31 (the cells of
# recipes/sweeps/robust_rollback.yaml's conditions) and 41 (never used before this sweep), every attack of
# those sweeps, the held-out ones (slow_drift, freeze, ghost_offset, repel) included.
#   daecrit sweep recipes/sweeps/robust_planner_options.yaml --out out/sweep_robust_planner_options --executor processes --workers 2
name: robust_planner_options
planners:
  - {name: crit_lstm, checkpoint: checkpoints/crit_lstm_sensing_attacks.pt, label: "Crit-LSTM (sensing+attacks)"}
  - {name: crit_lstm, checkpoint: checkpoints/crit_lstm_sensing_attacks_options.pt,
     label: "Crit-LSTM (sensing+attacks, tracker options)"}
defenses:
  - {name: robust, options: {white_fuse: true, reconfirm: 3, rollback: 12, mix_first_fix: true},
     label: "robust, white_fuse, reconfirm 3, rollback 12, mix_first_fix"}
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
seeds: [23, 31, 41]
sets: 1
cases: 200
sensing: lidar
